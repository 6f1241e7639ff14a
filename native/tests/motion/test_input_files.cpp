// Readers of outside input (their libFuzzer targets are in native/fuzz): the regression seeds the fuzzers found
// and the errors that must name the file.
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <functional>
#include <string>

#include "motion/dataset_files.h"
#include "motion/npy.h"
#include "motion/token_file.h"

namespace fs = std::filesystem;

namespace moddm {
namespace {

const fs::path kSeeds = fs::path(MODDM_SOURCE_DIR) / "native" / "fuzz" / "seeds";

fs::path scratch(const std::string& name) {
  fs::path dir = fs::temp_directory_path() / ("moddm-input-files-" + std::to_string(::getpid()));
  fs::create_directories(dir / "texts");
  return dir / name;
}

std::string write(const fs::path& path, const std::string& text) {
  std::ofstream(path, std::ios::binary) << text;
  return path.string();
}

std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const std::runtime_error& e) {
    return e.what();
  }
  return "";
}

// fuzz_npy: a shape whose product overflows int64 was undefined behaviour before it reached the size check.
TEST(NpyFile, ForgedShapeIsTruncatedDataNotOverflow) {
  const std::string path = (kSeeds / "npy" / "regression_shape_overflow.npy").string();
  EXPECT_NE(error_of([&] { read_npy(path); }).find(path + ": truncated data"), std::string::npos);
  const std::string empty = scratch("empty.npy").string();
  write_npy(empty, NpyArray{{0, 263}, {}});
  EXPECT_EQ(read_npy(empty).shape, (std::vector<int64_t>{0, 263})) << "a zero dimension is an empty array, not an error";
}

TEST(TokenFile, ReadsBothFormatsAndNamesTheFileOnErrors) {
  EXPECT_EQ(read_token_file(write(scratch("t.txt"), "3 1\n4 ")), (std::vector<int64_t>{3, 1, 4}));
  EXPECT_EQ(read_token_file(write(scratch("t.json"), "{\"tokens\": [2, 7]}")), (std::vector<int64_t>{2, 7}));
  EXPECT_EQ(read_token_file(write(scratch("a.json"), "[5]")), (std::vector<int64_t>{5}));
  for (const auto& [name, text] : std::vector<std::pair<std::string, std::string>>{
           {"bad.txt", "1 x2"}, {"empty.txt", " \n"}, {"bad.json", "{\"tokens\": [1.5]}"}, {"broken.json", "[1,"}}) {
    const std::string path = write(scratch(name), text);
    EXPECT_NE(error_of([&] { read_token_file(path); }).find(path), std::string::npos) << name;
  }
}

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
