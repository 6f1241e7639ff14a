// Text-to-motion generation (MoDDM): a caption is encoded with the model's vocabulary (unknown words mapped
// through WordNet), the discrete diffusion samples motion tokens under classifier-free guidance, and the
// VQ-VAE decodes them to HumanML3D features. A model directory holds vqvae.json/.pt and diffusion.json/.pt;
// the diffusion manifest carries its configuration, the vocabulary and the training summary.
#pragma once
#include <torch/torch.h>

#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "models/denoiser.h"
#include "models/diffusion_schedule.h"
#include "models/text_encoder.h"
#include "models/vqvae.h"
#include "motion/progress.h"
#include "text/vocabulary.h"

namespace moddm {

// Everything diffusion.json stores under "config".
struct DiffusionConfig {
  TextEncoderConfig text;
  DenoiserConfig denoiser;
  int64_t min_tokens = 10;     // shortest supported motion: 10 tokens = 40 frames = 2 s
  int64_t frames_per_token = 4;
  int64_t fps = 20;
  double caption_drop = 0.15;  // fraction of training captions replaced by the null condition
  double aux_weight = 5e-4;    // auxiliary −log p̂(k_0) weight, VQ-Diffusion's default
  // Sampling defaults tuned for this model against `moddm eval` (set by `model export`); requests that do not
  // name a guidance scale or truncation get these.
  double default_guidance = 4.0;
  double default_truncation = 1.0;

  void validate() const;
  nlohmann::json to_json() const;
  static DiffusionConfig from_json(const nlohmann::json& j);
  double min_seconds() const { return double(min_tokens * frames_per_token) / double(fps); }
  double max_seconds() const { return double(denoiser.max_tokens * frames_per_token) / double(fps); }
};

// Text encoder (with its null condition) + denoiser, trained together.
class MotionDiffusionImpl : public torch::nn::Module {
 public:
  explicit MotionDiffusionImpl(const DiffusionConfig& config);
  // Captions as word-id lists; an empty list, or drop[b], gives the null condition.
  TextCondition condition(const std::vector<std::vector<int64_t>>& ids, const std::vector<bool>& drop = {});
  torch::Tensor forward(const torch::Tensor& x_t, const torch::Tensor& t, const torch::Tensor& valid,
                        const TextCondition& text) {
    return denoiser->forward(x_t, t, valid, text);
  }
  TextEncoder text_encoder{nullptr};
  Denoiser denoiser{nullptr};
  const DiffusionConfig& config() const { return config_; }
  // What `model export --guidance/--truncation` records after tuning; throws std::invalid_argument when out of range.
  void set_sampling_defaults(double guidance, double truncation);

 private:
  DiffusionConfig config_;
};
TORCH_MODULE(MotionDiffusion);

inline constexpr const char* kDiffusionManifest = "diffusion.json";
inline constexpr const char* kDiffusionWeights = "diffusion.pt";
inline constexpr const char* kDiffusionFormat = "moddm-diffusion";
inline constexpr int kDiffusionFormatVersion = 1;

// Writes diffusion.json (format, version, config, vocabulary, training summary) + diffusion.pt atomically;
// `half` stores the weights as float16.
void save_diffusion(const std::string& dir, MotionDiffusion& model, const Vocabulary& vocabulary,
                    const nlohmann::json& summary, bool half = false);
// Reads and validates diffusion.json + diffusion.pt of dir; the vocabulary and manifest go to the out params.
MotionDiffusion load_diffusion(const std::string& dir, Vocabulary& vocabulary, nlohmann::json& manifest);

struct GenerationRequest {
  std::string prompt;  // empty (no words): unconditional generation
  double seconds = 6.0;
  int64_t count = 1;   // variations sampled together
  SamplingOptions sampling;  // start from MotionGenerator::default_sampling()
};

struct GenerationResult {
  torch::Tensor features;  // [count, frames, 263] raw float32 features, 20 fps
  torch::Tensor tokens;    // [count, frames / 4] int64
  std::vector<WordMapping> word_mappings;  // words read through WordNet (or unknown)
};

class MotionGenerator {
 public:
  // Loads vqvae + diffusion from model_dir and checks they fit together (codebook size).
  static std::shared_ptr<MotionGenerator> load(const std::string& model_dir);

  // Throws std::invalid_argument for a duration outside [min_seconds, max_seconds], bad counts or steps;
  // moddm::Cancelled when progress returns false. Not for concurrent use of one instance.
  GenerationResult generate(const GenerationRequest& request, const ProgressFn& progress = {}) const;

  // The caption as the model reads it.
  Encoded encode_prompt(const std::string& prompt) const;
  // Tokens for a duration (seconds * fps / frames_per_token, rounded), validated against the model's limits.
  int64_t tokens_for_seconds(double seconds) const;

  const Vocabulary& vocabulary() const { return vocabulary_; }
  const DiffusionConfig& config() const { return model_->config(); }
  // All T steps with the model's tuned guidance and truncation, seed 0.
  SamplingOptions default_sampling() const;
  const nlohmann::json& manifest() const { return manifest_; }
  const MotionTokenizer& tokenizer() const { return tokenizer_; }
  const MaskAndReplaceSchedule& schedule() const { return schedule_; }
  const std::string& directory() const { return dir_; }

 private:
  MotionGenerator(std::string dir, MotionTokenizer tokenizer, MotionDiffusion model, Vocabulary vocabulary,
                  nlohmann::json manifest);
  std::string dir_;
  MotionTokenizer tokenizer_;
  mutable MotionDiffusion model_;
  Vocabulary vocabulary_;
  nlohmann::json manifest_;
  MaskAndReplaceSchedule schedule_;
  const WordNetLexicon* lexicon_ = nullptr;  // null when WordNet is not installed: unknown words stay <unk>
};

// The model directory used when none is given: $MODDM_MODEL, else <source tree>/models/default.
std::string default_model_dir();

}  // namespace moddm
