#include "motion/rig_pose.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>

#include "motion/bvh.h"
#include "motion/foot_contacts.h"
#include "motion/npy.h"
#include "motion/reference_bvh.h"

namespace moddm {
namespace {

using Vec3 = Eigen::Vector3d;

Joints fixture_joints() {
  const NpyArray a = read_npy(std::string(MODDM_FIXTURES) + "/012314_new_joints.npy");
  Joints j(a.dim(0), 3 * kNumJoints);
  for (Eigen::Index i = 0; i < j.size(); ++i) j.data()[i] = a.data[i];
  return j;
}

// Generated motion's bone lengths vary from frame to frame: every joint moved by up to 2 cm.
Joints jittered(Joints joints) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> d(-0.012, 0.012);
  for (Eigen::Index i = 0; i < joints.size(); ++i) joints.data()[i] += d(rng);
  return joints;
}

Vec3 at(const Joints& joints, Eigen::Index t, int j) { return joints.row(t).segment<3>(3 * j).transpose(); }

TEST(RigPose, ReferenceBvhPutsEveryJointWhereTheMotionHasIt) {
  const Joints joints = jittered(fixture_joints());
  const BvhClip clip = reference_bvh_clip(joints, 20.0);
  ASSERT_EQ(clip.num_channels(), 6 * kNumJoints);
  const Eigen::MatrixXd world = world_positions(clip);
  double worst = 0.0;
  for (int j = 0; j < kNumJoints; ++j) {
    const int k = clip.find_joint(Skeleton::joint_names()[j]);
    for (Eigen::Index t = 0; t < joints.rows(); ++t)
      worst = std::max(worst, (world.row(t).segment<3>(3 * k).transpose() - at(joints, t, j)).norm());
  }
  EXPECT_LT(worst, 1e-6);
}

// A Blender-like rig: Y-up armature data in centimetres under a 0.01 scale and a 90 degree X rotation, bone rest
// frames rolled arbitrarily, the spine2 joint unmapped, 1.2 times the reference size.
RigSpec blender_rig() {
  RigSpec spec;
  const Eigen::Matrix3d h3d_to_blender = (Eigen::Matrix3d() << 1, 0, 0, 0, 0, -1, 0, 1, 0).finished();
  spec.reference_to_world = h3d_to_blender;
  const Eigen::Matrix3d turn = Eigen::AngleAxisd(M_PI / 2, Vec3::UnitX()).toRotationMatrix();
  spec.world.topLeftCorner<3, 3>() = 0.01 * turn;
  const auto rest = Skeleton::reference_rest_positions();
  for (int j = 0; j < kNumJoints; ++j) {
    if (j == Spine2) continue;
    RigBone b;
    b.joint = j;
    const int p = Skeleton::parents()[j];
    b.ancestor = p == Spine2 ? Spine1 : p;
    b.head = turn.transpose() * (h3d_to_blender * rest[j] * 1.2) / 0.01;
    b.frame = Eigen::AngleAxisd(0.3 * j, Vec3(1, 2, 3).normalized()).toRotationMatrix();
    spec.bones.push_back(b);
    if (j == LeftAnkle || j == LeftFoot) spec.feet[0].emplace_back(j, b.head);
    if (j == RightAnkle || j == RightFoot) spec.feet[1].emplace_back(j, b.head);
  }
  return spec;
}

// Forward kinematics of a posed rig at frame t in armature space, Blender's way: a bone's pose matrix is its
// parent's times the rest offset from the parent times its own local rotation (a bone without a mapped ancestor
// hangs from bones at rest). Indexed like RigSpec::bones.
std::vector<Eigen::Affine3d> posed_bones(const Rig& rig, const RigPose& pose, Eigen::Index t) {
  const auto& bones = rig.spec().bones;
  std::vector<Eigen::Affine3d> posed(bones.size());
  std::array<int, kNumJoints> index;
  index.fill(-1);
  for (size_t k = 0; k < bones.size(); ++k) index[bones[k].joint] = static_cast<int>(k);
  auto rest_of = [&](const RigBone& b) {
    Eigen::Affine3d rest = Eigen::Affine3d::Identity();
    rest.linear() = b.frame;
    rest.translation() = b.head;
    return rest;
  };
  for (size_t k = 0; k < bones.size(); ++k) {
    const RigBone& b = bones[k];
    const auto q = pose.rotations[k].row(t);
    Eigen::Affine3d basis = Eigen::Affine3d::Identity();
    basis.linear() = Eigen::Quaterniond(q[0], q[1], q[2], q[3]).toRotationMatrix();
    if (pose.locations[k]) basis.translation() = pose.locations[k]->row(t).transpose();
    posed[k] = b.ancestor < 0 ? rest_of(b) * basis
                              : posed[index[b.ancestor]] * rest_of(bones[index[b.ancestor]]).inverse() * rest_of(b) * basis;
  }
  return posed;
}

TEST(RigPose, ScaledRotatedRigFollowsTheBoneDirections) {
  const Rig rig(blender_rig());
  EXPECT_NEAR(rig.scale(), 1.2, 1e-9);
  EXPECT_FALSE(rig.exact());
  const Joints joints = fixture_joints();
  const RigPose pose = rig.pose(joints);
  const auto& bones = rig.spec().bones;
  const Eigen::Matrix3d world3 = rig.spec().world.topLeftCorner<3, 3>();
  std::array<int, kNumJoints> index;
  index.fill(-1);
  for (size_t k = 0; k < bones.size(); ++k) index[bones[k].joint] = static_cast<int>(k);
  double worst = 0.0;
  std::vector<double> lowest;
  for (Eigen::Index t = 0; t < joints.rows(); ++t) {
    const std::vector<Eigen::Affine3d> posed = posed_bones(rig, pose, t);
    std::vector<Vec3> heads(bones.size());
    for (size_t k = 0; k < bones.size(); ++k) heads[k] = posed[k].translation();
    double low = 1e9;
    for (int j : {int(LeftAnkle), int(LeftFoot), int(RightAnkle), int(RightFoot)})
      low = std::min(low, (rig.spec().world * heads[index[j]].homogeneous()).z());
    lowest.push_back(low);
    for (int j = 1; j < kNumJoints; ++j) {
      const int p = Skeleton::parents()[j];
      if (index[j] < 0 || index[p] < 0 || j == LeftCollar || j == RightCollar || p == Pelvis) continue;
      const Vec3 rig_dir = world3 * (heads[index[j]] - heads[index[p]]);
      const Vec3 motion_dir = rig.spec().reference_to_world * (at(joints, t, j) - at(joints, t, p));
      worst = std::max(worst, std::acos(std::clamp(rig_dir.normalized().dot(motion_dir.normalized()), -1.0, 1.0)));
    }
  }
  EXPECT_LT(worst * 180.0 / M_PI, 1.0);
  // Without contacts the lower foot of each frame stands on the rig's floor (its feet's lowest rest point), on
  // average over the frames.
  std::nth_element(lowest.begin(), lowest.begin() + lowest.size() / 2, lowest.end());
  EXPECT_NEAR(lowest[lowest.size() / 2], rig.floor(), 1e-3);
}

TEST(RigPose, FootCleanupHoldsPlantedFeet) {
  const Joints joints = fixture_joints();
  FootContacts contacts = FootContacts::Zero(joints.rows(), 4);
  contacts.topRows(30).setOnes();
  const Joints pinned = pin_feet(joints, contacts);
  for (int ankle : {int(LeftAnkle), int(RightAnkle)})
    for (Eigen::Index t = 1; t < 30; ++t) {
      const Vec3 step = at(pinned, t, ankle) - at(pinned, t - 1, ankle);
      const Vec3 raw_step = at(joints, t, ankle) - at(joints, t - 1, ankle);
      EXPECT_LT(std::hypot(step.x(), step.z()), std::hypot(raw_step.x(), raw_step.z()) + 1e-9);
    }
  for (int j : {int(Pelvis), int(Spine3), int(Head), int(LeftWrist)})
    EXPECT_EQ((pinned.col(3 * j) - joints.col(3 * j)).cwiseAbs().maxCoeff(), 0.0);
  EXPECT_THROW(pin_feet(joints, FootContacts::Zero(3, 4)), std::invalid_argument);
}

// A game rig's feet hang from the root, not from the shins (IK targets): placed where the shin ends and turned as
// the chained foot would be, the posed rig is the chained rig's, frame by frame.
TEST(RigPose, FloatingFeetGoWhereTheShinsEnd) {
  const Rig chained(blender_rig());
  RigSpec spec = blender_rig();
  for (RigBone& b : spec.bones)
    if (b.joint == LeftAnkle || b.joint == RightAnkle) {
      b.ancestor = -1;
      b.floating = true;
    }
  const Rig floating(spec);
  const Joints joints = fixture_joints();
  FootContacts contacts = FootContacts::Zero(joints.rows(), 4);
  contacts.topRows(30).setOnes();
  for (const bool cleanup : {false, true}) {
    RigPoseOptions options;
    options.contacts = contacts;
    options.pin_feet = options.feet_on_floor = cleanup;
    const RigPose a = chained.pose(joints, options), b = floating.pose(joints, options);
    double worst_place = 0.0, worst_turn = 0.0;
    for (Eigen::Index t = 0; t < joints.rows(); ++t) {
      const auto pa = posed_bones(chained, a, t), pb = posed_bones(floating, b, t);
      for (size_t k = 0; k < pa.size(); ++k) {
        worst_place = std::max(worst_place, (pa[k].translation() - pb[k].translation()).norm());
        worst_turn = std::max(worst_turn, (pa[k].linear() - pb[k].linear()).norm());
      }
    }
    EXPECT_LT(worst_place, 1e-6) << "cleanup " << cleanup;  // armature units (cm)
    EXPECT_LT(worst_turn, 1e-9) << "cleanup " << cleanup;
  }
  for (size_t k = 0; k < spec.bones.size(); ++k)
    EXPECT_EQ(floating.located(static_cast<int>(k)), spec.bones[k].joint == Pelvis || spec.bones[k].floating);
  spec.bones[0].floating = true;  // the pelvis cannot float
  EXPECT_THROW(Rig{spec}, std::invalid_argument);
}

TEST(RigPose, RefusesRigsItCannotPose) {
  RigSpec spec = blender_rig();
  spec.bones.erase(spec.bones.begin());  // the pelvis
  EXPECT_THROW(Rig{spec}, std::invalid_argument);
  spec = blender_rig();
  spec.bones[0].connected = true;
  try {
    Rig rig(spec);
    FAIL() << "a connected pelvis was accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("disconnect it in Edit Mode"), std::string::npos) << e.what();
  }
  spec = blender_rig();
  spec.bones[2].head = spec.bones[0].head;  // right hip on the pelvis
  EXPECT_THROW(Rig{spec}, std::invalid_argument);
}

}  // namespace
}  // namespace moddm
