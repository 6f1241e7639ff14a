#include <gtest/gtest.h>

#include "eval/motion_physics.h"

namespace moddm::physics {
namespace {

// A standing figure: every joint at height 1 m except the toes, at `toe_height`.
Joints standing(int frames, double toe_height) {
  Joints j = Joints::Zero(frames, 3 * kNumJoints);
  for (int t = 0; t < frames; ++t)
    for (int k = 0; k < kNumJoints; ++k) j(t, 3 * k + 1) = 1.0;
  for (int foot : Skeleton::kFeet) j.col(3 * foot + 1).setConstant(toe_height);
  return j;
}

TEST(FootSkating, StaticFootDoesNotSkate) {
  EXPECT_DOUBLE_EQ(measure_physics(standing(30, 0.01)).foot_skating_ratio, 0.0);
}

TEST(FootSkating, SlidingFootOnTheFloorSkates) {
  Joints j = standing(21, 0.01);
  for (int t = 0; t < 21; ++t) j(t, 3 * LeftFoot) = 0.04 * t;  // 4 cm per frame along x
  EXPECT_DOUBLE_EQ(measure_physics(j).foot_skating_ratio, 1.0);
  // Half the steps slow (1 cm per frame): those do not count.
  for (int t = 0; t < 21; ++t) j(t, 3 * LeftFoot) = t < 11 ? 0.04 * t : 0.4 + 0.01 * (t - 10);
  EXPECT_DOUBLE_EQ(measure_physics(j).foot_skating_ratio, 0.5);
}

TEST(FootSkating, LiftedFootMovingFastIsNotSkating) {
  Joints j = standing(21, 0.20);
  for (int t = 0; t < 21; ++t) j(t, 3 * RightFoot + 2) = 0.1 * t;
  EXPECT_DOUBLE_EQ(measure_physics(j).foot_skating_ratio, 0.0);
}

TEST(FloorPenetration, IsMeanDepthOfLowestJoint) {
  Joints j = standing(10, 0.0);
  for (int t = 0; t < 5; ++t) j(t, 3 * LeftFoot + 1) = -0.02;
  EXPECT_NEAR(measure_physics(j).floor_penetration_m, 0.01, 1e-12);
}

TEST(Jerk, CubicTrajectoryHasConstantJerk) {
  // x(t) = c t^3 (t in frames): third difference 6c per frame^3 -> 6c * 20^3 m/s^3, for every joint.
  const double c = 1e-4;
  Joints j = standing(12, 0.5);
  for (int t = 0; t < 12; ++t)
    for (int k = 0; k < kNumJoints; ++k) j(t, 3 * k) = c * t * t * t;
  EXPECT_NEAR(measure_physics(j).jerk, 6 * c * 8000, 1e-9);
  // Constant velocity: no jerk.
  for (int t = 0; t < 12; ++t)
    for (int k = 0; k < kNumJoints; ++k) j(t, 3 * k) = 0.03 * t;
  EXPECT_NEAR(measure_physics(j).jerk, 0.0, 1e-9);
}

TEST(Physics, PoolsOverMotionsByFrames) {
  Joints still = standing(11, 0.01), sliding = standing(11, 0.01);
  for (int t = 0; t < 11; ++t) sliding(t, 3 * LeftFoot) = 0.05 * t;
  MotionPhysics p = measure_physics(std::vector<Joints>{still, sliding});
  EXPECT_DOUBLE_EQ(p.foot_skating_ratio, 0.5);
  EXPECT_EQ(p.frames, 22);
  EXPECT_THROW(measure_physics(std::vector<Joints>{}), std::invalid_argument);
}

}  // namespace
}  // namespace moddm::physics
