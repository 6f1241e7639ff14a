// Models with their own vocabulary (v3, and those users trained) generate exactly the tokens they did before
// models that read sentences existed: fixed prompts and seeds against tokens recorded then (data/v3_tokens.json).
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "models/motion_generator.h"
#include "models/torch_runtime.h"

namespace fs = std::filesystem;

namespace moddm {
namespace {

const fs::path kV3 = fs::path(MODDM_SOURCE_DIR) / "models" / "default";

TEST(V3Regression, GeneratesTheRecordedTokens) {
  std::ifstream in(fs::path(MODDM_SOURCE_DIR) / "native/tests/models/data/v3_tokens.json");
  ASSERT_TRUE(in);
  const nlohmann::json recorded = nlohmann::json::parse(in);
  configure_torch_threads(1);
  const auto generator = MotionGenerator::load(kV3.string());
  ASSERT_FALSE(generator->config().sentence) << kV3 << " must be the model with its own vocabulary";
  ASSERT_EQ(generator->vocabulary().size(), 304);
  for (const nlohmann::json& c : recorded["cases"]) {
    GenerationRequest request;
    request.prompt = c["prompt"].get<std::string>();
    request.seconds = c["seconds"].get<double>();
    request.sampling = generator->default_sampling();
    request.sampling.seed = c["seed"].get<uint64_t>();
    const GenerationResult result = generator->generate(request);
    const auto want = c["tokens"].get<std::vector<int64_t>>();
    ASSERT_EQ(result.tokens.size(1), int64_t(want.size())) << request.prompt;
    const std::vector<int64_t> got(result.tokens.data_ptr<int64_t>(), result.tokens.data_ptr<int64_t>() + want.size());
    EXPECT_EQ(got, want) << "\"" << request.prompt << "\", seed " << request.sampling.seed;
  }
}

}  // namespace
}  // namespace moddm
