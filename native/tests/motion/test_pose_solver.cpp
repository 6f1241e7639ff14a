#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <stdexcept>

#include "motion/npy.h"
#include "motion/pose_solver.h"
#include "motion/reference_bvh.h"

using namespace moddm;
using Eigen::Quaterniond;
using Eigen::Vector3d;

namespace {

const double kPi = std::acos(-1.0);

Joints fixture_joints() {
  const NpyArray a = read_npy(std::string(MODDM_FIXTURES) + "/012314_new_joints.npy");
  Joints j(a.dim(0), 3 * kNumJoints);
  for (int64_t i = 0; i < a.size(); ++i) j.data()[i] = a.data[i];
  return j;
}

double max_joint_error(const Joints& a, const Joints& b) {
  double worst = 0;
  for (Eigen::Index t = 0; t < a.rows(); ++t)
    for (int j = 0; j < kNumJoints; ++j)
      worst = std::max(worst, (a.row(t).segment<3>(3 * j) - b.row(t).segment<3>(3 * j)).norm());
  return worst;
}

double angle_between(const Quaterniond& a, const Quaterniond& b) { return a.angularDistance(b); }

// Largest frame-to-frame change of any local rotation (radians).
double max_step(const PoseSequence& pose) {
  double worst = 0;
  for (int t = 1; t < pose.frames(); ++t)
    for (int j = 0; j < kNumJoints; ++j)
      worst = std::max(worst, angle_between(pose.local_rotations[t][j], pose.local_rotations[t - 1][j]));
  return worst;
}

PoseSequence identity_pose(int frames) {
  PoseSequence pose;
  pose.root_translation = Eigen::MatrixXd::Zero(frames, 3);
  pose.root_translation.col(1).setConstant(0.95);
  std::array<Quaterniond, kNumJoints> rest;
  rest.fill(Quaterniond::Identity());
  pose.local_rotations.assign(frames, rest);
  return pose;
}

Quaterniond about(const Vector3d& axis, double radians) {
  return Quaterniond(Eigen::AngleAxisd(radians, axis.normalized()));
}

void expect_same_rotation(const Quaterniond& a, const Quaterniond& b, double tol, const std::string& what) {
  EXPECT_LT(angle_between(a, b), tol) << what;
}

}  // namespace

TEST(PoseSolver, ReproducesFixtureJoints) {
  const Joints joints = fixture_joints();
  const PoseSequence pose = solve_pose(joints);
  ASSERT_EQ(pose.frames(), joints.rows());
  const double err = max_joint_error(forward_kinematics(pose), joints);
  std::cout << "fixture 012314: max joint error " << err << " m\n";
  // The file stores float32 positions: its bone lengths scatter by up to 2e-6 m about skeleton.h's.
  EXPECT_LT(err, 5e-6);
}

TEST(PoseSolver, QuaternionsAreContinuousOverFixture) {
  const PoseSequence pose = solve_pose(fixture_joints());
  for (int t = 1; t < pose.frames(); ++t)
    for (int j = 0; j < kNumJoints; ++j) {
      EXPECT_GE(pose.local_rotations[t][j].dot(pose.local_rotations[t - 1][j]), 0.0) << t << " " << j;
      EXPECT_NEAR(pose.local_rotations[t][j].norm(), 1.0, 1e-12);
    }
  // A twist flip turns a bone by 180 degrees in one frame. The clip has a fast arm swing (the wrist at
  // 10 m/s) whose elbow straightens and bends the other way, a real turn of ~110 degrees; the rest is slow.
  EXPECT_LT(max_step(pose), 0.7 * kPi);
  int fast = 0;
  for (int t = 1; t < pose.frames(); ++t)
    for (int j = 0; j < kNumJoints; ++j)
      fast += angle_between(pose.local_rotations[t][j], pose.local_rotations[t - 1][j]) > 30.0 * kPi / 180.0;
  EXPECT_LT(fast, pose.frames() * kNumJoints / 100);
}

