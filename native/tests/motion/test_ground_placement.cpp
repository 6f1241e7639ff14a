#include <gtest/gtest.h>

#include <cmath>

#include "motion/feature_codec.h"
#include "motion/ground_placement.h"
#include "motion/npy.h"

namespace moddm {
namespace {

const std::string kFixtures = MODDM_FIXTURES;

Joints fixture_joints() { return joints_from_npy(read_npy(kFixtures + "/012314_new_joints.npy")); }

Joints placed(const Joints& j, const GroundPlacement& p) {
  Joints out = j;
  for (Eigen::Index f = 0; f < j.rows(); ++f)
    for (int k = 0; k < kNumJoints; ++k)
      out.row(f).segment<3>(3 * k) = p.apply(j.row(f).segment<3>(3 * k).transpose()).transpose();
  return out;
}

double max_error(const Joints& a, const Joints& b) { return (a - b).cwiseAbs().maxCoeff(); }

TEST(GroundPlacement, FitRecoversATurnAndShift) {
  const Joints j = fixture_joints();
  GroundPlacement truth;
  truth.yaw = 2.4;
  truth.shift = {1.5, -3.0};
  const GroundPlacement fit = fit_ground_placement(j, placed(j, truth));
  EXPECT_NEAR(fit.yaw, truth.yaw, 1e-9);
  EXPECT_NEAR(fit.shift.x(), 1.5, 1e-9);
  EXPECT_NEAR(fit.shift.y(), -3.0, 1e-9);
  // A turn by +90 degrees takes +Z to +X.
  GroundPlacement quarter;
  quarter.yaw = M_PI / 2;
  EXPECT_NEAR(quarter.apply({0, 1, 1}).x(), 1.0, 1e-12);
  EXPECT_THROW(fit_ground_placement(j, j.topRows(3)), std::invalid_argument);
}

TEST(Splice, KeepsTheGivenMotionAndPlacesTheNewFramesRigidlyBetween) {
  const Joints j = fixture_joints();
  const Eigen::Index n = j.rows(), nb = 40, na = 30, blend = 10;
  GroundPlacement a, b;
  a.yaw = -0.7;
  a.shift = {0.4, 2.0};
  b.yaw = 3.0;  // the shorter way round from a is through +-pi
  b.shift = {-2.0, 1.0};
  // The given motion: the timeline's own frames placed elsewhere, slightly off where they were re-encoded.
  Joints before = placed(j, a).topRows(nb), after = placed(j, b).bottomRows(na);
  before.topRows(nb - blend).array() += 0.05;
  after.bottomRows(na - blend).array() -= 0.05;
  const Joints out = splice_motion(j, before, after, int(blend));
  EXPECT_LT(max_error(out.topRows(nb - blend), before.topRows(nb - blend)), 1e-12) << "given frames kept exactly";
  EXPECT_LT(max_error(out.bottomRows(na - blend), after.bottomRows(na - blend)), 1e-12);
  // The blend frames were given where the timeline puts them, so they are met exactly.
  EXPECT_LT(max_error(out.middleRows(nb - blend, blend), before.bottomRows(blend)), 1e-9);
  EXPECT_LT(max_error(out.middleRows(n - na, blend), after.topRows(blend)), 1e-9);
  double own = 0, spliced = 0;
  for (Eigen::Index f = nb; f < n - na; ++f) {
    // New frames: heights unchanged, distances between joints unchanged.
    for (int k = 0; k < kNumJoints; ++k) EXPECT_NEAR(out(f, 3 * k + 1), j(f, 3 * k + 1), 1e-9);
    for (int k = 1; k < kNumJoints; ++k)
      EXPECT_NEAR((out.row(f).segment<3>(3 * k) - out.row(f).segment<3>(0)).norm(),
                  (j.row(f).segment<3>(3 * k) - j.row(f).segment<3>(0)).norm(), 1e-9);
  }
  for (Eigen::Index f = nb - blend; f <= n - na + blend; ++f) {
    own = std::max(own, (j.row(f).segment<3>(0) - j.row(f - 1).segment<3>(0)).norm());
    spliced = std::max(spliced, (out.row(f).segment<3>(0) - out.row(f - 1).segment<3>(0)).norm());
  }
  // The placement turns gradually: the pelvis moves per frame no more than its own motion plus a share of the turn.
  EXPECT_LT(spliced, own + 6.0 / double(n - nb - na));
  // Continuing only: the new frames follow the before fit.
  const Joints continued = splice_motion(j, placed(j, a).topRows(nb), Joints(0, 66));
  EXPECT_LT(max_error(continued, placed(j, a)), 1e-9);
  EXPECT_THROW(splice_motion(j.topRows(10), before, after), std::invalid_argument);
  EXPECT_THROW(splice_motion(j, before, after, 0), std::invalid_argument);
}

}  // namespace
}  // namespace moddm
