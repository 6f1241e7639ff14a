// The 22-joint SMPL skeleton of HumanML3D: the single definition every other part reads
// (C++ directly, Python through the module). Y up, metres, facing +Z.
#pragma once
#include <Eigen/Core>
#include <array>
#include <string>
#include <vector>

namespace moddm {

// Joint positions: one row per frame, 22 joints x (x, y, z) = 66 columns, metres, Y up.
using Joints = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
// HumanML3D features: one row per frame, 263 columns (see FeatureLayout).
using Features = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

constexpr int kNumJoints = 22;
constexpr int kFeatureDim = 263;
constexpr int kFps = 20;
constexpr int kFramesPerToken = 4;
constexpr int kMinFrames = 40;
constexpr int kMaxFrames = 196;

enum Joint : int {
  Pelvis = 0, LeftHip, RightHip, Spine1, LeftKnee, RightKnee, Spine2, LeftAnkle, RightAnkle, Spine3,
  LeftFoot, RightFoot, Neck, LeftCollar, RightCollar, Head, LeftShoulder, RightShoulder, LeftElbow,
  RightElbow, LeftWrist, RightWrist
};

// Column ranges of the 263-dim feature vector (REFERENCE.md section 2).
struct FeatureLayout {
  static constexpr int kRootRotVel = 0;      // 1 dim
  static constexpr int kRootLinVel = 1;      // 2 dims (x, z)
  static constexpr int kRootHeight = 3;      // 1 dim
  static constexpr int kRic = 4;             // 21 x 3
  static constexpr int kRot6d = 67;          // 21 x 6
  static constexpr int kLocalVel = 193;      // 22 x 3
  static constexpr int kFootContact = 259;   // 4
  static constexpr int kEnd = 263;
  // Groups whose std is averaged when normalising, as HumanML3D does: [begin, end) pairs.
  static const std::vector<std::pair<int, int>>& std_groups();
};

struct Skeleton {
  static const std::array<std::string, kNumJoints>& joint_names();
  static const std::array<int, kNumJoints>& parents();  // -1 for the pelvis
  static const std::vector<std::vector<int>>& kinematic_chains();
  // Unit directions of each bone in HumanML3D's raw-offset T-pose (index = child joint).
  static const std::array<Eigen::Vector3d, kNumJoints>& raw_offsets();
  // Bone lengths (m) of the uniform reference skeleton, index = child joint; 0 for the pelvis.
  static const std::array<double, kNumJoints>& reference_bone_lengths();
  // Reference rest pose: raw offset direction x reference length, accumulated along the chains.
  static std::array<Eigen::Vector3d, kNumJoints> reference_rest_positions();
  // Left/right counterpart of each joint (used for mirroring).
  static const std::array<int, kNumJoints>& mirror_joints();
  static constexpr std::array<int, 2> kFeet{LeftFoot, RightFoot};
  static constexpr std::array<int, 2> kAnkles{LeftAnkle, RightAnkle};
  // Joints used for the facing direction: right hip, left hip, right shoulder, left shoulder.
  static constexpr std::array<int, 4> kFaceJoints{RightHip, LeftHip, RightShoulder, LeftShoulder};
};

}  // namespace moddm