TEST(PoseSolver, RecoversPelvisYawFromHipLine) {
  PoseSequence truth = identity_pose(1);
  truth.local_rotations[0][Pelvis] = about(Vector3d::UnitY(), kPi / 2);
  const PoseSequence solved = solve_pose(forward_kinematics(truth));
  for (int j = 0; j < kNumJoints; ++j)
    expect_same_rotation(solved.local_rotations[0][j], truth.local_rotations[0][j], 1e-9,
                         Skeleton::joint_names()[j]);
}

TEST(PoseSolver, RecoversKnownRotationSequence) {
  const int frames = 40;
  PoseSequence truth = identity_pose(frames);
  for (int t = 0; t < frames; ++t) {
    const double s = static_cast<double>(t) / (frames - 1);
    auto& q = truth.local_rotations[t];
    truth.root_translation.row(t) = Eigen::RowVector3d(0.3 * s, 0.9, 0.5 * s);
    q[Pelvis] = about(Vector3d::UnitY(), kPi / 2 * s) * about(Vector3d::UnitX(), 0.2 * s);
    // Hip flexion and knee bend about the bend axis (+x): the bend plane fixes the twist.
    q[LeftKnee] = about(Vector3d::UnitX(), -1.2 * s - 0.3);
    q[LeftAnkle] = about(Vector3d::UnitX(), 1.0 * s + 0.4);
    // Shoulder raised sideways with the upper arm twisted, elbow bent forward: twist from the arm plane.
    q[LeftElbow] = about(Vector3d::UnitZ(), 1.0 * s) * about(Vector3d::UnitY(), 0.8 * s);
    q[LeftWrist] = about(Vector3d::UnitX(), -0.9 - 0.5 * s);
    q[RightElbow] = about(Vector3d::UnitZ(), -0.6 * s);
    q[RightWrist] = about(Vector3d::UnitX(), -1.1);
  }
  const Joints joints = forward_kinematics(truth);
  const PoseSequence solved = solve_pose(joints);
  EXPECT_LT(max_joint_error(forward_kinematics(solved), joints), 1e-9);
  const auto world_truth = world_rotations(truth), world_solved = world_rotations(solved);
  for (int t = 0; t < frames; ++t)
    for (int j : {int(Pelvis), int(LeftKnee), int(LeftAnkle), int(LeftElbow), int(LeftWrist), int(RightElbow),
                  int(RightWrist)})
      expect_same_rotation(world_solved[t][j], world_truth[t][j], 1e-7,
                           Skeleton::joint_names()[j] + " frame " + std::to_string(t));
}

TEST(PoseSolver, StraightLimbsDoNotFlip) {
  // Straight limbs throughout, the body turning and the legs and arms swinging about: the bend plane is
  // undefined, so the twist must stay where it was instead of jumping.
  const int frames = 120;
  PoseSequence truth = identity_pose(frames);
  std::mt19937 rng(7);
  std::normal_distribution<double> jitter(0.0, 2e-4);
  for (int t = 0; t < frames; ++t) {
    const double s = 2 * kPi * t / frames;
    auto& q = truth.local_rotations[t];
    q[Pelvis] = about(Vector3d::UnitY(), s);
    q[LeftKnee] = about(Vector3d::UnitX(), 0.8 * std::sin(s));
    q[RightKnee] = about(Vector3d(1, 0, 0.3), -0.8 * std::sin(s));
    q[LeftElbow] = about(Vector3d::UnitZ(), 1.4 * std::sin(0.5 * s));
    q[RightElbow] = about(Vector3d(0.2, 0, 1), -1.5 * std::sin(s));
  }
  Joints joints = forward_kinematics(truth);
  for (Eigen::Index i = 0; i < joints.size(); ++i) joints.data()[i] += jitter(rng);  // sub-millimetre noise
  const PoseSequence solved = solve_pose(joints);
  EXPECT_LT(max_step(solved), 10.0 * kPi / 180.0);
  EXPECT_LT(max_joint_error(forward_kinematics(solved), joints), 2e-3);
}

