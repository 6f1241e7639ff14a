// FeatureCodec against HumanML3D's own output for motion 012314 (fixture), both directions.
#include <gtest/gtest.h>

#include <cmath>
#include <iostream>
#include <string>

#include "motion/feature_codec.h"
#include "motion/quaternion.h"

namespace moddm {
namespace {

const std::string kFixtures = MODDM_FIXTURES;

Joints fixture_joints() { return joints_from_npy(read_npy(kFixtures + "/012314_new_joints.npy")); }
Features fixture_features() { return features_from_npy(read_npy(kFixtures + "/012314_new_joint_vecs.npy")); }

struct Group {
  const char* name;
  int begin, end;
  double tolerance;
};
const Group kGroups[] = {{"root_rot_vel", FeatureLayout::kRootRotVel, FeatureLayout::kRootLinVel, 1e-5},
                         {"root_lin_vel", FeatureLayout::kRootLinVel, FeatureLayout::kRootHeight, 1e-5},
                         {"root_height", FeatureLayout::kRootHeight, FeatureLayout::kRic, 1e-5},
                         {"ric", FeatureLayout::kRic, FeatureLayout::kRot6d, 1e-5},
                         {"rot6d", FeatureLayout::kRot6d, FeatureLayout::kLocalVel, 1e-4},
                         {"local_vel", FeatureLayout::kLocalVel, FeatureLayout::kFootContact, 1e-5},
                         {"foot_contact", FeatureLayout::kFootContact, FeatureLayout::kEnd, 1e-5}};

// Compares rows [0, rows) group by group and prints the largest error of each.
void expect_features_match(const Features& got, const Features& want, int rows, const std::string& label) {
  ASSERT_GE(got.rows(), rows);
  ASSERT_GE(want.rows(), rows);
  for (const Group& g : kGroups) {
    const double err =
        (got.block(0, g.begin, rows, g.end - g.begin) - want.block(0, g.begin, rows, g.end - g.begin)).cwiseAbs().maxCoeff();
    std::cout << "[" << label << "] " << g.name << " max error " << err << "\n";
    EXPECT_LE(err, g.tolerance) << label << ": group " << g.name;
  }
}

TEST(FeatureCodec, DecodingReproducesFixtureJoints) {
  const Features features = fixture_features();
  const Joints want = fixture_joints();
  const Joints got = features_to_joints(features);
  ASSERT_EQ(got.rows(), want.rows());
  ASSERT_EQ(got.cols(), 66);
  const double err = (got - want).cwiseAbs().maxCoeff();
  std::cout << "decode max joint error " << err << " m\n";
  EXPECT_LE(err, 1e-5);
}

TEST(FeatureCodec, EncodingReproducesFixtureFeatures) {
  const Joints joints = fixture_joints();
  const Features want = fixture_features();
  for (bool retarget : {false, true}) {
    const Features got = joints_to_features(joints, retarget);
    ASSERT_EQ(got.rows(), joints.rows() - 1);
    ASSERT_EQ(got.cols(), kFeatureDim);
    // The 80-frame smoothing needs the clip's 171st frame beyond row 89 (REFERENCE.md 2, detail 6).
    expect_features_match(got, want, 90, retarget ? "retarget on" : "retarget off");
  }
}

// Rebuilding the clip's missing last frame from the last row's joint velocities makes every row match.
TEST(FeatureCodec, EncodingWithRebuiltLastFrameMatchesAllRows) {
  const Joints joints = fixture_joints();
  const Features want = fixture_features();
  const int last = static_cast<int>(joints.rows()) - 1;
  double heading = 0;
  for (int t = 0; t < last; ++t) heading += want(t, FeatureLayout::kRootRotVel);
  const quat::Quat to_world = quat::inverse(quat::Quat(std::cos(heading), 0, std::sin(heading), 0));
  Joints extended(joints.rows() + 1, joints.cols());
  extended.topRows(joints.rows()) = joints;
  for (int j = 0; j < kNumJoints; ++j) {
    const Eigen::Vector3d vel = want.row(last).segment<3>(FeatureLayout::kLocalVel + 3 * j).transpose();
    extended.row(last + 1).segment<3>(3 * j) =
        joints.row(last).segment<3>(3 * j) + quat::rotate(to_world, vel).transpose();
  }
  const Features got = joints_to_features(extended, false);
  ASSERT_EQ(got.rows(), want.rows());
  expect_features_match(got, want, static_cast<int>(want.rows()), "all rows");
}

TEST(FeatureCodec, EncodeMotionJointsAreTheDecodedFeatures) {
  const Joints joints = fixture_joints();
  const EncodedMotion encoded = encode_motion(joints);
  ASSERT_EQ(encoded.features.rows(), joints.rows() - 1);
  ASSERT_EQ(encoded.joints.rows(), joints.rows() - 1);
  EXPECT_LE((encoded.joints - features_to_joints(encoded.features)).cwiseAbs().maxCoeff(), 1e-12);
  // The fixture is already canonical, so its own frames come back.
  EXPECT_LE((encoded.joints - joints.topRows(joints.rows() - 1)).cwiseAbs().maxCoeff(), 1e-5);
}

TEST(FeatureCodec, RetargetGivesReferenceBoneLengths) {
  // Stretch the fixture's bones and move it: retargeting restores the reference lengths.
  Joints joints = fixture_joints().topRows(20);
  const auto& parents = Skeleton::parents();
  Joints stretched = joints;
  for (int j = 1; j < kNumJoints; ++j)
    for (int t = 0; t < joints.rows(); ++t)
      stretched.row(t).segment<3>(3 * j) =
          stretched.row(t).segment<3>(3 * parents[j]) +
          1.3 * (joints.row(t).segment<3>(3 * j) - joints.row(t).segment<3>(3 * parents[j]));
  const Joints out = retarget_to_reference(stretched);
  for (int t = 0; t < out.rows(); ++t)
    for (int j = 1; j < kNumJoints; ++j) {
      const double len = (out.row(t).segment<3>(3 * j) - out.row(t).segment<3>(3 * parents[j])).norm();
      EXPECT_NEAR(len, Skeleton::reference_bone_lengths()[j], 1e-9) << "frame " << t << " joint " << j;
    }
  // Bone directions are kept.
  const Eigen::Vector3d d_in = stretched.row(5).segment<3>(3 * LeftWrist) - stretched.row(5).segment<3>(3 * LeftElbow);
  const Eigen::Vector3d d_out = out.row(5).segment<3>(3 * LeftWrist) - out.row(5).segment<3>(3 * LeftElbow);
  EXPECT_NEAR(d_in.normalized().dot(d_out.normalized()), 1.0, 1e-12);
  // The root trajectory is scaled by the leg ratio (1 / 1.3 here).
  EXPECT_NEAR(out(7, 0), stretched(7, 0) / 1.3, 1e-6);
  // On the reference skeleton already, retargeting changes almost nothing.
  EXPECT_LE((retarget_to_reference(joints) - joints).cwiseAbs().maxCoeff(), 1e-5);
}

TEST(FeatureCodec, EncodingIsInvariantToPlacementAndHeading) {
  const Joints joints = fixture_joints().topRows(60);
  Joints moved = joints;
  const quat::Quat turn = quat::about_y(1.1);
  for (int t = 0; t < joints.rows(); ++t)
    for (int j = 0; j < kNumJoints; ++j)
      moved.row(t).segment<3>(3 * j) =
          (quat::rotate(turn, joints.row(t).segment<3>(3 * j).transpose()) + Eigen::Vector3d(3.0, 0.7, -2.0)).transpose();
  EXPECT_LE((joints_to_features(moved) - joints_to_features(joints)).cwiseAbs().maxCoeff(), 1e-9);
}

TEST(FeatureCodec, MirrorTwiceIsIdentity) {
  const Joints joints = fixture_joints();
  const Joints mirrored = mirror_joints(joints);
  EXPECT_EQ(mirror_joints(mirrored), joints);
  EXPECT_DOUBLE_EQ(mirrored(3, 3 * LeftWrist), -joints(3, 3 * RightWrist));
  EXPECT_DOUBLE_EQ(mirrored(3, 3 * LeftWrist + 1), joints(3, 3 * RightWrist + 1));
  // The mirrored clip encodes with swapped foot contacts.
  const Features f = joints_to_features(joints, false);
  const Features fm = joints_to_features(mirrored, false);
  EXPECT_EQ(fm.col(FeatureLayout::kFootContact), f.col(FeatureLayout::kFootContact + 2));
  EXPECT_NEAR((fm.col(FeatureLayout::kRootRotVel) + f.col(FeatureLayout::kRootRotVel)).cwiseAbs().maxCoeff(), 0, 1e-9);
}

TEST(FeatureCodec, NpyRoundTrip) {
  const Joints joints = fixture_joints();
  EXPECT_EQ(joints_from_npy(joints_to_npy(joints)), joints);
  const NpyArray flat{{joints.rows(), 66}, joints_to_npy(joints).data};
  EXPECT_EQ(joints_from_npy(flat), joints);
  const Features features = fixture_features();
  EXPECT_EQ(features_from_npy(features_to_npy(features)), features);
  EXPECT_EQ(joints_to_npy(joints).shape, (std::vector<int64_t>{joints.rows(), 22, 3}));
}

template <typename F>
std::string error_of(F&& f) {
  try {
    f();
  } catch (const std::invalid_argument& e) {
    return e.what();
  }
  return "";
}

TEST(FeatureCodec, BadInputErrors) {
  EXPECT_NE(error_of([] { features_to_joints(Features::Zero(3, 262)); }).find("263"), std::string::npos);
  EXPECT_NE(error_of([] { features_to_joints(Features(0, 263)); }).find("at least one row"), std::string::npos);
  Features nan_features = Features::Zero(4, 263);
  nan_features(2, 7) = std::nan("");
  EXPECT_NE(error_of([&] { features_to_joints(nan_features); }).find("non-finite"), std::string::npos);

  const Joints one_frame = fixture_joints().topRows(1);
  EXPECT_NE(error_of([&] { joints_to_features(one_frame); }).find("at least 2"), std::string::npos);
  EXPECT_NE(error_of([] { joints_to_features(Joints::Zero(5, 63)); }).find("66 columns"), std::string::npos);
  Joints inf_joints = fixture_joints().topRows(5);
  inf_joints(1, 4) = INFINITY;
  EXPECT_NE(error_of([&] { joints_to_features(inf_joints); }).find("non-finite"), std::string::npos);
  EXPECT_NE(error_of([] { retarget_to_reference(Joints::Zero(3, 66)); }).find("zero length"), std::string::npos);
  EXPECT_NE(error_of([] { mirror_joints(Joints::Zero(3, 60)); }).find("66 columns"), std::string::npos);

  EXPECT_NE(error_of([] { joints_from_npy(NpyArray{{4, 21, 3}, std::vector<double>(252)}); }).find("(4, 21, 3)"),
            std::string::npos);
  EXPECT_NE(error_of([] { features_from_npy(NpyArray{{263}, std::vector<double>(263)}); }).find("(N, 263)"),
            std::string::npos);
  NpyArray nan_joints{{2, 22, 3}, std::vector<double>(132, 0.0)};
  nan_joints.data[5] = std::nan("");
  EXPECT_NE(error_of([&] { joints_from_npy(nan_joints); }).find("non-finite"), std::string::npos);
}

}  // namespace
}  // namespace moddm
