// Readers of outside input (their libFuzzer targets are in native/fuzz): the regression seeds the fuzzers found
// and the errors that must name the file.
#include <gtest/gtest.h>

#include <filesystem>
#include <string>

#include "input_files.h"
#include "motion/npy.h"
#include "motion/token_file.h"

namespace fs = std::filesystem;

namespace moddm {
namespace {

using testing::error_of;
using testing::scratch;
using testing::write;

const fs::path kSeeds = fs::path(MODDM_SOURCE_DIR) / "native" / "fuzz" / "seeds";

// fuzz_npy: a shape whose product overflows int64 was undefined behaviour before it reached the size check.
TEST(NpyFile, ForgedShapeIsTruncatedDataNotOverflow) {
  const std::string path = (kSeeds / "npy" / "regression_shape_overflow.npy").string();
  EXPECT_NE(error_of([&] { read_npy(path); }).find(path + ": truncated data"), std::string::npos);
  const std::string empty = scratch("empty.npy").string();
  write_npy(empty, NpyArray{{0, 263}, {}});
  EXPECT_EQ(read_npy(empty).shape, (std::vector<int64_t>{0, 263})) << "a zero dimension is an empty array, not an error";
  // fuzz_npy in the suite's one-minute run: a zero dimension beside dimensions whose product overflows int64.
  const NpyArray nothing = read_npy((kSeeds / "npy" / "regression_zero_dimension_beside_huge_ones.npy").string());
  EXPECT_EQ(nothing.size(), 0);
  EXPECT_TRUE(nothing.data.empty());
  EXPECT_THROW((NpyArray{{int64_t(1) << 40, int64_t(1) << 40}, {}}.size()), std::invalid_argument);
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

}  // namespace
}  // namespace moddm
