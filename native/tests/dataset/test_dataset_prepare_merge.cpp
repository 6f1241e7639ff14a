// `moddm prepare` with several sources: a few real Bandai-Namco clips (labelled layout, hashed split) and a few
// real CMU trials (files.tsv + captions.tsv with HumanML3D's splits) merged into one prepared set.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>
#include <unistd.h>

#include "../motion/bandai_test_data.h"
#include "../motion/cmu_test_data.h"
#include "dataset/dataset_prepare.h"
#include "motion/feature_codec.h"
#include "motion/npy.h"

namespace fs = std::filesystem;
using namespace moddm;

namespace {

const std::vector<std::string> kBandaiClips{"dataset-1_bow_masculinity_001", "dataset-1_kick_normal_001",
                                            "dataset-1_walk_chimpira_002", "dataset-1_run_happy_001",
                                            "dataset-1_walk-right_normal_001"};
// Train trials, a val trial, and 55_01, whose clips HumanML3D puts in train and val (the trial goes to val).
const std::vector<std::string> kCmuTrials{"01_01", "02_01", "07_02", "55_01"};

// The Bandai-Namco clips above in their layout (data/*.bvh + *.json, cfg/); empty when the data is not found.
fs::path bandai_subset(const fs::path& root) {
  const fs::path set = test::bandai_labelled_subset(root / "bandai", kBandaiClips);
  return set.empty() ? set : set.parent_path();
}

// The CMU trials above with their rows of files.tsv and captions.tsv and their ASF files.
fs::path cmu_subset(const fs::path& root) {
  const fs::path from = test::cmu_folder(), to = root / "cmu";
  if (from.empty()) return {};
  fs::create_directories(to / "motion");
  for (const char* table : {"files.tsv", "captions.tsv"}) {
    std::ifstream in(from / table);
    std::ofstream out(to / table);
    std::string line;
    std::getline(in, line);
    out << line << '\n';
    while (std::getline(in, line))
      for (const auto& trial : kCmuTrials)
        if (line.rfind("motion/" + trial + ".", 0) == 0) out << line << '\n';
  }
  for (const auto& row : test::cmu_table("files.tsv"))
    for (const auto& trial : kCmuTrials)
      if (fs::path(row.at("file")).stem() == trial)
        for (const auto& file : {row.at("file"), row.at("skeleton")})
          if (!file.empty() && !fs::exists(to / file)) fs::copy_file(from / file, to / file);
  return to;
}

std::set<std::string> split_ids(const fs::path& out, const std::string& split) {
  std::ifstream in(out / (split + ".txt"));
  std::set<std::string> ids;
  for (std::string id; std::getline(in, id);) ids.insert(id);
  return ids;
}

class PrepareMergeTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    root_ = fs::temp_directory_path() / ("moddm-prepare-merge-" + std::to_string(getpid()));
    fs::create_directories(root_);
    bandai_ = bandai_subset(root_);
    cmu_ = cmu_subset(root_);
    if (bandai_.empty() || cmu_.empty()) return;
    PrepareOptions options;
    options.sources = {parse_prepare_source("bandai=" + bandai_.string()), parse_prepare_source("cmu=" + cmu_.string())};
    options.output_dir = (root_ / "out").string();
    options.test_fraction = 0.3;
    summary_ = prepare_dataset(options);
    std::printf("%s", summary_.to_text().c_str());
  }
  static void TearDownTestSuite() { fs::remove_all(root_); }
  void SetUp() override {
    if (bandai_.empty() || cmu_.empty())
      GTEST_SKIP() << "needs the Bandai-Namco and CMU sets: " MODDM_BANDAI_MISSING;
  }
  static fs::path root_, bandai_, cmu_;
  static PrepareSummary summary_;
};
fs::path PrepareMergeTest::root_, PrepareMergeTest::bandai_, PrepareMergeTest::cmu_;
PrepareSummary PrepareMergeTest::summary_;

}  // namespace

TEST(PrepareSources, NamesComeFromNameEqualsDirOrTheFolder) {
  EXPECT_EQ(parse_prepare_source("cmu=/data/cmu-humanml3d").name, "cmu");
  EXPECT_EQ(parse_prepare_source("cmu=/data/cmu-humanml3d").dir, "/data/cmu-humanml3d");
  EXPECT_EQ(parse_prepare_source("/data/cmu-humanml3d").name, "cmu-humanml3d");
  EXPECT_EQ(parse_prepare_source("/data/cmu-humanml3d/").name, "cmu-humanml3d");
  EXPECT_EQ(parse_prepare_source("/data/cmu-humanml3d/").dir, "/data/cmu-humanml3d/");
  // A path whose '=' follows a folder separator is a folder, not a name.
  EXPECT_EQ(parse_prepare_source("/data/a=b").dir, "/data/a=b");
  EXPECT_THROW(parse_prepare_source("cmu="), std::invalid_argument);
}