TEST(PoseSolver, LimbStraighteningAndBendingAgainKeepsTwist) {
  const int frames = 60;
  PoseSequence truth = identity_pose(frames);
  for (int t = 0; t < frames; ++t) {
    const double bend = 1.2 * std::abs(std::cos(kPi * t / (frames - 1)));  // bent, straight, bent
    truth.local_rotations[t][LeftAnkle] = about(Vector3d::UnitX(), bend);
    truth.local_rotations[t][LeftWrist] = about(Vector3d::UnitX(), -bend);
  }
  const PoseSequence solved = solve_pose(forward_kinematics(truth));
  EXPECT_LT(max_step(solved), 10.0 * kPi / 180.0);
  const auto world = world_rotations(solved);
  for (int j : {int(LeftKnee), int(LeftElbow)}) {
    expect_same_rotation(world.front()[j], Quaterniond::Identity(), 1e-9, "first frame");
    expect_same_rotation(world.back()[j], Quaterniond::Identity(), 1e-9, "last frame");
  }
}

TEST(PoseSolver, CustomRestPoseReproducesPositions) {
  const Joints joints = fixture_joints();
  // The reference skeleton with the arms in a T-pose, then in an A-pose: same lengths, other directions.
  for (double arm_angle : {0.0, 0.7}) {
    auto rest = Skeleton::reference_rest_positions();
    const auto& lengths = Skeleton::reference_bone_lengths();
    for (int side : {0, 1}) {
      const double x = side == 0 ? 1.0 : -1.0;
      const Vector3d dir(x * std::cos(arm_angle), -std::sin(arm_angle), 0);
      const int shoulder = side == 0 ? LeftShoulder : RightShoulder;
      const int elbow = side == 0 ? LeftElbow : RightElbow;
      const int wrist = side == 0 ? LeftWrist : RightWrist;
      const int collar = side == 0 ? LeftCollar : RightCollar;
      rest[shoulder] = rest[collar] + Vector3d(x, 0, 0) * lengths[shoulder];
      rest[elbow] = rest[shoulder] + dir * lengths[elbow];
      rest[wrist] = rest[elbow] + dir * lengths[wrist];
    }
    const PoseSequence pose = solve_pose(joints, rest);
    EXPECT_LT(max_joint_error(forward_kinematics(pose, rest), joints), 5e-6) << "arm angle " << arm_angle;
    EXPECT_LT(max_step(pose), 0.7 * kPi);
    // The same motion on the reference rest gives the same world bone directions.
    const auto a = world_rotations(pose), b = world_rotations(solve_pose(joints));
    const Vector3d rest_dir = (rest[LeftElbow] - rest[LeftShoulder]).normalized();
    const Vector3d ref_dir = -Vector3d::UnitY();
    EXPECT_LT(((a[30][LeftElbow] * rest_dir) - (b[30][LeftElbow] * ref_dir)).norm(), 1e-9);
  }
}

TEST(PoseSolver, BoneLengthsThatDeviateStayClose) {
  // Joints decoded from generated features do not keep bone lengths exactly: scale every bone per frame.
  const Joints joints = fixture_joints();
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> scale(0.98, 1.02);
  const auto& parents = Skeleton::parents();
  Joints stretched = joints;
  for (Eigen::Index t = 0; t < joints.rows(); ++t)
    for (int j = 1; j < kNumJoints; ++j) {
      const Eigen::RowVector3d bone = joints.row(t).segment<3>(3 * j) - joints.row(t).segment<3>(3 * parents[j]);
      stretched.row(t).segment<3>(3 * j) = stretched.row(t).segment<3>(3 * parents[j]) + scale(rng) * bone;
    }
  const double err = max_joint_error(forward_kinematics(solve_pose(stretched)), stretched);
  std::cout << "bones scaled by 0.98..1.02 per frame: max joint error " << err << " m\n";
  EXPECT_LT(err, 0.02);
}

