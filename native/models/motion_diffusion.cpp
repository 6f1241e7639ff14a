#include "models/motion_diffusion.h"

#include <filesystem>
#include <stdexcept>

#include "models/model_file.h"

namespace fs = std::filesystem;

namespace moddm {

void DiffusionConfig::validate() const {
  if (sentence) {
    sentence->validate();
  } else {
    text.validate();
  }
  denoiser.validate();
  if (denoiser.context_width != (sentence ? sentence->width : text.width))
    throw std::invalid_argument("diffusion config: the denoiser's context width must equal the text condition's width");
  if (min_tokens < 1 || min_tokens > denoiser.max_tokens)
    throw std::invalid_argument("diffusion config: min_tokens must be within [1, max_tokens]");
  if (frames_per_token < 1 || fps < 1) throw std::invalid_argument("diffusion config: frames_per_token and fps must be positive");
  // A timeline of kMaxTimelineSeconds is seconds * fps / frames_per_token tokens; 16 frames is the VQ-VAE's most.
  model_file::require_at_most(frames_per_token, 16, "diffusion config: frames_per_token");
  model_file::require_at_most(fps, 240, "diffusion config: fps");
  if (!(caption_drop >= 0.0 && caption_drop < 1.0)) throw std::invalid_argument("diffusion config: caption_drop must be in [0, 1)");
  if (!(aux_weight >= 0.0)) throw std::invalid_argument("diffusion config: aux_weight must be >= 0");
  if (!(default_guidance >= 0.0 && default_guidance <= 100.0))
    throw std::invalid_argument("diffusion config: the default guidance must be in [0, 100]");
  if (!(default_truncation > 0.0 && default_truncation <= 1.0))
    throw std::invalid_argument("diffusion config: the default truncation must be in (0, 1]");
}

nlohmann::json DiffusionConfig::to_json() const {
  nlohmann::json j = {{"denoiser", denoiser.to_json()}, {"min_tokens", min_tokens},
                      {"frames_per_token", frames_per_token}, {"fps", fps}, {"caption_drop", caption_drop},
                      {"aux_weight", aux_weight},
                      {"sampling", {{"guidance", default_guidance}, {"truncation", default_truncation}}}};
  if (sentence) {
    j["sentence_condition"] = sentence->to_json();
  } else {
    j["text_encoder"] = text.to_json();
  }
  return j;
}

DiffusionConfig DiffusionConfig::from_json(const nlohmann::json& j) {
  if (!j.is_object() || !(j.contains("text_encoder") || j.contains("sentence_condition")) || !j.contains("denoiser"))
    throw std::runtime_error("diffusion config: needs a \"text_encoder\" or \"sentence_condition\" section and a \"denoiser\" one");
  DiffusionConfig c;
  if (j.contains("sentence_condition")) {
    c.sentence = SentenceConditionConfig::from_json(j["sentence_condition"]);
  } else {
    c.text = TextEncoderConfig::from_json(j["text_encoder"]);
  }
  c.denoiser = DenoiserConfig::from_json(j["denoiser"]);
  c.min_tokens = model_file::config_int(j, "min_tokens", "diffusion config");
  c.frames_per_token = model_file::config_int(j, "frames_per_token", "diffusion config");
  c.fps = model_file::config_int(j, "fps", "diffusion config");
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
  if (config_.sentence) {
    sentence_condition = register_module("sentence_condition", SentenceCondition(*config_.sentence));
  } else {
    text_encoder = register_module("text_encoder", TextEncoder(config_.text));
  }
  denoiser = register_module("denoiser", Denoiser(config_.denoiser));
}

TextCondition MotionDiffusionImpl::condition_sentences(const std::vector<const CaptionFeatures*>& captions,
                                                       const std::vector<bool>& drop) {
  if (!sentence_condition)
    throw std::logic_error("this diffusion model reads word ids of its own vocabulary, not sentence-encoder features");
  return sentence_condition->forward(captions, drop);
}

TextCondition MotionDiffusionImpl::condition(const std::vector<std::vector<int64_t>>& ids, const std::vector<bool>& drop) {
  if (!text_encoder)
    throw std::logic_error("this diffusion model reads sentence-encoder features, not word ids");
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
    throw std::runtime_error(path + ": " + e.what() + "; copy the model again or retrain with `moddm train diffusion`");
  }
  if (!config.sentence && vocabulary.size() != config.text.vocab_size)
    throw std::runtime_error(path + ": the vocabulary has " + std::to_string(vocabulary.size()) +
                             " words but the text encoder expects " + std::to_string(config.text.vocab_size));
  MotionDiffusion model(config);
  const std::string weights = model_file::weights_path(dir, kDiffusionManifest, manifest, kDiffusionWeights);
  model_file::assign_module_tensors(*model, model_file::load_tensors(weights), weights);
  model->eval();
  return model;
}

void blend_weights(MotionDiffusion& model, const Vocabulary& vocabulary, const MotionDiffusion& other,
                   const Vocabulary& other_vocabulary, double weight) {
  if (!(weight >= 0.0 && weight <= 1.0))
    throw std::invalid_argument("the blend weight must lie between 0 and 1 (the share of the other model's weights)");
  auto architecture = [](const DiffusionConfig& config) {
    nlohmann::json j = config.to_json();
    j.erase("sampling");
    return j;
  };
  if (architecture(model->config()) != architecture(other->config()))
    throw std::invalid_argument("the models differ in configuration (" + architecture(model->config()).dump() +
                                " against " + architecture(other->config()).dump() +
                                "): only two trainings of one architecture blend, e.g. a fine-tune and its start");
  if (vocabulary.to_json() != other_vocabulary.to_json())
    throw std::invalid_argument("the models read different vocabularies: only two trainings of one model blend");
  const model_file::TensorMap theirs = model_file::module_tensors(*other);
  torch::NoGradGuard no_grad;
  for (auto& [name, mine] : model_file::module_tensors(*model))
    if (mine.is_floating_point()) mine.lerp_(theirs.at(name).to(mine.scalar_type()), weight);
}

void MotionDiffusionImpl::set_sampling_defaults(double guidance, double truncation) {
  DiffusionConfig changed = config_;
  changed.default_guidance = guidance;
  changed.default_truncation = truncation;
  changed.validate();
  config_ = changed;
}

}  // namespace moddm
