// Damaged diffusion model directories (diffusion.json + diffusion.pt): every refusal names the file and what to
// do, as the tokenizer's ModelFile tests ask of vqvae.json + vqvae.pt.
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <limits>
#include <vector>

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
  // The weights lie beside their manifest; a number there escaped the loader as a JSON type_error (fuzz_diffusion_dir
  // seed regression_weights_not_a_name).
  for (const nlohmann::json& name : {nlohmann::json(7), nlohmann::json("../diffusion.pt"), nlohmann::json("..")}) {
    j = good;
    j["weights"] = name;
    write_manifest(j);
    expect_error("\"weights\" must be the name of a file beside it", manifest, "copy the model again or re-export it");
  }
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

// Splits a fuzz seed (manifest, a line "#WEIGHTS", weight archive) into the two files of a model directory.
void write_fuzz_seed(const std::string& seed, const fs::path& dir, const char* manifest, const char* weights) {
  std::ifstream in(fs::path(MODDM_SOURCE_DIR) / "native/fuzz/seeds" / seed, std::ios::binary);
  const std::string input((std::istreambuf_iterator<char>(in)), {});
  const size_t marker = input.find("\n#WEIGHTS\n");
  ASSERT_NE(marker, std::string::npos) << seed;
  std::ofstream(dir / manifest, std::ios::binary) << input.substr(0, marker);
  std::ofstream(dir / weights, std::ios::binary) << input.substr(marker + 10);
}

