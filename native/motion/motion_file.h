// Reading a motion file that a generation continues from or leads into.
#pragma once
#include <string>

#include "motion/skeleton.h"

namespace moddm {

// A motion file as features and as joints in its own placement.
struct MotionFile {
  Features features;  // raw HumanML3D features, 20 fps
  // Joint positions at 20 fps, metres, Y up, where the file puts them (the features decoded, from the origin, for
  // a .npy of features): frame i is feature row i.
  Joints joints;
  bool placed = false;  // true when the file gave joint positions (a .bvh, a .npy of joints, a .json with joints)
};

// The motion of a file:
// - .npy of features (frames, 263) as stored, or of joints (frames, 22, 3) / (frames, 66) in metres, Y up;
// - .json as `moddm generate --out x.json` writes it (its features, and its joints where it has them);
// - .bvh of any rig the skeleton presets or the mapping by joint names know (the reference BVH that
//   `moddm generate` writes included), resampled to 20 fps.
// Joints are encoded as `moddm prepare` does (retargeted onto the reference skeleton, frame 0 at the origin
// facing +Z), so that N frames give N - 1 feature rows. Throws std::runtime_error or std::invalid_argument naming
// the file and what is wrong with it.
MotionFile read_motion_file(const std::string& path);

}  // namespace moddm
