// The source folder tables of `moddm prepare` (captions.tsv, files.tsv), on the fuzz seeds cut from the CMU set
// and on what fuzz_source_tables found.
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <stdexcept>

#include "dataset/source_tables.h"

namespace fs = std::filesystem;
using namespace moddm;

namespace {

const fs::path kSeeds = fs::path(MODDM_SOURCE_DIR) / "native/fuzz/seeds/source_tables";

fs::path write_table(const std::string& name, const std::string& text) {
  const fs::path dir = fs::temp_directory_path() / ("moddm-source-tables-" + std::to_string(getpid()));
  fs::create_directories(dir);
  std::ofstream(dir / name) << text;
  return dir / name;
}

std::string files_table_error(const std::string& first_frame) {
  const fs::path file = write_table("files.tsv", "file\tformat\tfile_fps\tfirst_frame\nmotion/a.bvh\tbvh\t60\t" + first_frame + "\n");
  try {
    read_files_table(file, file.parent_path());
  } catch (const std::runtime_error& e) {
    return e.what();
  }
  return "";
}

}  // namespace

TEST(SourceTables, ReadTheCmuSeeds) {
  const auto clips = read_captions_file(kSeeds / "cmu_captions.tsv", "/cmu");
  ASSERT_EQ(clips.size(), 2u);
  const SourceClip& hops = clips.at("/cmu/motion/01_01.amc");
  EXPECT_EQ(hops.recording, "motion/01_01");
  EXPECT_EQ(hops.split, "train");
  ASSERT_EQ(hops.captions.size(), 2u);
  EXPECT_DOUBLE_EQ(hops.captions[0].start_s, 0.95);
  EXPECT_DOUBLE_EQ(hops.captions[0].end_s, 10.95);

  const auto csv = read_captions_file(kSeeds / "cmu_captions.csv", "/cmu");
  ASSERT_EQ(csv.count("/cmu/motion/01_08.bvh"), 1u) << "a file without extension is a BVH file";
  EXPECT_EQ(csv.at("/cmu/motion/01_08.bvh").captions[0].caption, "a man steps forward, then turns to his right");
  EXPECT_EQ(csv.at("/cmu/motion/01_08.bvh").split, "test");

  const auto files = read_files_table(kSeeds / "cmu_files.tsv", "/cmu");
  const FileInfo& amc = files.at("/cmu/motion/01_01.amc");
  EXPECT_EQ(amc.format, "amc");
  EXPECT_EQ(amc.skeleton, fs::path("/cmu/motion/01.asf"));
  EXPECT_EQ(amc.file_fps, 120);
  const FileInfo& bvh = files.at("/cmu/motion/02_04.bvh");
  EXPECT_EQ(bvh.format, "bvh");
  EXPECT_EQ(bvh.first_frame, 7);
}

// fuzz_source_tables: a first_frame of 1e300 was cast to int64 (undefined behaviour); a fraction was cut silently.
TEST(SourceTables, FirstFrameMustBeAWholeFrameNumber) {
  const std::string seed = (kSeeds / "regression_first_frame_overflow.tsv").string();
  try {
    read_files_table(seed, "/cmu");
    ADD_FAILURE() << "first_frame 1e300 was accepted";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find(seed + ":2: first_frame '1e300' is not a whole frame number"), std::string::npos)
        << e.what();
  }
  EXPECT_NE(files_table_error("12.5").find("is not a whole frame number"), std::string::npos);
  EXPECT_NE(files_table_error("-3").find("is not a frame number"), std::string::npos);
  EXPECT_EQ(files_table_error("12"), "");
  fs::remove_all(write_table("files.tsv", "").parent_path());
}
