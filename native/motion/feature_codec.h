// FeatureCodec: HumanML3D's 263-dim motion representation (REFERENCE.md section 2) in both
// directions, following HumanML3D's process_file and recover_from_ric to within float precision.
// Joints are (frames x 66) metres, Y up; Features are (rows x 263), layout in skeleton.h.
#pragma once
#include "motion/npy.h"
#include "motion/skeleton.h"

namespace moddm {

// A joint moves "in contact" when its squared displacement per frame is below this (m^2).
constexpr double kFootContactThreshold = 0.002;

// recover_from_ric: N feature rows -> N frames of joint positions. The heading starts at zero and
// integrates the rotation velocity; the root x,z integrates the facing-frame linear velocity.
// Throws std::invalid_argument on a wrong width, no rows, or NaN/Inf.
Joints features_to_joints(const Features& features);

// HumanML3D's uniform skeleton: per-bone shortest-arc rotations from the raw-offset T-pose (IK),
// then forward kinematics with the reference bone lengths; the root trajectory is scaled by the
// ratio of reference to frame-0 leg length (right hip -> knee -> ankle), as HumanML3D does.
Joints retarget_to_reference(const Joints& raw);

// The full process_file: optionally retarget, put the lowest y over all joints and frames on the
// floor, move frame 0's root x,z to the origin, turn frame 0 to face +Z, compute every feature
// group. T frames -> T-1 rows. Needs at least 2 frames; throws std::invalid_argument otherwise.
Features joints_to_features(const Joints& joints, bool retarget = true,
                            double foot_contact_threshold = kFootContactThreshold);

struct EncodedMotion {
  Joints joints;      // the canonical joints HumanML3D stores in new_joints: decoded features
  Features features;  // T-1 rows
};
EncodedMotion encode_motion(const Joints& raw, bool retarget = true);

// Left-right mirror (negate x, swap left and right joints), as HumanML3D's M-prefixed clips.
Joints mirror_joints(const Joints& joints);

// .npy conversions. Joints accept (T, 22, 3) or (T, 66); features (N, 263). Throw
// std::invalid_argument naming the wrong shape or the first non-finite value.
Joints joints_from_npy(const NpyArray& array);
Features features_from_npy(const NpyArray& array);
NpyArray joints_to_npy(const Joints& joints);        // (T, 22, 3)
NpyArray features_to_npy(const Features& features);  // (N, 263)

// Input checks shared by the codec and its callers (Python module, CLI).
void validate_joints(const Joints& joints, int min_frames = 1);
void validate_features(const Features& features);

}  // namespace moddm