// The fuzz seed is the smallest diffusion the config validation allows, stored as float16; it must stay loadable,
// and beside fuzz_model_dir's tokenizer seed generate, so that fuzz_diffusion_dir reaches the sampler.
TEST(ModelFile, TinyDiffusionFuzzSeedLoads) {
  const fs::path dir = fs::temp_directory_path() / ("moddm_test_diffusion_seed_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  write_fuzz_seed("diffusion_dir/tiny_fp16_diffusion", dir, kDiffusionManifest, kDiffusionWeights);
  EXPECT_EQ(load_error(dir), "");
  write_fuzz_seed("model_dir/tiny_fp16_tokenizer", dir, kVqManifest, kVqWeights);
  const auto generator = MotionGenerator::load(dir.string());
  GenerationRequest request;
  request.prompt = "walk";
  request.seconds = generator->config().min_seconds();
  request.sampling = generator->default_sampling();
  request.sampling.steps = 2;
  const auto result = generator->generate(request);
  EXPECT_EQ(result.tokens.size(1), 1);
  EXPECT_TRUE(torch::isfinite(result.features).all().item<bool>());
  fs::remove_all(dir);
}

// Every config field that sizes a tensor (or the schedule, or a timeline's token count) has an upper limit, so a
// damaged or forged manifest is refused with the file, the field and the limit instead of allocating gigabytes
// (fuzz_diffusion_dir's inputs); the limit itself is allowed.
TEST(ModelFile, DiffusionConfigSizesAreBounded) {
  const fs::path dir = fs::temp_directory_path() / ("moddm_test_diffusion_limits_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  MotionDiffusion model(tiny_config());
  save_diffusion(dir.string(), model, Vocabulary::build({"walk"}), nlohmann::json::object());
  const fs::path manifest = dir / kDiffusionManifest;
  nlohmann::json good;
  std::ifstream(manifest) >> good;
  struct Limit {
    std::string section, field;
    int64_t limit;
    std::string what;
  };
  const std::vector<Limit> limits = {
      {"text_encoder", "vocab_size", 100000, "text encoder"}, {"text_encoder", "width", 1024, "text encoder"},
      {"text_encoder", "layers", 24, "text encoder"},         {"text_encoder", "heads", 64, "text encoder"},
      {"text_encoder", "max_words", 256, "text encoder"},     {"text_encoder", "null_tokens", 64, "text encoder"},
      {"denoiser", "num_codes", 65536, "denoiser"},           {"denoiser", "max_tokens", 1024, "denoiser"},
      {"denoiser", "steps", 1000, "denoiser"},                {"denoiser", "width", 1024, "denoiser"},
      {"denoiser", "layers", 24, "denoiser"},                 {"denoiser", "heads", 64, "denoiser"},
      {"denoiser", "context_width", 1024, "denoiser"},        {"", "frames_per_token", 16, "diffusion config"},
      {"", "fps", 240, "diffusion config"}};
  for (const Limit& l : limits) {
    const std::string &section = l.section, &field = l.field, &what = l.what;
    const int64_t limit = l.limit;
    nlohmann::json j = good;
    nlohmann::json& config = section.empty() ? j["config"] : j["config"][section];
    nlohmann::json& text = j["config"]["text_encoder"];
    auto set = [&](int64_t value) {
      config[field] = value;
      // A width needs heads that divide it, and the text width is the denoiser's context width (checked after
      // both sections, so an over-limit context width leaves the text width alone).
      if (field == "width") config["heads"] = 1;
      if (field == "heads") config["width"] = value;
      if (field == "context_width" && value == limit) text["width"] = value, text["heads"] = 1;
      if (section == "text_encoder" && (field == "width" || field == "heads"))
        j["config"]["denoiser"]["context_width"] = value;
    };
    set(limit);
    EXPECT_NO_THROW(DiffusionConfig::from_json(j["config"])) << field << " " << limit;
    set(limit + 1);
    std::ofstream(manifest) << j.dump();
    const std::string error = load_error(dir);
    const std::string expected = what + ": " + field + " is " + std::to_string(limit + 1) + ", more than the limit of " +
                                 std::to_string(limit);
    EXPECT_NE(error.find(expected), std::string::npos) << error;
    EXPECT_NE(error.find(manifest.string()), std::string::npos) << error;
    EXPECT_NE(error.find("copy the model again"), std::string::npos) << error;
  }
  fs::remove_all(dir);
}

// The size known before building is what the built network holds, so the limit on it is a limit on memory; a
// manifest whose fields are each in range but whose network is not is refused naming the file.
TEST(ModelFile, DiffusionNetworkSizeIsKnownBeforeBuildingAndBounded) {
  auto held = [](const torch::nn::Module& m) {
    int64_t n = 0;
    for (const auto& p : m.parameters()) n += p.numel();
    for (const auto& b : m.buffers()) n += b.numel();
    return n;
  };
  DiffusionConfig odd = tiny_config();
  odd.text.width = odd.denoiser.context_width = 12;
  odd.text.heads = 3;
  odd.text.null_tokens = 3;
  odd.denoiser.width = 20;
  odd.denoiser.heads = 5;
  odd.denoiser.steps = 7;
  for (const DiffusionConfig& c : {tiny_config(), odd}) {
    EXPECT_EQ(c.denoiser.network_values(), held(*Denoiser(c.denoiser)));
    EXPECT_EQ(c.text.network_values(), held(*TextEncoder(c.text)));
  }
  SentenceConditionConfig sentence;
  sentence.encoder_width = 6;
  sentence.width = 10;
  sentence.heads = 5;
  sentence.null_tokens = 3;
  for (int64_t layers : {0, 2}) {
    sentence.layers = layers;
    EXPECT_EQ(sentence.network_values(), held(*SentenceCondition(sentence))) << layers << " layers";
  }
  sentence.lexicon = {3, 8, 40};
  EXPECT_EQ(sentence.network_values(), held(*SentenceCondition(sentence))) << "with a lexicon";

  const fs::path dir = fs::temp_directory_path() / ("moddm_test_diffusion_size_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  MotionDiffusion model(tiny_config());
  save_diffusion(dir.string(), model, Vocabulary::build({"walk"}), nlohmann::json::object());
  nlohmann::json j;
  std::ifstream(dir / kDiffusionManifest) >> j;
  j["config"]["denoiser"]["width"] = 1024;
  j["config"]["denoiser"]["heads"] = 4;
  j["config"]["denoiser"]["layers"] = 24;
  std::ofstream(dir / kDiffusionManifest) << j.dump();
  const std::string error = load_error(dir);
  EXPECT_NE(error.find("denoiser would hold"), std::string::npos) << error;
  EXPECT_NE(error.find("more than the limit of 100000000"), std::string::npos) << error;
  EXPECT_NE(error.find((dir / kDiffusionManifest).string()), std::string::npos) << error;
  fs::remove_all(dir);
}

// A sentence condition's own layers are part of its configuration; one written before it had any (v4) reads as
// none, and impossible values are refused by name.
TEST(ModelFile, SentenceConditionLayersRoundTripAndOlderFilesHaveNone) {
  SentenceConditionConfig c;
  c.layers = 2;
  c.dropout = 0.1;
  const SentenceConditionConfig back = SentenceConditionConfig::from_json(c.to_json());
  EXPECT_EQ(back.layers, 2);
  EXPECT_EQ(back.heads, 4);
  EXPECT_DOUBLE_EQ(back.dropout, 0.1);
  nlohmann::json older = c.to_json();
  for (const char* key : {"layers", "heads", "dropout"}) older.erase(key);
  EXPECT_EQ(SentenceConditionConfig::from_json(older).layers, 0);
  nlohmann::json odd = c.to_json();
  odd["heads"] = 3;  // 256 is no multiple of 3
  try {
    SentenceConditionConfig::from_json(odd);
    ADD_FAILURE() << "heads that do not divide the width were accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("width a multiple of heads"), std::string::npos) << e.what();
  }
  odd["heads"] = 4;
  odd["layers"] = 25;
  EXPECT_ANY_THROW(SentenceConditionConfig::from_json(odd));
}

// A lexicon's word pieces travel with the configuration (older files have none), out-of-order ids are refused, and
// its offsets move only the context positions of the pieces it holds: a new lexicon (all offsets zero) reads as
// the frozen features alone.
TEST(ModelFile, SentenceConditionLexiconOffsetsOnlyItsOwnPieces) {
  SentenceConditionConfig c;
  c.encoder_width = 6;
  c.width = 8;
  c.lexicon = {4, 9};
  c.lexicon_dropout = 0.3;
  const SentenceConditionConfig back = SentenceConditionConfig::from_json(c.to_json());
  EXPECT_EQ(back.lexicon, c.lexicon);
  EXPECT_DOUBLE_EQ(back.lexicon_dropout, 0.3);
  nlohmann::json older = c.to_json();
  older.erase("lexicon");
  EXPECT_TRUE(SentenceConditionConfig::from_json(older).lexicon.empty());
  nlohmann::json odd = c.to_json();
  odd["lexicon"]["pieces"] = {9, 4};
  EXPECT_ANY_THROW(SentenceConditionConfig::from_json(odd));

  torch::manual_seed(3);
  SentenceCondition with_lexicon(c);
  SentenceConditionConfig plain_config = c;
  plain_config.lexicon.clear();
  SentenceCondition plain(plain_config);
  for (const auto& [name, t] : model_file::module_tensors(*plain)) {
    torch::NoGradGuard no_grad;
    model_file::module_tensors(*with_lexicon).at(name).copy_(t);
  }
  with_lexicon->eval();
  plain->eval();
  const CaptionFeatures walk{torch::randn({4, 6}).to(torch::kHalf), torch::tensor({101, 9, 7, 102}, torch::kInt64),
                             torch::randn({6}).to(torch::kHalf)};
  const CaptionFeatures other{torch::randn({3, 6}).to(torch::kHalf), torch::tensor({101, 5, 102}, torch::kInt64),
                              torch::randn({6}).to(torch::kHalf)};
  const std::vector<const CaptionFeatures*> both = {&walk, &other};
  torch::NoGradGuard no_grad;
  EXPECT_TRUE(torch::allclose(with_lexicon->forward(both).features, plain->forward(both).features))
      << "zero offsets read the caption as the frozen features do";
  model_file::module_tensors(*with_lexicon).at("lexicon.weight")[2].copy_(torch::linspace(-1, 1, 8));  // piece 9
  const torch::Tensor moved = with_lexicon->forward(both).features - plain->forward(both).features;
  // Context position 0 is the sentence embedding, 1 + i the caption's token i: piece 9 is walk's token 1.
  EXPECT_GT(moved[0][2].abs().max().item<double>(), 1e-3);
  moved[0][2].zero_();
  EXPECT_LT(moved.abs().max().item<double>(), 1e-6) << "no other position moves";
  EXPECT_TRUE(torch::equal(with_lexicon->forward(both).features, with_lexicon->forward(both).features))
      << "no dropout outside training";
}

TEST(ModelFile, BlendingInterpolatesTwoTrainingsOfOneModelAndRefusesOthers) {
  const Vocabulary vocabulary = Vocabulary::build({"walk"});
  torch::manual_seed(5);
  MotionDiffusion start(tiny_config());
  torch::manual_seed(6);
  MotionDiffusion tuned(tiny_config());
  tuned->set_sampling_defaults(2.0, 1.0);  // sampling defaults are not architecture: they may differ
  const model_file::TensorMap before = model_file::module_tensors(*start), theirs = model_file::module_tensors(*tuned);
  std::map<std::string, torch::Tensor> expected;
  for (const auto& [name, t] : before) expected[name] = 0.75 * t + 0.25 * theirs.at(name);
  blend_weights(start, vocabulary, tuned, vocabulary, 0.25);
  for (const auto& [name, t] : model_file::module_tensors(*start))
    EXPECT_TRUE(torch::allclose(t, expected.at(name), 1e-6, 1e-7)) << name;

  auto refusal = [&](const MotionDiffusion& other, const Vocabulary& other_vocabulary, double weight) {
    try {
      blend_weights(start, vocabulary, other, other_vocabulary, weight);
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  EXPECT_NE(refusal(tuned, vocabulary, 1.5).find("between 0 and 1"), std::string::npos);
  EXPECT_NE(refusal(tuned, vocabulary, std::numeric_limits<double>::quiet_NaN()).find("between 0 and 1"),
            std::string::npos);
  DiffusionConfig deeper = tiny_config();
  deeper.denoiser.layers = 2;
  EXPECT_NE(refusal(MotionDiffusion(deeper), vocabulary, 0.5).find("differ in configuration"), std::string::npos);
  EXPECT_NE(refusal(tuned, Vocabulary::build({"run"}), 0.5).find("different vocabularies"), std::string::npos);
  // A refused blend leaves the weights as they were.
  for (const auto& [name, t] : model_file::module_tensors(*start))
    EXPECT_TRUE(torch::allclose(t, expected.at(name), 1e-6, 1e-7)) << name;
}
