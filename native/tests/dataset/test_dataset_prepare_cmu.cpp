// `moddm prepare` on the CMU set (cmu-humanml3d): AMC and BVH on four rigs, frame rates from
// files.tsv, caption spans and splits from captions.tsv.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <sstream>
#include <unistd.h>

#include "../motion/cmu_test_data.h"
#include "dataset/dataset_prepare.h"
#include "motion/feature_codec.h"
#include "motion/npy.h"
#include "prepared_checks.h"

namespace fs = std::filesystem;
using namespace moddm;

namespace {

class PrepareCmuTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    if (test::cmu_folder().empty()) return;
    out_ = fs::temp_directory_path() / ("moddm-prepare-cmu-" + std::to_string(getpid()));
    PrepareOptions options;
    options.source_dir = test::cmu_folder().string();
    options.output_dir = out_.string();
    summary_ = prepare_dataset(options);
    std::printf("%s", summary_.to_text().c_str());
  }
  static void TearDownTestSuite() {
    if (!out_.empty()) fs::remove_all(out_);
  }
  void SetUp() override { MODDM_REQUIRE_CMU(); }
  // labels.tsv rows: id -> source recording.
  static std::map<std::string, std::string> sources() {
    std::map<std::string, std::string> source_of;
    std::ifstream in(out_ / "labels.tsv");
    std::string line;
    std::getline(in, line);
    while (std::getline(in, line)) {
      std::istringstream fields(line);
      std::string id, source;
      std::getline(fields, id, '\t');
      std::getline(fields, source, '\t');
      source_of[id] = source;
    }
    return source_of;
  }
  static fs::path out_;
  static PrepareSummary summary_;
};
fs::path PrepareCmuTest::out_;
PrepareSummary PrepareCmuTest::summary_;

}  // namespace

TEST_F(PrepareCmuTest, EveryCaptionSpanOfTwoSecondsOrMoreBecomesAClip) {
  EXPECT_EQ(summary_.source_files, 136);
  // Spans per file, and how many last the 41 frames at 20 fps (40 feature rows) a clip needs.
  std::map<std::string, std::set<std::pair<double, double>>> spans;
  for (const auto& row : test::cmu_table("captions.tsv"))
    spans[fs::path(row.at("file")).replace_extension().string()].insert({std::stod(row.at("start_s")), std::stod(row.at("end_s"))});
  std::map<std::string, int> long_spans;
  for (const auto& [source, ranges] : spans)
    for (const auto& [start, end] : ranges) long_spans[source] += std::llround(end * 20) + 1 - std::llround(start * 20) >= 41;
  for (const auto& skip : summary_.skipped) {
    EXPECT_EQ(skip.reason.rfind("too short: ", 0), 0u) << skip.file << ": " << skip.reason;
    const std::string source = fs::relative(skip.file, test::cmu_folder()).replace_extension().string();
    EXPECT_LT(long_spans[source], static_cast<int>(spans.at(source).size())) << skip.file;
  }
  // One clip (or several windows) per long span, and a mirrored copy of each.
  std::map<std::string, int> clips;
  for (const auto& [id, source] : sources()) clips[source] += id[0] != 'M';
  for (const auto& [source, count] : long_spans) EXPECT_GE(clips[source], count) << source;
  EXPECT_EQ(summary_.clips % 2, 0);
  EXPECT_GE(summary_.clips, 2 * 140);
}

TEST_F(PrepareCmuTest, PreparedClipsStandUprightOnTheFloor) {
  // Some captures bend down to the toes or cartwheel (up to 12 % of their frames upside down or
  // hands lowest); dancers hold a foot still in the air, and 01_08 climbs onto a machine, so the
  // foot contacts are not checked against the floor.
  for (const auto& [id, source] : sources()) {
    const test::PreparedClip clip = test::read_prepared(out_, id);
    test::expect_on_the_floor_facing_z(clip, id);
    test::expect_upright(clip, id, 0.85);
  }
}

TEST_F(PrepareCmuTest, SplitsFollowCaptionsTsvWithEveryTrialInOne) {
  // The split captions.tsv gives; a trial with captions in both train and val is held out in val.
  std::map<std::string, std::set<std::string>> given;
  for (const auto& row : test::cmu_table("captions.tsv"))
    given[fs::path(row.at("file")).replace_extension().string()].insert(row.at("split"));
  std::map<std::string, std::string> split_of;
  for (const char* split : {"train", "val", "test"}) {
    std::ifstream in(out_ / (std::string(split) + ".txt"));
    for (std::string id; std::getline(in, id);) split_of[id] = split;
  }
  int mixed = 0;
  for (const auto& [id, source] : sources()) {
    const auto& splits = given.at(source);
    mixed += splits.size() > 1 && id[0] != 'M';
    EXPECT_EQ(split_of.at(id), splits.count("val") ? "val" : "train") << id << " of " << source;
  }
  EXPECT_GT(mixed, 0);
  EXPECT_GT(summary_.val_clips, 0);
  EXPECT_EQ(summary_.test_clips, 0);
}

TEST_F(PrepareCmuTest, ClipsSpanTheirCaptionTimesAt20Fps) {
  // 02_01.amc (120 fps AMC, one span 0 to 2.8583 s) and 01_08.bvh (60 fps Character Creator BVH).
  const NpyArray walk = read_npy((out_ / "new_joint_vecs" / "02_01.npy").string());
  EXPECT_EQ(walk.shape[0], 57);  // 2.8583 s: 58 joint frames at 20 fps, 57 feature rows
  std::ifstream text(out_ / "texts" / "02_01.txt");
  std::string first;
  std::getline(text, first);
  EXPECT_EQ(first.substr(0, first.find('#')), "the sim walks down the plane");
  // 0.3917 to 10.3917 s of a 60 fps file: 201 joint frames at 20 fps, in two windows of 100 and 101.
  const NpyArray first_window = read_npy((out_ / "new_joint_vecs" / "01_08_w0.npy").string());
  const NpyArray second_window = read_npy((out_ / "new_joint_vecs" / "01_08_w1.npy").string());
  EXPECT_EQ(first_window.shape[0] + second_window.shape[0], 199);
}
