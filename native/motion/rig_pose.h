// The rig-pose stage: joint positions (optionally with foot contacts) onto any rig whose bones play some of the
// skeleton's joints -> per-bone local rotations and free bones' locations, every frame. The Blender add-on and the
// reference BVH writer (the reference skeleton is one such rig) both go through it.
#pragma once
#include <Eigen/Core>
#include <Eigen/Geometry>
#include <array>
#include <optional>
#include <vector>

#include "motion/foot_contacts.h"
#include "motion/pose_solver.h"
#include "motion/skeleton.h"

namespace moddm {

// One bone of the rig that plays a skeleton joint. Rest quantities are in armature space (the rig's own
// coordinates: any units, axes and object transform; RigSpec::world places them).
struct RigBone {
  int joint = -1;     // the skeleton joint it plays
  int ancestor = -1;  // the joint of its nearest mapped ancestor bone in the rig; -1 for none
  Eigen::Vector3d head = Eigen::Vector3d::Zero();
  Eigen::Matrix3d frame = Eigen::Matrix3d::Identity();  // rest axes as columns (Blender's bone matrix_local)
  bool connected = false;  // its head is fixed to its parent's tail, so it cannot be given a location
  // It hangs from bones that stay at rest rather than from the joint before it (a game rig's foot, an IK target
  // parented to the root): it is placed where the rig's own chain puts its joint and turned in armature space.
  bool floating = false;
};

// A bone that plays no joint but turns with one, below a mapped ancestor: a control between mapped bones (a
// generated Rigify rig's hip control hangs below its lower spine control, which plays spine1).
struct RigFollower {
  int turns_with = -1;  // the joint whose world turn it takes
  int ancestor = -1;    // the joint of its nearest mapped ancestor bone; -1 for none
  Eigen::Matrix3d frame = Eigen::Matrix3d::Identity();  // rest axes as columns
};

struct RigSpec {
  std::vector<RigBone> bones;  // one per mapped joint; the pelvis is required
  std::vector<RigFollower> followers;
  Eigen::Matrix4d world = Eigen::Matrix4d::Identity();  // armature space -> world (scale, rotation, place)
  // Reference axes (Y up, facing +Z) -> world axes: Blender's (x, y, z) -> (x, -z, y), identity for a Y-up world.
  Eigen::Matrix3d reference_to_world = Eigen::Matrix3d::Identity();
  // Per foot (left, right): armature-space points of the foot's bones (the ankle's bone and all under it) and the
  // joint whose bone carries each. The rig's floor is their lowest point at rest.
  std::array<std::vector<std::pair<int, Eigen::Vector3d>>, 2> feet;
};

// What the rig stage writes, per frame: for bone k of RigSpec::bones, rotations[k] (frames x 4, w x y z) is its
// pose rotation relative to its rest in its own frame (Blender's pose-bone rotation_quaternion), sign-continuous;
// locations[k] (frames x 3, in the bone's rest frame and armature units) is set for located bones.
struct RigPose {
  std::vector<Eigen::MatrixXd> rotations;
  std::vector<std::optional<Eigen::MatrixXd>> locations;
  std::vector<Eigen::MatrixXd> follower_rotations;  // per RigSpec::followers, as rotations
  Eigen::Vector3d offset = Eigen::Vector3d::Zero();  // world offset of the motion as keyed from the scaled joints
  Joints joints;  // the joints posed (after the foot cleanup), reference axes
};

struct RigPoseOptions {
  std::optional<FootContacts> contacts;  // where the feet are planted (one row per frame)
  bool pin_feet = false;                 // the foot cleanup: hold planted feet (needs contacts)
  // A rig other than an exact one (below) stands where it was at rest, its planted feet on its own floor on
  // average; feet_on_floor: frame by frame, moving the pelvis by at most kSettleLimit (scaled to the rig).
  bool feet_on_floor = false;
  static constexpr double kSettleLimit = 0.04;
};

class Rig {
 public:
  // Throws std::invalid_argument naming the problem: no pelvis bone, a connected pelvis, two mapped joints at
  // one point, a joint mapped twice or out of range.
  explicit Rig(RigSpec spec);

  // The reference skeleton as a rig: a bone per joint at the reference rest pose, rest frames aligned with the
  // reference axes, none connected.
  static Rig reference();

  // Joints (frames x 66, metres, Y up, facing +Z) -> the rig's pose. Throws std::invalid_argument for bad joints
  // (see solve_pose) or contacts of another length.
  RigPose pose(const Joints& joints, const RigPoseOptions& options = {}) const;

  const RigSpec& spec() const { return spec_; }
  // Rig size against the reference skeleton: the ratio of the legs (hip -> knee -> ankle), else of all bones.
  double scale() const { return scale_; }
  // Every joint mapped with the reference proportions: every free bone is located and the joints land exactly.
  bool exact() const { return exact_; }
  bool located(int bone) const { return located_[bone]; }
  // The rest pose the solver works against: the rig's bone directions with the reference bone lengths,
  // reference axes (unmapped joints follow the reference offsets).
  const std::array<Eigen::Vector3d, kNumJoints>& solve_rest() const { return solve_rest_; }
  double floor() const { return floor_; }  // world height of the feet's lowest rest point

 private:
  // Armature-space heads of the mapped joints at frame t, the rig's own bones carried by the solved rotations
  // from the pelvis head at `pelvis` (unmapped joints are left zero).
  std::array<Eigen::Vector3d, kNumJoints> chain_heads(const std::array<Eigen::Quaterniond, kNumJoints>& carried,
                                                      const Eigen::Vector3d& pelvis) const;
  // World height of each foot's lowest point per frame, for a pose whose pelvis head is at `pelvis` (armature).
  std::array<Eigen::VectorXd, 2> foot_heights(const std::vector<std::array<Eigen::Quaterniond, kNumJoints>>& carried,
                                              const Eigen::MatrixXd& pelvis) const;

  RigSpec spec_;
  std::array<int, kNumJoints> bone_of_;  // index into spec_.bones, -1 unmapped
  // Per bone, the joint whose bone carries its head: its ancestor, a floating bone's nearest mapped joint up the
  // skeleton, -1 for bones placed with the pelvis.
  std::vector<int> carrier_;
  double scale_ = 1.0;
  bool exact_ = false;
  std::vector<bool> located_;
  std::array<Eigen::Vector3d, kNumJoints> solve_rest_;
  Eigen::Matrix3d to_armature_;  // reference axes -> armature axes (rotation)
  Eigen::Matrix4d world_inverse_;
  Eigen::Vector3d up_;           // world up
  std::vector<Eigen::Quaterniond> conjugation_;  // reference axes -> bone rest frame, per bone
  std::vector<Eigen::Quaterniond> follower_conjugation_;
  double floor_ = 0.0;
  Eigen::Vector3d rest_pelvis_world_;
};

// The world rotation a joint-rotation rig (BVH, Blender) gives each joint from solve_pose's bone rotations: the
// bone leaving it; a chain's end keeps the bone ending at it; the pelvis its own orientation (hip line and
// spine); the chest (spine3), whose three child bones move together, aimed at the neck and turned about it by the
// collar line.
// `rest` is the rest pose the pose was solved against, `joints` the solved joints.
std::vector<std::array<Eigen::Quaterniond, kNumJoints>> joint_rotations(
    const PoseSequence& pose, const Joints& joints, const std::array<Eigen::Vector3d, kNumJoints>& rest);

}  // namespace moddm
