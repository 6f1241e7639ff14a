// The structural check that runs before LibTorch reads a weight archive: the shipped archives pass, and sizes a
// damaged file claims (a pickle string of 4 GiB, a record larger than the limit or than the file) are refused
// with what is wrong, before anything is allocated for them.
#include <gtest/gtest.h>
#include <torch/torch.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <iterator>
#include <utility>
#include <vector>

#include "models/model_file.h"
#include "models/weight_archive.h"

namespace fs = std::filesystem;
using namespace moddm;

namespace {

std::string read_file(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

std::string error_of(const std::string& bytes, int64_t limit = int64_t(1) << 30) {
  try {
    check_weight_archive(bytes, limit);
  } catch (const std::runtime_error& e) {
    return e.what();
  }
  return "";
}

// A string literal's bytes, NULs included.
template <size_t N>
std::string bytes_of(const char (&literal)[N]) {
  return std::string(literal, N - 1);
}

// A zip archive of stored records, as LibTorch writes them (no CRCs: the check does not read them).
std::string stored_zip(const std::vector<std::pair<std::string, std::string>>& records) {
  auto le = [](uint64_t v, int n) {
    std::string out;
    for (int i = 0; i < n; ++i) out += char((v >> (8 * i)) & 0xff);
    return out;
  };
  std::string zip, directory;
  for (const auto& [name, data] : records) {
    const std::string sizes = le(0, 4) + le(data.size(), 4) + le(data.size(), 4) + le(name.size(), 2) + le(0, 2);
    directory += le(0x02014b50, 4) + le(0, 2) + le(0, 2) + le(0, 2) + le(0, 2) + le(0, 4) + sizes + le(0, 2) +
                 le(0, 2) + le(0, 2) + le(0, 4) + le(zip.size(), 4) + name;
    zip += le(0x04034b50, 4) + le(0, 2) + le(0, 2) + le(0, 2) + le(0, 4) + sizes + name + data;
  }
  return zip + directory + le(0x06054b50, 4) + le(0, 4) + le(records.size(), 2) + le(records.size(), 2) +
         le(directory.size(), 4) + le(zip.size(), 4) + le(0, 2);
}

class WeightArchive : public ::testing::Test {
 protected:
  void SetUp() override {
    path_ = fs::temp_directory_path() / ("moddm_test_archive_" + std::to_string(::getpid()) + ".pt");
    model_file::TensorMap tensors{{"weight", torch::arange(12, torch::kFloat32).view({3, 4})},
                                  {"bias", torch::ones({4})}};
    model_file::save_tensors(path_.string(), tensors);
    bytes_ = read_file(path_);
  }
  void TearDown() override { fs::remove(path_); }

  // Offset of the first BINUNICODE ('X', 4-byte length) inside the stored data.pkl record.
  size_t first_unicode_length() const {
    const size_t pickle = bytes_.find("data.pkl");
    const size_t name = bytes_.find("weight", pickle);  // the first key, a BINUNICODE's text
    EXPECT_NE(name, std::string::npos);
    EXPECT_EQ(bytes_[name - 5], 'X');
    return name - 4;
  }

  fs::path path_;
  std::string bytes_;
};

}  // namespace

TEST_F(WeightArchive, ShippedAndFreshlySavedArchivesPass) {
  EXPECT_EQ(error_of(bytes_), "");
  for (const char* file : {"models/default/vqvae.pt", "models/default/diffusion.pt", "models/tokenizer/vqvae.pt",
                           "models/v4/vqvae.pt", "models/v4/diffusion.pt", "models/v4/repertoire.pt"}) {
    const fs::path shipped = fs::path(MODDM_SOURCE_DIR) / file;
    ASSERT_TRUE(fs::exists(shipped)) << shipped;
    EXPECT_EQ(read_checked_weight_archive(shipped.string(), model_file::kMaxNetworkValues * 4), read_file(shipped))
        << shipped;
  }
}

TEST_F(WeightArchive, APickleStringLongerThanItsRecordIsRefusedBeforeLibTorchReservesIt) {
  std::string forged = bytes_;
  const size_t at = first_unicode_length();
  for (int i = 0; i < 4; ++i) forged[at + i] = char(0xff);  // 4 GiB - 1
  const std::string error = error_of(forged);
  EXPECT_NE(error.find("pickle"), std::string::npos) << error;
  EXPECT_NE(error.find("claims 4294967295 bytes"), std::string::npos) << error;
  // Through the loader, as a model directory reads it: the file named, what to do said.
  std::ofstream(path_, std::ios::binary) << forged;
  try {
    model_file::load_tensors(path_.string());
    FAIL() << "a forged archive loaded";
  } catch (const std::runtime_error& e) {
    const std::string message = e.what();
    EXPECT_NE(message.find(path_.string() + " is truncated or corrupt (pickle"), std::string::npos) << message;
    EXPECT_NE(message.find("copy the model again"), std::string::npos) << message;
  }
}

TEST_F(WeightArchive, AnUnknownPickleOpcodeIsRefused) {
  std::string forged = bytes_;
  forged[first_unicode_length() - 1] = char(0xfe);  // in place of 'X'
  EXPECT_NE(error_of(forged).find("unknown opcode (254)"), std::string::npos) << error_of(forged);
}

// LibTorch's unpickler trusts a memo id (it grows its table to it), the element count of a storage reference (it
// reads that many from whatever record the key names) and its stack (it pops what is not there): each is checked.
TEST_F(WeightArchive, PickleValuesLibTorchTrustsAreChecked) {
  const size_t pickle = bytes_.find("data.pkl");
  auto forged_at = [&](const std::string& found, const std::string& replacement) {
    std::string forged = bytes_;
    const size_t at = forged.find(found, pickle);
    EXPECT_NE(at, std::string::npos) << found;
    forged.replace(at, found.size(), replacement);
    return error_of(forged);
  };
  // The first BINPUT stores memo entry 0; entry 200 before it is refused.
  EXPECT_NE(forged_at(bytes_of("Module\nq\x00"), bytes_of("Module\nq\xc8"))
                .find("stores memo entry 200 after only 0"), std::string::npos);
  // The 12-float weight's storage key "1" turned into the 4-float bias's "0": 48 bytes claimed of a 16-byte record.
  const std::string weight_key = bytes_of("X\x01\0\0\0" "1");
  const std::string error = forged_at(weight_key, bytes_of("X\x01\0\0\0" "0"));
  EXPECT_NE(error.find("claims 48 bytes of record"), std::string::npos) << error;
  EXPECT_NE(error.find("/data/0, which holds 16"), std::string::npos) << error;
  EXPECT_NE(forged_at(weight_key, bytes_of("X\x01\0\0\0" "7")).find("/data/7, which the archive lacks"),
            std::string::npos);
  EXPECT_NE(forged_at("storage", "storagf").find("storage reference that is not"), std::string::npos);
  // REDUCE as the first opcode pops what is not there.
  EXPECT_NE(forged_at("\x80\x02" "c__torch__", "\x80\x02" "R__torch__").find("pops a value that is not there"),
            std::string::npos);
}

// The check's model shares values as LibTorch does: a tuple of a memo entry twice, stored and read back so forty
// times, is 2^40 values if each read copied it, and a few hundred bytes of pickle.
TEST(WeightArchivePickle, AMemoEntryReadBackManyTimesIsNotCopied) {
  std::string pickle = bytes_of("\x80\x02K\x01q\x00");
  for (int i = 0; i < 40; ++i) pickle += std::string("(h") + char(i) + 'h' + char(i) + "tq" + char(i + 1);
  pickle += ".";
  EXPECT_EQ(error_of(stored_zip({{"m/data.pkl", pickle}})), "");
  // And the zip helper is a real archive: a storage reference to a record it lacks is found.
  const std::string reference = bytes_of("\x80\x02(X\x07\0\0\0storagectorch\nFloatStorage\nX\x01\0\0\0" "0X\x03\0\0\0cpuK\x04tQ.");
  EXPECT_NE(error_of(stored_zip({{"m/data.pkl", reference}})).find("record m/data/0, which the archive lacks"),
            std::string::npos);
  EXPECT_EQ(error_of(stored_zip({{"m/data.pkl", reference}, {"m/data/0", std::string(16, '\0')}})), "");
  EXPECT_NE(error_of(stored_zip({{"m/data.pkl", reference}, {"m/data/0", std::string(15, '\0')}}))
                .find("claims 16 bytes of record m/data/0, which holds 15"), std::string::npos);
}

TEST_F(WeightArchive, RecordSizesOverTheLimitOrPastTheFileAreRefused) {
  // The limit: the 48-byte weight record is fine at 48 and refused at 47.
  EXPECT_EQ(error_of(bytes_, 4096), "");
  EXPECT_NE(error_of(bytes_, 47).find("more than a model's weights may hold (47)"), std::string::npos)
      << error_of(bytes_, 47);
  // Cut before the zip directory: no directory at the end.
  EXPECT_NE(error_of(bytes_.substr(0, bytes_.size() / 2)).find("no zip directory"), std::string::npos);
  EXPECT_NE(error_of("PK").find("too short"), std::string::npos);
  // A directory entry whose record runs past the end: drop bytes from the middle of the first record's data, so
  // the directory stays intact but every offset after the cut is off.
  const size_t data = bytes_.find("data/0");
  ASSERT_NE(data, std::string::npos);
  std::string shifted = bytes_;
  shifted.erase(data + 40, 16);
  EXPECT_NE(error_of(shifted), "");
}

// LibTorch compiles an archive's TorchScript source as it reads it, and its parser crashed on a damaged one: only
// the lines it writes for named tensors pass (plain and nested archives), anything else names its line.
TEST(WeightArchiveSource, OnlyTheLinesOfAnArchiveOfNamedTensorsPass) {
  const std::string archive =
      "class Module(Module):\n"
      "  __parameters__ = [\"layers.0.weight\", \"bias\", ]\n"
      "  __buffers__ = []\n"
      "  __annotations__ = []\n"
      "  __annotations__[\"layers.0.weight\"] = Tensor\n"
      "  bias : Tensor\n"
      "  model : __torch__.___torch_mangle_0.Module\n"
      "  step : int\n";
  EXPECT_NO_THROW(check_archive_source(archive, "code/__torch__.py"));
  for (const std::string& line :
       {std::string("  x = 1 + 2"), std::string("class Module(Module): pass"), std::string("  __buffers__ = [\"a\"]"),
        std::string("  __parameters__ = [\"a b\", ]"), std::string("  w : Tensor[0]"), std::string("  0w : Tensor"),
        std::string("def forward(self):"), std::string("\x9dUAn\x83"), std::string("  model : __torch__.")}) {
    try {
      check_archive_source(archive + line + "\n", "code/__torch__.py");
      ADD_FAILURE() << "accepted: " << line;
    } catch (const std::runtime_error& e) {
      EXPECT_NE(std::string(e.what()).find("code/__torch__.py line 9 is not what a weight archive holds"),
                std::string::npos) << e.what();
    }
  }
}
