#include "models/motion_generator.h"

#include <unistd.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <stdexcept>

#include "models/model_file.h"
#include "text/tokenizer.h"

namespace fs = std::filesystem;

namespace moddm {

namespace {

int64_t get_int(const nlohmann::json& j, const char* key) {
  if (!j.contains(key) || !j[key].is_number_integer())
    throw std::runtime_error(std::string("diffusion config: field \"") + key + "\" is missing or not an integer");
  return j[key].get<int64_t>();
}

}  // namespace

void DiffusionConfig::validate() const {
  text.validate();
  denoiser.validate();
  if (denoiser.context_width != text.width)
    throw std::invalid_argument("diffusion config: the denoiser's context width must equal the text encoder width");
  if (min_tokens < 1 || min_tokens > denoiser.max_tokens)
    throw std::invalid_argument("diffusion config: min_tokens must be within [1, max_tokens]");
  if (frames_per_token < 1 || fps < 1) throw std::invalid_argument("diffusion config: frames_per_token and fps must be positive");
  if (!(caption_drop >= 0.0 && caption_drop < 1.0)) throw std::invalid_argument("diffusion config: caption_drop must be in [0, 1)");
  if (!(aux_weight >= 0.0)) throw std::invalid_argument("diffusion config: aux_weight must be >= 0");
  if (!(default_guidance >= 0.0 && default_guidance <= 100.0))
    throw std::invalid_argument("diffusion config: the default guidance must be in [0, 100]");
  if (!(default_truncation > 0.0 && default_truncation <= 1.0))
    throw std::invalid_argument("diffusion config: the default truncation must be in (0, 1]");
}

nlohmann::json DiffusionConfig::to_json() const {
  return {{"text_encoder", text.to_json()}, {"denoiser", denoiser.to_json()}, {"min_tokens", min_tokens},
          {"frames_per_token", frames_per_token}, {"fps", fps}, {"caption_drop", caption_drop},
          {"aux_weight", aux_weight},
          {"sampling", {{"guidance", default_guidance}, {"truncation", default_truncation}}}};
}

DiffusionConfig DiffusionConfig::from_json(const nlohmann::json& j) {
  if (!j.is_object() || !j.contains("text_encoder") || !j.contains("denoiser"))
    throw std::runtime_error("diffusion config: needs \"text_encoder\" and \"denoiser\" sections");
  DiffusionConfig c;
  c.text = TextEncoderConfig::from_json(j["text_encoder"]);
  c.denoiser = DenoiserConfig::from_json(j["denoiser"]);
  c.min_tokens = get_int(j, "min_tokens");
  c.frames_per_token = get_int(j, "frames_per_token");
  c.fps = get_int(j, "fps");
  c.caption_drop = j.value("caption_drop", c.caption_drop);
  c.aux_weight = j.value("aux_weight", c.aux_weight);
  if (j.contains("sampling")) {
    const nlohmann::json& sampling = j["sampling"];
    if (!sampling.is_object()) throw std::runtime_error("diffusion config: \"sampling\" must be an object");
    c.default_guidance = sampling.value("guidance", c.default_guidance);
    c.default_truncation = sampling.value("truncation", c.default_truncation);
  }
  c.validate();
  return c;
}

MotionDiffusionImpl::MotionDiffusionImpl(const DiffusionConfig& config) : config_(config) {
  config_.validate();
  text_encoder = register_module("text_encoder", TextEncoder(config_.text));
  denoiser = register_module("denoiser", Denoiser(config_.denoiser));
}

TextCondition MotionDiffusionImpl::condition(const std::vector<std::vector<int64_t>>& ids, const std::vector<bool>& drop) {
  const int64_t B = int64_t(ids.size());
  auto packed = pack_word_ids(ids, config_.text.max_words);
  auto use_null = torch::zeros({B}, torch::kBool);
  bool any_text = false;
  for (int64_t b = 0; b < B; ++b) {
    bool null = ids[b].empty() || (!drop.empty() && drop[b]);
    use_null[b] = null;
    any_text = any_text || !null;
  }
  auto null = text_encoder->null_condition(B);
  if (!any_text) return null;
  // Rows without words get one pad word attended to, then are replaced by the null condition.
  auto valid = packed.second.clone();
  valid.index_put_({torch::indexing::Slice(), 0}, true);
  return select_conditions(text_encoder->forward(packed.first, valid), null, use_null);
}

void save_diffusion(const std::string& dir, MotionDiffusion& model, const Vocabulary& vocabulary,
                    const nlohmann::json& summary, bool half) {
  nlohmann::json m = {{"format", kDiffusionFormat},
                      {"format_version", kDiffusionFormatVersion},
                      {"weights", kDiffusionWeights},
                      {"weights_dtype", half ? "float16" : "float32"},
                      {"config", model->config().to_json()},
                      {"vocabulary", vocabulary.to_json()},
                      {"training", summary}};
  fs::create_directories(dir);
  model_file::TensorMap tensors = model_file::module_tensors(*model);
  model_file::save_tensors((fs::path(dir) / kDiffusionWeights).string(),
                           half ? model_file::half_precision(std::move(tensors)) : tensors);
  model_file::write_manifest(dir, kDiffusionManifest, m);
}

MotionDiffusion load_diffusion(const std::string& dir, Vocabulary& vocabulary, nlohmann::json& manifest) {
  manifest = model_file::read_manifest(dir, kDiffusionManifest, kDiffusionFormat, kDiffusionFormatVersion);
  const std::string path = (fs::path(dir) / kDiffusionManifest).string();
  DiffusionConfig config;
  try {
    if (!manifest.contains("config") || !manifest.contains("vocabulary"))
      throw std::runtime_error("lacks \"config\" or \"vocabulary\"");
    config = DiffusionConfig::from_json(manifest["config"]);
    vocabulary = Vocabulary::from_json(manifest["vocabulary"]);
  } catch (const std::exception& e) {
    throw std::runtime_error(path + ": " + e.what() + "; retrain with `moddm train diffusion`");
  }
  if (vocabulary.size() != config.text.vocab_size)
    throw std::runtime_error(path + ": the vocabulary has " + std::to_string(vocabulary.size()) +
                             " words but the text encoder expects " + std::to_string(config.text.vocab_size));
  MotionDiffusion model(config);
  const std::string weights = (fs::path(dir) / manifest.value("weights", std::string(kDiffusionWeights))).string();
  model_file::assign_module_tensors(*model, model_file::load_tensors(weights), weights);
  model->eval();
  return model;
}

MotionGenerator::MotionGenerator(std::string dir, MotionTokenizer tokenizer, MotionDiffusion model, Vocabulary vocabulary,
                                 nlohmann::json manifest)
    : dir_(std::move(dir)), tokenizer_(std::move(tokenizer)), model_(std::move(model)),
      vocabulary_(std::move(vocabulary)), manifest_(std::move(manifest)),
      schedule_(model_->config().denoiser.num_codes, model_->config().denoiser.steps) {
  try {
    lexicon_ = &WordNetLexicon::shared();
  } catch (const std::exception&) {
    lexicon_ = nullptr;
  }
}

std::shared_ptr<MotionGenerator> MotionGenerator::load(const std::string& model_dir) {
  if (!fs::is_directory(model_dir))
    throw std::runtime_error("model directory " + model_dir + " does not exist; pass --model DIR (a directory with "
                             "vqvae.json and diffusion.json) or set MODDM_MODEL");
  MotionTokenizer tokenizer = MotionTokenizer::load(model_dir);
  Vocabulary vocabulary;
  nlohmann::json manifest;
  MotionDiffusion model = load_diffusion(model_dir, vocabulary, manifest);
  if (model->config().denoiser.num_codes != tokenizer.codebook_size())
    throw std::runtime_error(model_dir + ": diffusion.json was trained on " +
                             std::to_string(model->config().denoiser.num_codes) + " codes but vqvae.json has " +
                             std::to_string(tokenizer.codebook_size()) + "; retrain the diffusion on this VQ-VAE");
  if (model->config().frames_per_token != tokenizer.config().frames_per_token())
    throw std::runtime_error(model_dir + ": diffusion and VQ-VAE disagree on frames per token");
  return std::shared_ptr<MotionGenerator>(
      new MotionGenerator(model_dir, std::move(tokenizer), std::move(model), std::move(vocabulary), std::move(manifest)));
}

void MotionDiffusionImpl::set_sampling_defaults(double guidance, double truncation) {
  DiffusionConfig changed = config_;
  changed.default_guidance = guidance;
  changed.default_truncation = truncation;
  changed.validate();
  config_ = changed;
}

SamplingOptions MotionGenerator::default_sampling() const {
  SamplingOptions options;
  options.guidance = config().default_guidance;
  options.truncation = config().default_truncation;
  return options;
}

Encoded MotionGenerator::encode_prompt(const std::string& prompt) const { return vocabulary_.encode(prompt, lexicon_); }

int64_t MotionGenerator::tokens_for_seconds(double seconds) const {
  const auto& c = config();
  if (!std::isfinite(seconds) || seconds < c.min_seconds() - 1e-9 || seconds > c.max_seconds() + 1e-9) {
    char buf[200];
    std::snprintf(buf, sizeof buf, "duration %g s is outside what this model supports (%.1f to %.1f s)", seconds,
                  c.min_seconds(), c.max_seconds());
    throw std::invalid_argument(buf);
  }
  int64_t n = int64_t(std::llround(seconds * double(c.fps) / double(c.frames_per_token)));
  return std::clamp(n, c.min_tokens, c.denoiser.max_tokens);
}

GenerationResult MotionGenerator::generate(const GenerationRequest& request, const ProgressFn& progress) const {
  const int64_t length = tokens_for_seconds(request.seconds);
  if (request.count < 1 || request.count > 64)
    throw std::invalid_argument("count must be between 1 and 64, got " + std::to_string(request.count));
  Encoded encoded = encode_prompt(request.prompt);
  torch::NoGradGuard no_grad;
  const int64_t n = request.count;
  // The caption rows, then the null rows, computed once for all steps.
  std::vector<std::vector<int64_t>> ids(size_t(n), encoded.ids);
  ids.resize(size_t(2 * n));
  TextCondition both = model_->condition(ids);
  TextCondition cond{both.features.narrow(0, 0, n), both.valid.narrow(0, 0, n)};
  SamplingOptions options = request.sampling;
  if (encoded.ids.empty()) options.guidance = 1.0;  // unconditional: the caption rows already hold the null condition
  auto valid = torch::ones({2 * n, length}, torch::kBool);
  X0Predictor predict = [&](const torch::Tensor& x_t, int64_t t, bool with_null) {
    const int64_t rows = x_t.size(0);
    auto steps = torch::full({rows}, t, torch::kLong);
    return model_->forward(x_t, steps, valid.narrow(0, 0, rows), with_null ? both : cond);
  };
  GenerationResult result;
  result.tokens = sample_tokens(schedule_, predict, n, length, options, progress);
  result.features = tokenizer_.decode_batch(result.tokens);
  result.word_mappings = std::move(encoded.mappings);
  return result;
}

std::string default_model_dir() {
  if (const char* env = std::getenv("MODDM_MODEL"); env && *env) return env;
  auto search_up = [](fs::path dir) -> std::string {
    for (; !dir.empty(); dir = dir.parent_path()) {
      fs::path candidate = dir / "models" / "default";
      if (fs::exists(candidate / kDiffusionManifest)) return candidate.string();
      if (dir == dir.parent_path()) break;
    }
    return {};
  };
  std::error_code ec;
  fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  if (!ec) {
    if (auto found = search_up(exe.parent_path()); !found.empty()) return found;
  }
  if (auto found = search_up(fs::current_path()); !found.empty()) return found;
  return "models/default";
}

}  // namespace moddm
