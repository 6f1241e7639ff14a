// Swing-and-twist pose solving: 22 joint positions per frame -> local bone rotations on a rest skeleton.
// HumanML3D's 6D block is swing-only, so rigs are keyed from the decoded positions instead.
#pragma once
#include <Eigen/Core>
#include <Eigen/Geometry>
#include <array>
#include <vector>

#include "motion/skeleton.h"

namespace moddm {

// Rotations are per bone, indexed like skeleton.h's bones (by the child joint): entry j (j >= 1) turns
// the rest bone parent(j) -> j, entry 0 is the pelvis orientation. A bone's world rotation is
//   W[0] = local[0],  W[j] = W[parent(j)] * local[j],
// and joint j sits at p[parent(j)] + W[j] * (rest[j] - rest[parent(j)]). Each bone carrying its own
// rotation is what lets the pelvis and chest, whose three child bones keep SMPL's geometry in
// HumanML3D data rather than the raw-offset T-pose, be reproduced exactly. A joint-rotation rig (BVH,
// Blender) gives joint j the world rotation of the bone leaving it (see reference_bvh.h); leaf joints
// (feet, head, wrists) keep the rotation of the bone that ends at them.
struct PoseSequence {
  Eigen::MatrixXd root_translation;  // frames x 3, pelvis position (m)
  // Per frame, relative to the parent bone; the rest pose is identity everywhere. Consecutive frames
  // have a non-negative quaternion dot product (sign continuity).
  std::vector<std::array<Eigen::Quaterniond, kNumJoints>> local_rotations;
  int frames() const { return static_cast<int>(local_rotations.size()); }
};

// Solves every bone's world rotation as the swing taking its rest direction onto its actual direction,
// with the twist about the bone taken from neighbouring joints:
//   pelvis           hip line (left hip - right hip) and spine direction;
//   spine1..spine3   collar line (left collar - right collar);
//   thigh, shin      bend plane of hip-knee-ankle, upper arm and forearm: shoulder-elbow-wrist, matched
//                    to the rest bend plane (knees bend backward, elbows forward); near a straight limb
//                    the previous frame's twist takes over smoothly (the first frame: the parent's);
//   feet             ankle -> foot with the leg's bend axis;
//   others           the smallest rotation from the parent bone (hips, collars, shoulders, neck, head).
// The root translation is the pelvis position and each bone aims from its reconstructed parent at the
// actual joint, so with joints whose bone lengths equal the rest's (prepared HumanML3D data) FK
// reproduces every joint to the data's precision (1.8e-6 m on the float32 fixture 012314). With other
// lengths (joints decoded from generated features) a joint moves only along its bone, by the length
// mismatch: 1.5 cm at worst with every bone scaled by a random 0.98..1.02 per frame, mostly where a
// straight limb adds up its bones' mismatches.
// Throws std::invalid_argument for a column count other than 66, no frames, or a non-finite value.
PoseSequence solve_pose(const Joints& joints);
// The same for a custom rest pose (a rig in T-pose or A-pose): any bone directions and lengths, joint
// positions in metres, Y up, facing +Z. Throws std::invalid_argument for a zero-length rest bone or a
// rest hip line parallel to the spine.
PoseSequence solve_pose(const Joints& joints, const std::array<Eigen::Vector3d, kNumJoints>& rest_positions);

// Joint positions (frames x 66) of a pose on a rest skeleton. Throws std::invalid_argument when
// root_translation is not frames x 3.
Joints forward_kinematics(const PoseSequence& pose, const std::array<Eigen::Vector3d, kNumJoints>& rest =
                                                        Skeleton::reference_rest_positions());

// World rotation of every bone (W above), per frame.
std::vector<std::array<Eigen::Quaterniond, kNumJoints>> world_rotations(const PoseSequence& pose);

}  // namespace moddm
