// Checks of a prepared clip shared by the preparation tests of every source.
#pragma once
#include <gtest/gtest.h>

#include <Eigen/Geometry>

#include <Eigen/Core>
#include <algorithm>
#include <filesystem>
#include <string>

#include "motion/feature_codec.h"
#include "motion/npy.h"

namespace moddm::test {

struct PreparedClip {
  Joints joints;
  Features features;
  double y(int64_t frame, int joint) const { return joints(frame, 3 * joint + 1); }
};

inline PreparedClip read_prepared(const std::filesystem::path& out, const std::string& id) {
  return {joints_from_npy(read_npy((out / "new_joints" / (id + ".npy")).string())),
          features_from_npy(read_npy((out / "new_joint_vecs" / (id + ".npy")).string()))};
}

// The clip's lowest point is on the floor (y = 0) and frame 0 faces +Z at the origin, as HumanML3D's
// preparation leaves every clip.
inline void expect_on_the_floor_facing_z(const PreparedClip& clip, const std::string& id) {
  EXPECT_NEAR(clip.joints(Eigen::all, Eigen::seq(1, Eigen::last, 3)).minCoeff(), 0.0, 0.05) << id;
  // Forward = up x across, across from the hips and shoulders (HumanML3D's convention).
  auto at = [&](int joint) { return Eigen::Vector3d(clip.joints.row(0).segment<3>(3 * joint)); };
  Eigen::Vector3d across = (at(RightHip) - at(LeftHip)) + (at(RightShoulder) - at(LeftShoulder));
  Eigen::Vector3d forward = Eigen::Vector3d::UnitY().cross(across);
  forward.y() = 0;
  EXPECT_GT(forward.normalized().z(), 0.99) << id;
  EXPECT_NEAR(clip.joints(0, 0), 0.0, 1e-6) << id;
  EXPECT_NEAR(clip.joints(0, 2), 0.0, 1e-6) << id;
}

// Upright in at least `share` of the frames (1: all; less for captures that bend down to the toes
// or cartwheel): the head above the pelvis, the pelvis above the lower ankle (a kick lifts only
// one) and a foot or ankle the lowest joint.
inline void expect_upright(const PreparedClip& clip, const std::string& id, double share = 1.0) {
  int64_t head_low = 0, pelvis_low = 0, foot_not_lowest = 0;
  const int64_t frames = clip.joints.rows();
  for (int64_t f = 0; f < frames; ++f) {
    head_low += clip.y(f, Head) <= clip.y(f, Pelvis);
    pelvis_low += clip.y(f, Pelvis) <= std::min(clip.y(f, LeftAnkle), clip.y(f, RightAnkle));
    double lowest = 1e9, lowest_foot = 1e9;
    for (int j = 0; j < kNumJoints; ++j) lowest = std::min(lowest, clip.y(f, j));
    for (int j : {LeftAnkle, LeftFoot, RightAnkle, RightFoot}) lowest_foot = std::min(lowest_foot, clip.y(f, j));
    foot_not_lowest += lowest_foot > lowest;
  }
  const double allowed = (1.0 - share) * static_cast<double>(frames);
  EXPECT_LE(head_low, allowed) << id << ": frames with the head not above the pelvis, of " << frames;
  EXPECT_LE(pelvis_low, allowed) << id << ": frames with the pelvis not above an ankle, of " << frames;
  EXPECT_LE(foot_not_lowest, allowed) << id << ": frames with a joint below the feet, of " << frames;
}

// Feet flagged as in contact (standing) are on the floor: for captures on a flat floor, not those
// that climb onto a box or hold a foot still in the air.
inline void expect_contacts_on_the_floor(const PreparedClip& clip, const std::string& id) {
  const int contact_joints[4] = {LeftAnkle, LeftFoot, RightAnkle, RightFoot};
  for (int64_t f = 0; f < clip.features.rows(); ++f)
    for (int c = 0; c < 4; ++c)
      if (clip.features(f, FeatureLayout::kFootContact + c) > 0.5)
        EXPECT_LT(clip.y(f, contact_joints[c]), 0.2) << id << " frame " << f << " contact " << c;
}

}  // namespace moddm::test
