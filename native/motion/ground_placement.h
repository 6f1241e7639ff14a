// Putting decoded motion back where the given motion was. HumanML3D features start every clip at the origin facing
// +Z, so motion decoded from a continued clip (or the clips around an in-between) comes back there; a turn about
// the vertical and a shift on the ground carry it onto the real clip again.
#pragma once
#include "motion/skeleton.h"

namespace moddm {

struct GroundPlacement {
  double yaw = 0.0;              // radians about +Y
  Eigen::Vector2d shift{0, 0};  // x, z metres after the turn
  Eigen::Vector3d apply(const Eigen::Vector3d& p) const;
};

// The placement that carries `from` onto `to` (the same frames and joints) with the least squared joint error.
GroundPlacement fit_ground_placement(const Joints& from, const Joints& to);

// Frames of given motion that fade into the generated motion next to it, unless told otherwise (0.5 s).
inline constexpr int kSpliceBlendFrames = 10;

// New motion spliced between the given motion it was generated around. `timeline` is the decoded generation:
// before.rows() frames that re-encode `before`, the new frames, then after.rows() frames that re-encode `after`
// (either may have no rows). The result keeps `before` and `after` exactly, except for their `blend` frames next
// to the new motion, which fade into the generated ones. The generated frames are turned about +Y and shifted on
// the ground to continue `before` (fitted on those frames) and to lead into `after`; with both, the placement
// changes gradually over the new frames, each frame rigidly about its pelvis, so no pose is distorted.
Joints splice_motion(const Joints& timeline, const Joints& before, const Joints& after, int blend = kSpliceBlendFrames);

}  // namespace moddm
