// `moddm prepare` on real Bandai-Namco clips (labelled layout and captions-file layout) and on bad input.
#include <gtest/gtest.h>

#include <Eigen/Geometry>

#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <sstream>
#include <unistd.h>

#include "dataset/dataset_prepare.h"
#include "motion/feature_codec.h"
#include "motion/npy.h"
#include "../motion/bandai_test_data.h"
#include "prepared_checks.h"

namespace fs = std::filesystem;
using namespace moddm;

namespace {

// Dataset-1 clips come first in the archive, so extracting them reads little of it.
const std::vector<std::string> kClips{"dataset-1_bow_masculinity_001", "dataset-1_kick_normal_001",
                                      "dataset-1_walk_chimpira_002", "dataset-1_walk-right_normal_001",
                                      "dataset-1_run_happy_001"};

// A Bandai-Namco-layout folder with the clips above; empty when the data is not found.
fs::path labelled_source(const fs::path& root) { return test::bandai_labelled_subset(root / "labelled", kClips); }

class PrepareTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    root_ = fs::temp_directory_path() / ("moddm-prepare-" + std::to_string(getpid()));
    fs::create_directories(root_);
    source_ = labelled_source(root_);
    if (source_.empty()) return;
    PrepareOptions options;
    options.source_dir = source_.string();
    options.output_dir = (root_ / "out").string();
    options.test_fraction = 0.3;
    summary_ = prepare_dataset(options);
  }
  static void TearDownTestSuite() { fs::remove_all(root_); }
  void SetUp() override {
    if (source_.empty()) GTEST_SKIP() << MODDM_BANDAI_MISSING;
  }
  static std::vector<std::string> ids() {
    std::vector<std::string> all;
    for (const char* split : {"train", "val", "test"}) {
      std::ifstream in(root_ / "out" / (std::string(split) + ".txt"));
      for (std::string id; std::getline(in, id);) all.push_back(id);
    }
    return all;
  }
  static fs::path root_, source_;
  static PrepareSummary summary_;
};
fs::path PrepareTest::root_, PrepareTest::source_;
PrepareSummary PrepareTest::summary_;

}  // namespace

TEST_F(PrepareTest, WritesTheHumanML3DLayoutWithMirroredCopies) {
  for (const char* f : {"Mean.npy", "Std.npy", "train.txt", "val.txt", "test.txt", "labels.tsv", "dataset.json"})
    EXPECT_TRUE(fs::exists(root_ / "out" / f)) << f;
  const auto all = ids();
  EXPECT_EQ(static_cast<int64_t>(all.size()), summary_.clips);
  EXPECT_GE(summary_.clips, 2 * 4);  // every long-enough clip and its mirror
  for (const auto& id : all) {
    const bool mirrored = id[0] == 'M';
    const std::string twin = mirrored ? id.substr(1) : "M" + id;
    EXPECT_NE(std::find(all.begin(), all.end(), twin), all.end()) << id << " has no mirrored twin";
    const NpyArray features = read_npy((root_ / "out" / "new_joint_vecs" / (id + ".npy")).string());
    ASSERT_EQ(features.shape.size(), 2u);
    EXPECT_EQ(features.shape[1], kFeatureDim);
    EXPECT_GE(features.shape[0], kMinFrames);
    EXPECT_LE(features.shape[0], kMaxFrames);
  }
  const NpyArray stdev = read_npy((root_ / "out" / "Std.npy").string());
  for (auto [b, e] : FeatureLayout::std_groups())
    for (int d = b; d < e; ++d) EXPECT_DOUBLE_EQ(stdev.data[d], stdev.data[b]) << "std not group-averaged at " << d;
}

TEST_F(PrepareTest, PreparedJointsStandUprightOnTheFloorFacingPlusZ) {
  for (const auto& id : ids()) {
    const test::PreparedClip clip = test::read_prepared(root_ / "out", id);
    test::expect_on_the_floor_facing_z(clip, id);
    test::expect_upright(clip, id);
    test::expect_contacts_on_the_floor(clip, id);
  }
}

