// ASF/AMC reading on the real CMU files (cmu-humanml3d) and on bad input.
#include <gtest/gtest.h>

#include <Eigen/Geometry>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <set>
#include <stdexcept>

#include "cmu_test_data.h"
#include "motion/asf_amc.h"
#include "motion/bvh.h"

namespace fs = std::filesystem;
using namespace moddm;

namespace {

struct Trial {
  std::string amc, asf;
  double fps;
};

// The AMC trials of files.tsv, in its order.
std::vector<Trial> amc_trials() {
  std::vector<Trial> trials;
  for (const auto& row : test::cmu_table("files.tsv"))
    if (row.at("format") == "amc")
      trials.push_back({(test::cmu_folder() / row.at("file")).string(), (test::cmu_folder() / row.at("skeleton")).string(),
                        std::stod(row.at("fps"))});
  return trials;
}

// Bone heads in metres by CMU's definition (W = W_parent * C * M * C^-1, tail = head + W * direction *
// length), straight from the AMC values: the reference the BVH conversion is checked against.
Eigen::MatrixXd cmu_heads(const AsfSkeleton& skeleton, const AmcMotion& motion) {
  const int n = static_cast<int>(skeleton.bones.size());
  Eigen::MatrixXd heads(motion.values.rows(), 3 * n);
  for (Eigen::Index f = 0; f < motion.values.rows(); ++f) {
    std::vector<Eigen::Matrix3d> world(n);
    std::vector<Eigen::Vector3d> head(n), tail(n);
    for (int b = 0; b < n; ++b) {
      const AsfBone& bone = skeleton.bones[b];
      Eigen::Matrix3d m = Eigen::Matrix3d::Identity();
      Eigen::Vector3d t = Eigen::Vector3d::Zero();
      for (size_t d = 0; d < bone.dof.size(); ++d) {
        const double v = motion.values(f, bone.first_value + static_cast<int>(d));
        if (bone.dof[d] < 3) t[bone.dof[d]] = v;
        else m = Eigen::AngleAxisd(v * M_PI / 180.0, Eigen::Vector3d::Unit(bone.dof[d] - 3)).toRotationMatrix() * m;
      }
      const Eigen::Matrix3d local = bone.axis * m * bone.axis.inverse();
      world[b] = bone.parent < 0 ? local : Eigen::Matrix3d(world[bone.parent] * local);
      head[b] = bone.parent < 0 ? t : tail[bone.parent];
      tail[b] = head[b] + world[b] * bone.direction * bone.length;
      heads.block<1, 3>(f, 3 * b) = head[b].transpose() * skeleton.metres_per_unit;
    }
  }
  return heads;
}

}  // namespace

TEST(AsfAmcReal, ForwardKinematicsKeepsTheAsfBoneLengthsAndAPersonsHeight) {
  MODDM_REQUIRE_CMU();
  std::set<std::string> subjects;
  for (const Trial& trial : amc_trials()) {
    if (!subjects.insert(trial.asf).second) continue;  // one trial per skeleton
    const AsfSkeleton skeleton = read_asf(trial.asf);
    ASSERT_EQ(skeleton.bones.size(), 31u) << trial.asf;
    const BvhClip clip = amc_to_bvh(skeleton, read_amc(trial.amc, skeleton), trial.fps);
    const Eigen::MatrixXd joints = world_positions(clip), ends = world_end_sites(clip);
    double worst = 0.0;
    for (size_t b = 1; b < skeleton.bones.size(); ++b) {
      // The tail: a child's head, or the End Site of a leaf bone.
      Eigen::MatrixXd tail = ends.middleCols<3>(3 * b);
      for (size_t c = 1; c < skeleton.bones.size(); ++c)
        if (skeleton.bones[c].parent == static_cast<int>(b)) tail = joints.middleCols<3>(3 * c);
      const Eigen::VectorXd lengths = (tail - joints.middleCols<3>(3 * b)).rowwise().norm();
      const double expected = skeleton.bones[b].length * skeleton.metres_per_unit * 100.0;
      worst = std::max(worst, (lengths.array() - expected).abs().maxCoeff());
    }
    EXPECT_LT(worst, 1e-6) << trial.amc << ": bone length error in cm";
    // At rest (every angle zero) the subject stands. The head bone ends at the crown and the toes at the
    // balls of the feet, so this is a little less than the subject's height (1.42 to 1.63 m here).
    BvhClip rest = clip;
    rest.frames = 1;
    rest.motion = Eigen::MatrixXd::Zero(1, clip.num_channels());
    const Eigen::MatrixXd rest_ends = world_end_sites(rest);
    double lowest = 1e9;
    for (int j = 0; j < rest_ends.cols() / 3; ++j) lowest = std::min(lowest, rest_ends(0, 3 * j + 1));
    const double height = (rest_ends(0, 3 * clip.find_joint("head") + 1) - lowest) / 100.0;
    EXPECT_GT(height, 1.35) << trial.asf;
    EXPECT_LT(height, 1.95) << trial.asf;
    std::printf("%s: height %.3f m, bone length error %.2g cm\n", fs::path(trial.asf).filename().c_str(), height, worst);
  }
  EXPECT_EQ(subjects.size(), 18u);
}

