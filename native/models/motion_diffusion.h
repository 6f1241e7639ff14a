// The MoDDM diffusion network and its file: the text condition (a text encoder over the model's own vocabulary,
// or the projection of a frozen pretrained sentence encoder's features) with its learned null condition, and the
// denoiser, trained together; diffusion.json carries the configuration, the vocabulary and the training summary,
// diffusion.pt the weights.
#pragma once
#include <torch/torch.h>

#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "models/denoiser.h"
#include "models/sentence_condition.h"
#include "models/text_encoder.h"
#include "text/vocabulary.h"

namespace moddm {

// Everything diffusion.json stores under "config".
struct DiffusionConfig {
  TextEncoderConfig text;  // the caption encoder trained with the model over its own vocabulary (v3)...
  // ...or, when set, the condition read from a frozen pretrained sentence encoder (then `text` is unused).
  std::optional<SentenceConditionConfig> sentence;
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

// The condition (a text encoder over the model's vocabulary, or the projection of a pretrained sentence encoder's
// features, with its null condition) + the denoiser, trained together.
class MotionDiffusionImpl : public torch::nn::Module {
 public:
  explicit MotionDiffusionImpl(const DiffusionConfig& config);
  bool reads_sentences() const { return config_.sentence.has_value(); }
  // Captions as word-id lists (a model with its own vocabulary); an empty list, or drop[b], gives the null condition.
  TextCondition condition(const std::vector<std::vector<int64_t>>& ids, const std::vector<bool>& drop = {});
  // Captions as sentence-encoder features (a model that reads sentences); nullptr, or drop[b], gives the null one.
  TextCondition condition_sentences(const std::vector<const CaptionFeatures*>& captions,
                                    const std::vector<bool>& drop = {});
  torch::Tensor forward(const torch::Tensor& x_t, const torch::Tensor& t, const torch::Tensor& valid,
                        const TextCondition& text) {
    return denoiser->forward(x_t, t, valid, text);
  }
  TextEncoder text_encoder{nullptr};              // null for a model that reads sentences
  SentenceCondition sentence_condition{nullptr};  // null for a model with its own vocabulary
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

// Interpolates the weights in place, (1 - weight) * model + weight * other: two trainings of one architecture that
// share their start (a fine-tune and the model it began from) blend into one that keeps some of what each does
// best (Wortsman et al. 2022, WiSE-FT). Throws std::invalid_argument unless 0 <= weight <= 1 and both have the
// same configuration (sampling defaults aside) and vocabulary.
void blend_weights(MotionDiffusion& model, const Vocabulary& vocabulary, const MotionDiffusion& other,
                   const Vocabulary& other_vocabulary, double weight);

}  // namespace moddm
