#include "motion/skeleton.h"

namespace moddm {

const std::vector<std::pair<int, int>>& FeatureLayout::std_groups() {
  static const std::vector<std::pair<int, int>> groups{
      {0, 1}, {1, 3}, {3, 4}, {4, 67}, {67, 193}, {193, 259}, {259, 263}};
  return groups;
}

const std::array<std::string, kNumJoints>& Skeleton::joint_names() {
  static const std::array<std::string, kNumJoints> names{
      "pelvis",     "left_hip",    "right_hip",      "spine1",         "left_knee",  "right_knee",
      "spine2",     "left_ankle",  "right_ankle",    "spine3",         "left_foot",  "right_foot",
      "neck",       "left_collar", "right_collar",   "head",           "left_shoulder", "right_shoulder",
      "left_elbow", "right_elbow", "left_wrist",     "right_wrist"};
  return names;
}

const std::array<int, kNumJoints>& Skeleton::parents() {
  static const std::array<int, kNumJoints> parents{-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7,
                                                   8,  9, 9, 9, 12, 13, 14, 16, 17, 18, 19};
  return parents;
}

const std::vector<std::vector<int>>& Skeleton::kinematic_chains() {
  static const std::vector<std::vector<int>> chains{
      {0, 2, 5, 8, 11}, {0, 1, 4, 7, 10}, {0, 3, 6, 9, 12, 15}, {9, 14, 17, 19, 21}, {9, 13, 16, 18, 20}};
  return chains;
}

const std::array<Eigen::Vector3d, kNumJoints>& Skeleton::raw_offsets() {
  const Eigen::Vector3d x(1, 0, 0), y(0, 1, 0), z(0, 0, 1), o(0, 0, 0);
  static const std::array<Eigen::Vector3d, kNumJoints> offsets{
      o, x, -x, y, -y, -y, y, -y, -y, y, z, z, y, x, -x, z, -y, -y, -y, -y, -y, -y};
  return offsets;
}

const std::array<double, kNumJoints>& Skeleton::reference_bone_lengths() {
  // Bone lengths of HumanML3D's reference subject (its example 000021), parent -> child.
  static const std::array<double, kNumJoints> lengths{
      0.0,      0.103074, 0.109883, 0.131568, 0.393623, 0.390188, 0.143190, 0.432433,
      0.425643, 0.057365, 0.143382, 0.149419, 0.219360, 0.137487, 0.143383, 0.103039,
      0.131614, 0.122984, 0.256840, 0.263092, 0.266012, 0.269876};
  return lengths;
}

std::array<Eigen::Vector3d, kNumJoints> Skeleton::reference_rest_positions() {
  std::array<Eigen::Vector3d, kNumJoints> positions;
  positions[0].setZero();
  for (int j = 1; j < kNumJoints; ++j)
    positions[j] = positions[parents()[j]] + raw_offsets()[j] * reference_bone_lengths()[j];
  return positions;
}

const std::array<int, kNumJoints>& Skeleton::mirror_joints() {
  static const std::array<int, kNumJoints> mirror{0,  2,  1,  3,  5,  4,  6,  8,  7,  9,  11,
                                                  10, 12, 14, 13, 15, 17, 16, 19, 18, 21, 20};
  return mirror;
}

}  // namespace moddm