TEST(AsfAmcReal, WrittenAsBvhAndReadBackGivesCmusJointPositions) {
  MODDM_REQUIRE_CMU();
  const fs::path out = fs::temp_directory_path() / ("moddm-amc-" + std::to_string(getpid()) + ".bvh");
  double worst = 0.0;
  for (const Trial& trial : amc_trials()) {
    const AsfSkeleton skeleton = read_asf(trial.asf);
    const AmcMotion motion = read_amc(trial.amc, skeleton);
    write_bvh(out.string(), amc_to_bvh(skeleton, motion, trial.fps));
    const BvhClip back = read_bvh(out.string());
    EXPECT_NEAR(back.frame_time, 1.0 / trial.fps, 1e-12);
    const Eigen::MatrixXd error = world_positions(back) / 100.0 - cmu_heads(skeleton, motion);
    worst = std::max(worst, error.cwiseAbs().maxCoeff());
  }
  fs::remove(out);
  EXPECT_LT(worst, 1e-3) << "metres";
  std::printf("largest joint difference over %zu trials: %.3g m\n", amc_trials().size(), worst);
}

TEST(AsfAmcReal, WalksAreUprightAtWalkingSpeedWithAlternatingFeet) {
  MODDM_REQUIRE_CMU();
  // One trial per subject, each captioned "walks forward" (or "walks briskly forwards").
  const std::set<std::string> walks{"02_01", "07_01", "08_04", "35_02", "39_01"};
  int checked = 0;
  for (const Trial& trial : amc_trials()) {
    if (!walks.count(fs::path(trial.amc).stem().string())) continue;
    ++checked;
    const AsfSkeleton skeleton = read_asf(trial.asf);
    const BvhClip clip = amc_to_bvh(skeleton, read_amc(trial.amc, skeleton), trial.fps);
    const Eigen::MatrixXd j = world_positions(clip) / 100.0;  // metres, Y up
    auto at = [&](int64_t f, const char* bone) { return Eigen::Vector3d(j.block<1, 3>(f, 3 * clip.find_joint(bone)).transpose()); };
    const int64_t last = clip.frames - 1;
    Eigen::Vector3d travel = at(last, "root") - at(0, "root");
    travel.y() = 0;
    const double speed = travel.norm() / (last * clip.frame_time);
    EXPECT_GT(speed, 0.8) << trial.amc;
    EXPECT_LT(speed, 1.8) << trial.amc;
    int swaps = 0;
    double previous = 0.0;
    for (int64_t f = 0; f <= last; ++f) {
      EXPECT_GT(at(f, "head").y(), at(f, "root").y() + 0.4) << trial.amc << " frame " << f;
      EXPECT_GT(at(f, "root").y(), std::max(at(f, "lfoot").y(), at(f, "rfoot").y()) + 0.6) << trial.amc << " frame " << f;
      // Which foot leads along the direction of travel; a walk swaps it every step (about 2 per second).
      const double lead = (at(f, "lfoot") - at(f, "rfoot")).dot(travel.normalized());
      if (std::abs(lead) > 0.1) {
        swaps += previous * lead < 0;
        previous = lead;
      }
    }
    EXPECT_GE(swaps, static_cast<int>(last * clip.frame_time * 1.2)) << trial.amc;
    std::printf("%s: %.2f m/s, %d steps in %.1f s\n", fs::path(trial.amc).stem().c_str(), speed, swaps, last * clip.frame_time);
  }
  EXPECT_EQ(checked, 5);
}

namespace {

// The fuzzing seed: a two-bone ASF in CMU's layout and a two-frame AMC, split at the "# AMC" line.
std::pair<std::string, std::string> seed() {
  const std::string path = std::string(MODDM_SOURCE_DIR) + "/native/fuzz/seeds/asf_amc/two_bones.asf_amc";
  std::ifstream in(path);
  if (!in) throw std::runtime_error("the fuzzing seed " + path + " is missing");
  const std::string text{std::istreambuf_iterator<char>(in), {}};
  const size_t marker = text.find("\n# AMC\n");
  return {text.substr(0, marker + 1), text.substr(marker + 7)};
}

std::string replaced(std::string text, const std::string& from, const std::string& to) {
  const size_t at = text.find(from);
  EXPECT_NE(at, std::string::npos) << from;
  return text.replace(at, from.size(), to);
}

// The error message of parsing `asf` (and `amc` when given); empty when both parse.
std::string error_of(const std::string& asf, const std::string& amc = "") {
  try {
    const AsfSkeleton skeleton = parse_asf(asf, "tiny.asf");
    if (!amc.empty()) parse_amc(amc, "tiny.amc", skeleton);
  } catch (const std::runtime_error& e) {
    return e.what();
  }
  return "";
}

}  // namespace