TEST_F(PrepareTest, DecodingPreparedFeaturesGivesThePreparedJoints) {
  for (const auto& id : ids()) {
    const Joints joints = joints_from_npy(read_npy((root_ / "out" / "new_joints" / (id + ".npy")).string()));
    const Features features = features_from_npy(read_npy((root_ / "out" / "new_joint_vecs" / (id + ".npy")).string()));
    const Joints decoded = features_to_joints(features);
    ASSERT_EQ(decoded.rows(), joints.rows());
    EXPECT_LT((decoded - joints).cwiseAbs().maxCoeff(), 1e-5) << id;
  }
}

TEST_F(PrepareTest, CaptionsAreVariedAndMirroredCopiesSwapSides) {
  std::ifstream in(root_ / "out" / "texts" / "dataset-1_walk-right_normal_001.txt");
  std::ifstream mirrored(root_ / "out" / "texts" / "Mdataset-1_walk-right_normal_001.txt");
  std::vector<std::string> lines, mirrored_lines;
  for (std::string l; std::getline(in, l);) lines.push_back(l);
  for (std::string l; std::getline(mirrored, l);) mirrored_lines.push_back(l);
  ASSERT_EQ(lines.size(), 3u);
  ASSERT_EQ(mirrored_lines.size(), 3u);
  EXPECT_EQ(std::set<std::string>(lines.begin(), lines.end()).size(), 3u);
  for (size_t i = 0; i < lines.size(); ++i) {
    EXPECT_EQ(std::count(lines[i].begin(), lines[i].end(), '#'), 3) << lines[i];
    EXPECT_NE(lines[i].find("right"), std::string::npos) << lines[i];
    EXPECT_NE(mirrored_lines[i].find("left"), std::string::npos) << mirrored_lines[i];
  }
}

TEST_F(PrepareTest, MirroredCopiesOfSidedActionsSwapTheirLabel) {
  std::map<std::string, std::string> content;
  std::ifstream in(root_ / "out" / "labels.tsv");
  for (std::string line; std::getline(in, line);) {
    std::istringstream fields(line);
    std::string id, source, label;
    std::getline(fields, id, '\t');
    std::getline(fields, source, '\t');
    std::getline(fields, label, '\t');
    content[id] = label;
  }
  EXPECT_EQ(content["dataset-1_walk-right_normal_001"], "walk-right");
  EXPECT_EQ(content["Mdataset-1_walk-right_normal_001"], "walk-left");
  for (const auto& [id, label] : content)
    if (id.rfind("Mdataset", 0) == 0 && label.find("left") == std::string::npos &&
        label.find("right") == std::string::npos && content.count(id.substr(1)))
      EXPECT_EQ(label, content[id.substr(1)]) << id;
}

TEST_F(PrepareTest, SplitsAreDeterministicAndKeepARecordingTogether) {
  std::map<std::string, std::string> split_of;
  for (const char* split : {"train", "val", "test"}) {
    std::ifstream in(root_ / "out" / (std::string(split) + ".txt"));
    for (std::string id; std::getline(in, id);) split_of[id] = split;
  }
  for (const auto& [id, split] : split_of)
    if (id[0] == 'M') EXPECT_EQ(split, split_of.at(id.substr(1))) << id;
  PrepareOptions again;
  again.source_dir = source_.string();
  again.output_dir = (root_ / "again").string();
  again.test_fraction = 0.3;
  prepare_dataset(again);
  for (const char* f : {"train.txt", "test.txt", "texts/dataset-1_bow_masculinity_001.txt"}) {
    std::ifstream a(root_ / "out" / f), b(root_ / "again" / f);
    EXPECT_EQ(std::string(std::istreambuf_iterator<char>(a), {}), std::string(std::istreambuf_iterator<char>(b), {}))
        << f;
  }
}