TEST(PoseSolver, RejectsBadInput) {
  EXPECT_THROW(solve_pose(Joints::Zero(4, 65)), std::invalid_argument);
  EXPECT_THROW(solve_pose(Joints::Zero(0, 66)), std::invalid_argument);
  Joints joints = fixture_joints();
  joints(5, 17) = std::nan("");
  try {
    solve_pose(joints);
    FAIL() << "NaN accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("frame 5"), std::string::npos) << e.what();
  }
  auto rest = Skeleton::reference_rest_positions();
  rest[LeftKnee] = rest[LeftHip];
  EXPECT_THROW(solve_pose(fixture_joints(), rest), std::invalid_argument);
  PoseSequence pose = identity_pose(3);
  pose.root_translation.resize(2, 3);
  EXPECT_THROW(forward_kinematics(pose), std::invalid_argument);
}

TEST(ReferenceBvh, ReadsBackToTheJoints) {
  const Joints joints = fixture_joints();
  const std::string path = ::testing::TempDir() + "/reference_012314.bvh";
  write_reference_bvh(path, joints, 20.0);
  const BvhClip clip = read_bvh(path);
  ASSERT_EQ(clip.joints.size(), static_cast<size_t>(kNumJoints));
  EXPECT_EQ(clip.frames, joints.rows());
  EXPECT_NEAR(clip.frame_time, 0.05, 1e-12);
  EXPECT_EQ(clip.num_channels(), 6 * kNumJoints);  // positions and rotations on every joint
  // The file lists joints depth-first: map them back to skeleton order by name.
  std::array<int, kNumJoints> in_file;
  for (int j = 0; j < kNumJoints; ++j) {
    in_file[j] = clip.find_joint(Skeleton::joint_names()[j]);
    ASSERT_GE(in_file[j], 0) << Skeleton::joint_names()[j];
  }
  for (int j = 1; j < kNumJoints; ++j) {
    const BvhJoint& b = clip.joints[in_file[j]];
    EXPECT_EQ(b.parent, in_file[Skeleton::parents()[j]]) << b.name;
    EXPECT_EQ(b.channels.size(), 6u);
    EXPECT_NEAR(b.offset.norm(), Skeleton::reference_bone_lengths()[j], 1e-9) << b.name;
  }
  for (int leaf : {int(LeftFoot), int(RightFoot), int(Head), int(LeftWrist), int(RightWrist)})
    EXPECT_TRUE(clip.joints[in_file[leaf]].has_end_site) << Skeleton::joint_names()[leaf];
  const Eigen::MatrixXd file_world = world_positions(clip);
  Joints world(file_world.rows(), 3 * kNumJoints);
  for (int j = 0; j < kNumJoints; ++j) world.middleCols<3>(3 * j) = file_world.middleCols<3>(3 * in_file[j]);
  const double err = max_joint_error(world, joints);
  std::cout << "reference BVH read back: max joint error " << err << " m\n";
  EXPECT_LT(err, 1e-4);
  // Unwrapped Euler angles: no channel jumps by 180 degrees or more between frames.
  const Eigen::MatrixXd steps = (clip.motion.bottomRows(clip.frames - 1) - clip.motion.topRows(clip.frames - 1))
                                    .rightCols(clip.num_channels() - 3).cwiseAbs();
  EXPECT_LT(steps.maxCoeff(), 180.0);
}

TEST(ReferenceBvh, RejectsBadFps) {
  EXPECT_THROW(reference_bvh(fixture_joints(), 0.0), std::invalid_argument);
  EXPECT_THROW(reference_bvh(Joints::Zero(3, 60), 20.0), std::invalid_argument);
}
