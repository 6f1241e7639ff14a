// Damaged diffusion model directories (diffusion.json + diffusion.pt): every refusal names the file and what to
// do, as the tokenizer's ModelFile tests ask of vqvae.json + vqvae.pt.
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <limits>

#include "models/model_file.h"
#include "models/motion_generator.h"

namespace fs = std::filesystem;
using namespace moddm;

namespace {

DiffusionConfig tiny_config() {
  DiffusionConfig c;
  c.text.vocab_size = 5;
  c.text.width = 4;
  c.text.layers = 1;
  c.text.heads = 1;
  c.denoiser.num_codes = 4;
  c.denoiser.max_tokens = 12;
  c.denoiser.steps = 4;
  c.denoiser.width = 4;
  c.denoiser.layers = 1;
  c.denoiser.heads = 1;
  c.denoiser.context_width = 4;
  return c;
}

std::string load_error(const fs::path& dir) {
  try {
    Vocabulary vocabulary;
    nlohmann::json manifest;
    load_diffusion(dir.string(), vocabulary, manifest);
  } catch (const std::runtime_error& e) {
    return e.what();
  }
  return "";
}

}  // namespace

TEST(ModelFile, DiffusionRefusesDamagedOrForeignFilesWithClearMessages) {
  const fs::path dir = fs::temp_directory_path() / ("moddm_test_diffusion_damaged_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  torch::manual_seed(3);
  MotionDiffusion model(tiny_config());
  const Vocabulary vocabulary = Vocabulary::build({"walk"});
  save_diffusion(dir.string(), model, vocabulary, nlohmann::json::object());
  const fs::path manifest = dir / kDiffusionManifest, weights = dir / kDiffusionWeights;
  nlohmann::json good;
  std::ifstream(manifest) >> good;
  auto write_manifest = [&](const nlohmann::json& j) { std::ofstream(manifest) << j.dump(); };
  auto expect_error = [&](const std::string& part, const fs::path& file, const std::string& advice) {
    const std::string error = load_error(dir);
    EXPECT_NE(error.find(part), std::string::npos) << error;
    EXPECT_NE(error.find(file.string()), std::string::npos) << error;
    EXPECT_NE(error.find(advice), std::string::npos) << error;
  };
  ASSERT_EQ(load_error(dir), "");

  nlohmann::json j = good;
  j["format"] = "moddm-vqvae";
  write_manifest(j);
  expect_error("expected 'moddm-diffusion'", manifest, "pass the directory of the right model");
  j = good;
  j["format_version"] = kDiffusionFormatVersion + 1;
  write_manifest(j);
  expect_error("newer", manifest, "update moddm");
  j["format_version"] = kDiffusionFormatVersion - 1;
  write_manifest(j);
  expect_error("older", manifest, "retrain or convert the model");
  j = good;
  j["config"]["denoiser"]["width"] = 8;
  write_manifest(j);
  expect_error("has shape", weights, "copy both files from the same run");
  j = good;
  j["vocabulary"]["words"] = 42;
  write_manifest(j);
  expect_error("invalid vocabulary", manifest, "retrain with `moddm train diffusion`");
  j = good;
  j["vocabulary"] = Vocabulary::build({"walk", "run"}).to_json();
  write_manifest(j);
  expect_error("the vocabulary has 6 words but the text encoder expects 5", manifest, "");
  write_manifest(good);
  ASSERT_EQ(load_error(dir), "");

  std::string bytes;
  {
    std::ifstream in(weights, std::ios::binary);
    bytes.assign(std::istreambuf_iterator<char>(in), {});
  }
  std::ofstream(weights, std::ios::binary | std::ios::trunc) << bytes.substr(0, bytes.size() / 2);
  expect_error("truncated or corrupt", weights, "copy the model again or re-export it");
  {
    torch::NoGradGuard g;
    model->named_parameters()["denoiser.head.weight"][0][0] = std::numeric_limits<float>::quiet_NaN();
    save_diffusion(dir.string(), model, vocabulary, nlohmann::json::object(), /*half=*/true);
  }
  expect_error("'denoiser.head.weight' holds NaN", weights, "");
  fs::remove(weights);
  expect_error("missing weight file", weights, "copy it beside its manifest");
  fs::remove_all(dir);
  expect_error("no model manifest", manifest, "pass the directory that a training run wrote");
}

// The fuzz seed is the smallest diffusion the config validation allows, stored as float16; it must stay loadable.
TEST(ModelFile, TinyDiffusionFuzzSeedLoads) {
  std::ifstream in(fs::path(MODDM_SOURCE_DIR) / "native/fuzz/seeds/diffusion_dir/tiny_fp16_diffusion", std::ios::binary);
  const std::string input((std::istreambuf_iterator<char>(in)), {});
  const size_t marker = input.find("\n#WEIGHTS\n");
  ASSERT_NE(marker, std::string::npos);
  const fs::path dir = fs::temp_directory_path() / ("moddm_test_diffusion_seed_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  std::ofstream(dir / kDiffusionManifest, std::ios::binary) << input.substr(0, marker);
  std::ofstream(dir / kDiffusionWeights, std::ios::binary) << input.substr(marker + 10);
  EXPECT_EQ(load_error(dir), "");
  fs::remove_all(dir);
}
