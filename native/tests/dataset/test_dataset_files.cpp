// The text files of a prepared data set (their libFuzzer target is fuzz_dataset_files): malformed lines are errors
// that name the file and line.
#include <gtest/gtest.h>

#include <filesystem>
#include <string>

#include "../motion/input_files.h"
#include "dataset/dataset_files.h"

namespace fs = std::filesystem;

namespace moddm {
namespace {

using testing::error_of;
using testing::scratch;
using testing::write;

TEST(DatasetFiles, MalformedLinesAreErrorsNamingFileAndLine) {
  const std::string captions = write(scratch("texts/a.txt"), "a walk#a/DET#0.0#0.0\n\nsomeone jumps#x#1.5#0.5\n");
  EXPECT_NE(error_of([&] { read_captions(captions); }).find(captions + ":3: end time must be after start time"),
            std::string::npos);
  write(scratch("texts/a.txt"), "a walk#a/DET#nan#nan\nturns#t#0.5#2\n");
  const auto ok = read_captions(captions);
  ASSERT_EQ(ok.size(), 2u);
  EXPECT_TRUE(ok[0].whole_clip());
  EXPECT_DOUBLE_EQ(ok[1].end_s, 2.0);
  const std::string labels = write(scratch("labels.tsv"), "id\tsource\tcontent\tstyle\tdataset\nx1\ts\twalk\n");
  const std::string dir = fs::path(labels).parent_path().string();
  EXPECT_NE(error_of([&] { read_clip_labels(dir); }).find(labels + ":2"), std::string::npos);
  EXPECT_NE(error_of([&] { read_clip_sources(dir); }).find(labels + ":2"), std::string::npos);
  write(labels, "id\tsource\tcontent\tstyle\tdataset\nx1\ts\twalk\thappy\tbandai\n");
  const auto read = read_clip_labels(dir);
  ASSERT_NE(find_clip_labels(read, "Mx1"), nullptr) << "a mirrored id falls back to its source's labels";
  EXPECT_EQ(find_clip_labels(read, "Mx1")->style, "happy");
  EXPECT_EQ(read_clip_sources(dir).at("x1"), "bandai");
  fs::remove_all(fs::path(dir));
}

}  // namespace
}  // namespace moddm
