#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>

#include "motion/feature_codec.h"
#include "motion/motion_file.h"
#include "motion/npy.h"
#include "motion/reference_bvh.h"

namespace moddm {
namespace {

const std::string kFixtures = MODDM_FIXTURES;

double max_error(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b) { return (a - b).cwiseAbs().maxCoeff(); }

TEST(MotionFile, ReadsFeaturesJointsAndReferenceBvh) {
  const auto dir = std::filesystem::temp_directory_path() / ("moddm_motion_file_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  const Joints j = joints_from_npy(read_npy(kFixtures + "/012314_new_joints.npy"));
  const Features f = features_from_npy(read_npy(kFixtures + "/012314_new_joint_vecs.npy"));
  const MotionFile from_features = read_motion_file(kFixtures + "/012314_new_joint_vecs.npy");
  EXPECT_FALSE(from_features.placed);
  EXPECT_LT(max_error(from_features.features, f), 1e-6);
  EXPECT_EQ(from_features.joints.rows(), f.rows());

  const MotionFile from_joints = read_motion_file(kFixtures + "/012314_new_joints.npy");
  EXPECT_TRUE(from_joints.placed);
  EXPECT_EQ(from_joints.features.rows(), j.rows() - 1);
  EXPECT_EQ(from_joints.joints.rows(), j.rows() - 1);
  EXPECT_LT(max_error(from_joints.joints, j.topRows(j.rows() - 1)), 1e-9);

  const std::string bvh = (dir / "clip.bvh").string();
  write_reference_bvh(bvh, j, 20.0);
  const MotionFile from_bvh = read_motion_file(bvh);
  EXPECT_EQ(from_bvh.features.rows(), j.rows() - 1);
  EXPECT_LT(max_error(from_bvh.joints, j.topRows(j.rows() - 1)), 2e-3) << "the reference BVH reads back in place";

  std::ofstream(dir / "clip.txt") << "x";
  EXPECT_THROW(read_motion_file((dir / "clip.txt").string()), std::invalid_argument);
  EXPECT_THROW(read_motion_file((dir / "missing.bvh").string()), std::runtime_error);
  std::ofstream(dir / "bad.bvh") << "HIERARCHY\nROOT";
  try {
    read_motion_file((dir / "bad.bvh").string());
    ADD_FAILURE() << "a broken BVH was read";
  } catch (const std::exception& e) {
    EXPECT_NE(std::string(e.what()).find("bad.bvh"), std::string::npos) << e.what();
  }
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace moddm