TEST_F(PrepareMergeTest, LabelsNameEachClipsSourceAndIdsStayUnique) {
  ASSERT_EQ(summary_.sources.size(), 2u);
  EXPECT_EQ(summary_.sources[0].name, "bandai");
  EXPECT_EQ(summary_.sources[1].name, "cmu");
  EXPECT_EQ(summary_.sources[0].source_files, static_cast<int64_t>(kBandaiClips.size()));
  EXPECT_EQ(summary_.sources[1].source_files, static_cast<int64_t>(kCmuTrials.size()));
  const auto rows = test::read_tsv(root_ / "out" / "labels.tsv");
  ASSERT_EQ(static_cast<int64_t>(rows.size()), summary_.clips);
  std::set<std::string> ids;
  std::map<std::string, int64_t> per_source;
  for (const auto& row : rows) {
    EXPECT_TRUE(ids.insert(row.at("id")).second) << row.at("id");
    const bool cmu = row.at("source").rfind("motion/", 0) == 0;
    EXPECT_EQ(row.at("dataset"), cmu ? "cmu" : "bandai") << row.at("id");
    ++per_source[row.at("dataset")];
    // Ids are kept as each source names them.
    const std::string id = row.at("id")[0] == 'M' ? row.at("id").substr(1) : row.at("id");
    EXPECT_EQ(id.rfind(fs::path(row.at("source")).filename().string(), 0), 0u) << row.at("id");
  }
  EXPECT_EQ(per_source["bandai"], summary_.sources[0].clips);
  EXPECT_EQ(per_source["cmu"], summary_.sources[1].clips);
  // Every clip is in exactly one split.
  std::set<std::string> listed;
  for (const char* split : {"train", "val", "test"})
    for (const auto& id : split_ids(root_ / "out", split)) EXPECT_TRUE(listed.insert(id).second) << id;
  EXPECT_EQ(listed, ids);
}

TEST_F(PrepareMergeTest, EachSourceKeepsItsOwnSplitRule) {
  std::map<std::string, std::string> split_of;
  for (const char* split : {"train", "val", "test"})
    for (const auto& id : split_ids(root_ / "out", split)) split_of[id] = split;
  // CMU: HumanML3D's split from captions.tsv, a trial with a val clip wholly in val.
  const std::map<std::string, std::string> cmu_split{
      {"motion/01_01", "train"}, {"motion/02_01", "train"}, {"motion/07_02", "val"}, {"motion/55_01", "val"}};
  std::map<std::string, std::set<std::string>> splits_of_recording;
  for (const auto& row : test::read_tsv(root_ / "out" / "labels.tsv")) {
    const std::string& recording = row.at("source");
    splits_of_recording[recording].insert(split_of.at(row.at("id")));
    if (row.at("dataset") == "cmu")
      EXPECT_EQ(split_of.at(row.at("id")), cmu_split.at(recording)) << row.at("id");
    else  // Bandai-Namco: the hashed split of the recording, as a Bandai-only prepare gives it.
      EXPECT_EQ(split_of.at(row.at("id")), split_for_recording(recording, 0, 0.05, 0.3)) << row.at("id");
  }
  for (const auto& [recording, splits] : splits_of_recording) EXPECT_EQ(splits.size(), 1u) << recording;
  EXPECT_EQ(summary_.sources[1].split_rule, "captions file");
  EXPECT_EQ(summary_.sources[0].split_rule, "hashed recording name");
}

TEST_F(PrepareMergeTest, MeanCoversTheMergedTrainingSplit) {
  Eigen::ArrayXd sum = Eigen::ArrayXd::Zero(kFeatureDim);
  int64_t rows = 0;
  std::set<std::string> sources;
  const auto labels = test::read_tsv(root_ / "out" / "labels.tsv");
  for (const auto& id : split_ids(root_ / "out", "train")) {
    const Features f = features_from_npy(read_npy((root_ / "out" / "new_joint_vecs" / (id + ".npy")).string()));
    sum += f.colwise().sum().transpose().array();
    rows += f.rows();
    for (const auto& row : labels)
      if (row.at("id") == id) sources.insert(row.at("dataset"));
  }
  EXPECT_EQ(sources, (std::set<std::string>{"bandai", "cmu"}));
  const NpyArray mean = read_npy((root_ / "out" / "Mean.npy").string());
  ASSERT_EQ(mean.data.size(), static_cast<size_t>(kFeatureDim));
  for (int d = 0; d < kFeatureDim; ++d) EXPECT_NEAR(mean.data[d], sum[d] / static_cast<double>(rows), 1e-6) << d;
}

TEST_F(PrepareMergeTest, DatasetJsonSummarisesEverySource) {
  std::ifstream in(root_ / "out" / "dataset.json");
  const auto info = nlohmann::json::parse(in);
  ASSERT_EQ(info.at("sources").size(), 2u);
  int64_t clips = 0, train = 0;
  for (size_t s = 0; s < 2; ++s) {
    const auto& source = info["sources"][s];
    EXPECT_EQ(source.at("name"), summary_.sources[s].name);
    EXPECT_EQ(source.at("clips").get<int64_t>(), summary_.sources[s].clips);
    EXPECT_GT(source.at("hours").get<double>(), 0);
    clips += source.at("clips").get<int64_t>();
    train += source.at("train_clips").get<int64_t>();
  }
  EXPECT_EQ(clips, info.at("clips").get<int64_t>());
  EXPECT_EQ(train, info.at("train_clips").get<int64_t>());
  EXPECT_EQ(info["sources"][1].at("test_clips").get<int64_t>(), 0);  // the CMU set holds train and val trials only
}

TEST_F(PrepareMergeTest, RefusesClashingIdsAndNames) {
  PrepareOptions options;
  options.output_dir = (root_ / "clash").string();
  // The same clips from two sources give the same ids.
  options.sources = {{"a", bandai_.string()}, {"b", bandai_.string()}};
  try {
    prepare_dataset(options);
    ADD_FAILURE() << "clashing ids were accepted";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("comes from both"), std::string::npos) << e.what();
  }
  options.sources = {{"a", bandai_.string()}, {"a", cmu_.string()}};
  EXPECT_THROW(prepare_dataset(options), std::invalid_argument);
  options.sources = {{"a", bandai_.string()}, {"b", cmu_.string()}};
  options.captions_file = (cmu_ / "captions.tsv").string();
  EXPECT_THROW(prepare_dataset(options), std::invalid_argument);
}