TEST(AsfAmc, ParsesTheSeed) {
  const auto [asf, amc] = seed();
  const AsfSkeleton skeleton = parse_asf(asf, "tiny.asf");
  ASSERT_EQ(skeleton.bones.size(), 3u);
  EXPECT_EQ(skeleton.bones[2].name, "ltibia");
  EXPECT_EQ(skeleton.bones[2].parent, 1);
  EXPECT_NEAR(skeleton.metres_per_unit, 0.0254 / 0.45, 1e-15);
  const AmcMotion motion = parse_amc(amc, "tiny.amc", skeleton);
  EXPECT_EQ(motion.first_frame_number, 1);
  ASSERT_EQ(motion.values.rows(), 2);
  ASSERT_EQ(motion.values.cols(), 10);  // root 6, femur 3, tibia 1
  EXPECT_DOUBLE_EQ(motion.values(1, 9), 23.1);
}

// The bone's axis frame turns its dof: with axis (0, 0, 90) its local x is world y, so rx = 90
// swings a bone pointing along +x about world y, onto -z.
TEST(AsfAmc, DofRotatesAboutTheBonesAxisFrame) {
  const auto [asf, amc] = seed();
  std::string turned = replaced(asf, "direction 0.34202 -0.939693 0\n     length 7.59371\n     axis 0 0 20",
                                "direction 1 0 0\n     length 0.45\n     axis 0 0 90");
  const AsfSkeleton skeleton = parse_asf(turned, "turned.asf");
  AmcMotion motion;
  motion.values = Eigen::MatrixXd::Zero(1, skeleton.num_values());
  motion.values(0, skeleton.bones[1].first_value) = 90;
  const BvhClip clip = amc_to_bvh(skeleton, motion, 120);
  const Eigen::Vector3d knee = world_positions(clip).block<1, 3>(0, 3 * 2).transpose();
  EXPECT_LT((knee - Eigen::Vector3d(0, 0, -2.54)).norm(), 1e-9) << knee.transpose();  // 0.45 units = 1 inch
}

TEST(AsfAmc, BadInputGivesAnErrorNamingFileLineAndRemedy) {
  const auto [asf, amc] = seed();
  EXPECT_EQ(error_of(asf, amc), "");
  const std::string no_hierarchy = asf.substr(0, asf.find(":hierarchy"));
  EXPECT_NE(error_of(no_hierarchy).find("tiny.asf:35: no :hierarchy section; an ASF file needs one listing each bone's parent"),
            std::string::npos) << error_of(no_hierarchy);
  const std::string truncated = asf.substr(0, asf.find("    limits (-10.0"));
  EXPECT_NE(error_of(truncated).find("tiny.asf:33: the bone begun on line 27 has no 'end' (truncated file?)"), std::string::npos)
      << error_of(truncated);
  EXPECT_NE(error_of(replaced(asf, "    lfemur ltibia\n", "")).find("bone 'ltibia' is not connected to the root"),
            std::string::npos);
  EXPECT_NE(error_of(replaced(asf, "root lfemur", "root lfemur lhand")).find("tiny.asf:38: :hierarchy names 'lhand'"),
            std::string::npos);
  EXPECT_NE(error_of(replaced(asf, "length 7.28717", "length 7.2x")).find("tiny.asf:31: expected the bone length but found '7.2x'"),
            std::string::npos);

  const std::string unknown = replaced(amc, "ltibia 23.1", "lhand 23.1");
  EXPECT_EQ(error_of(asf, unknown),
            "tiny.amc:10: bone 'lhand' is not in the skeleton; use the ASF file this motion was captured with");
  EXPECT_EQ(error_of(asf, replaced(amc, "ltibia 22.3977", "ltibia 22.3977 1.5")),
            "tiny.amc:6: bone 'ltibia' has 2 values but its ASF dof lists 1; the AMC and ASF files do not match");
  EXPECT_EQ(error_of(asf, amc.substr(0, amc.find("ltibia 23.1"))),
            "tiny.amc:9: frame 2 has no values for bone 'ltibia' (truncated file?)");
  EXPECT_EQ(error_of(asf, replaced(amc, "\n2\n", "\n3\n")),
            "tiny.amc:7: frame 3 follows frame 1; frame numbers must count up by one");
  EXPECT_NE(error_of(asf, replaced(amc, ":FULLY-SPECIFIED\n", "")).find("only fully specified AMC files are supported"),
            std::string::npos);
  EXPECT_EQ(error_of(asf, replaced(amc, "-28.0191", "nan")), "tiny.amc:5: a value of bone 'lfemur' is not finite: 'nan'");
  try {
    read_amc("/nonexistent/01_01.amc", parse_asf(asf, "tiny.asf"));
    FAIL() << "expected an error";
  } catch (const std::runtime_error& e) {
    EXPECT_STREQ(e.what(), "cannot open AMC file /nonexistent/01_01.amc");
  }
}