TEST_F(PrepareTest, CaptionsFileLayoutWithTimeRanges) {
  const fs::path folder = root_ / "captioned";
  fs::create_directories(folder);
  fs::copy_file(source_ / "data" / "dataset-1_kick_normal_001.bvh", folder / "kick.bvh");
  std::ofstream(folder / "captions.csv") << "file,caption,start_s,end_s\n"
                                         << "kick.bvh,\"a person kicks, hard\",0,2.5\n"
                                         << "kick.bvh,someone kicks forward,0,2.5\n"
                                         << "missing.bvh,a caption for a file that is not there,0,1\n";
  PrepareOptions options;
  options.source_dir = folder.string();
  options.output_dir = (root_ / "captioned-out").string();
  options.mirror = false;
  options.val_fraction = options.test_fraction = 0;  // one recording: it must train
  const PrepareSummary summary = prepare_dataset(options);
  EXPECT_EQ(summary.clips, 1);
  ASSERT_EQ(summary.skipped.size(), 1u);
  EXPECT_NE(summary.skipped[0].reason.find("not found"), std::string::npos);
  const NpyArray features = read_npy((root_ / "captioned-out" / "new_joint_vecs" / "kick.npy").string());
  EXPECT_EQ(features.shape[0], 50);  // 2.5 s at 20 fps: 51 joint frames, 50 feature rows
  std::ifstream text(root_ / "captioned-out" / "texts" / "kick.txt");
  std::string first;
  std::getline(text, first);
  EXPECT_EQ(first.substr(0, first.find('#')), "a person kicks, hard");
}

TEST_F(PrepareTest, RefusesToWriteIntoAFolderThatIsNotADataset) {
  const fs::path busy = root_ / "busy";
  fs::create_directories(busy);
  std::ofstream(busy / "thesis.txt") << "precious";
  PrepareOptions options;
  options.source_dir = source_.string();
  options.output_dir = busy.string();
  EXPECT_THROW(prepare_dataset(options), std::runtime_error);
  EXPECT_TRUE(fs::exists(busy / "thesis.txt"));
}

TEST(Prepare, WindowsCoverTheClipWithinTheLimit) {
  const auto windows = split_windows(500, 197);
  ASSERT_EQ(windows.size(), 3u);
  EXPECT_EQ(windows.front().first, 0);
  EXPECT_EQ(windows.back().second, 500);
  for (size_t i = 0; i < windows.size(); ++i) {
    EXPECT_LE(windows[i].second - windows[i].first, 197);
    if (i > 0) EXPECT_EQ(windows[i].first, windows[i - 1].second);
  }
  EXPECT_EQ(split_windows(100, 197).size(), 1u);
}

TEST(Prepare, SplitsFollowTheRequestedFractions) {
  int test = 0, val = 0;
  for (int i = 0; i < 2000; ++i) {
    const std::string split = split_for_recording("take_" + std::to_string(i), 0, 0.05, 0.15);
    test += split == "test";
    val += split == "val";
    EXPECT_EQ(split, split_for_recording("take_" + std::to_string(i), 0, 0.05, 0.15));
  }
  EXPECT_NEAR(test / 2000.0, 0.15, 0.03);
  EXPECT_NEAR(val / 2000.0, 0.05, 0.02);
}

TEST(Prepare, ClearErrorsForBadSources) {
  PrepareOptions options;
  options.source_dir = "/nonexistent/folder";
  options.output_dir = fs::temp_directory_path() / "moddm-never-written";
  try {
    prepare_dataset(options);
    FAIL() << "expected an error";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("not a folder"), std::string::npos) << e.what();
  }
  const fs::path empty = fs::temp_directory_path() / ("moddm-empty-" + std::to_string(getpid()));
  fs::create_directories(empty);
  options.source_dir = empty.string();
  EXPECT_THROW(prepare_dataset(options), std::runtime_error);
  fs::remove_all(empty);
}
