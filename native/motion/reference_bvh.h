// A solved pose written as BVH on the reference skeleton, for Blender's BVH importer and other tools.
#pragma once
#include <string>

#include "motion/bvh.h"
#include "motion/rig_pose.h"
#include "motion/skeleton.h"

namespace moddm {

// The 22 joints named after Skeleton::joint_names(), in metres (Blender's importer reads them at scale 1),
// Y up, facing +Z, OFFSETs the reference rest pose. The pose is the rig stage's (rig_pose.h) on the reference
// rig, as the Blender add-on keys its reference armature: every joint has Xposition Yposition Zposition
// Zrotation Xrotation Yrotation, the positions putting each joint exactly where the motion has it (generated
// motion's bone lengths vary from frame to frame), the rotations those of Blender's action (joint_rotations'
// rule: the chest aimed at the neck, turned by the collar line). Euler angles are unwrapped (continuous) from frame to
// frame; the leaves (feet, head, wrists) end in End Sites. options: the foot cleanup (contacts, pin_feet).
// Throws std::invalid_argument for bad joints (see solve_pose) or a non-positive fps.
BvhClip reference_bvh_clip(const Joints& joints, double fps, const RigPoseOptions& options = {});
std::string reference_bvh(const Joints& joints, double fps, const RigPoseOptions& options = {});
void write_reference_bvh(const std::string& path, const Joints& joints, double fps, const RigPoseOptions& options = {});

}  // namespace moddm
