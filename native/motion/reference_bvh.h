// A solved pose written as BVH on the reference skeleton, for Blender's BVH importer and other tools.
#pragma once
#include <string>

#include "motion/bvh.h"
#include "motion/skeleton.h"

namespace moddm {

// The 22 joints named after Skeleton::joint_names(), in metres (Blender's importer reads them at scale 1),
// Y up, facing +Z. The pelvis has Xposition Yposition Zposition Zrotation Xrotation Yrotation, every other
// joint Zrotation Xrotation Yrotation; Euler angles are unwrapped (continuous) from frame to frame; the
// leaves (feet, head, wrists) end in End Sites. A BVH joint turns the bone leaving it (solve_pose's
// rotation of that bone; a leaf keeps the bone ending at it). Offsets are the reference bone lengths
// along the raw-offset directions, except the bones leaving the pelvis and the chest (spine3): one
// rotation turns each of these triples, and HumanML3D's data keep SMPL's pelvis and chest shape there,
// so their directions are the clip's own (its mean in the pelvis and chest frames). Reading the file
// back reproduces the joints (to 1e-6 m on prepared data).
// Throws std::invalid_argument for bad joints (see solve_pose) or a non-positive fps.
BvhClip reference_bvh_clip(const Joints& joints, double fps);
std::string reference_bvh(const Joints& joints, double fps);
void write_reference_bvh(const std::string& path, const Joints& joints, double fps);

}  // namespace moddm
