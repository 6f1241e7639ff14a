// Text-to-motion generation (MoDDM): a caption is encoded with the model's vocabulary (unknown words mapped
// through WordNet), the discrete diffusion samples motion tokens under classifier-free guidance, and the
// VQ-VAE decodes them to HumanML3D features. A model directory holds vqvae.json/.pt and diffusion.json/.pt;
// the diffusion manifest carries its configuration, the vocabulary and the training summary.
#pragma once
#include <torch/torch.h>

#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "models/denoiser.h"
#include "models/diffusion_sampler.h"
#include "models/repertoire.h"
#include "models/sentence_condition.h"
#include "models/text_encoder.h"
#include "models/vqvae.h"
#include "motion/progress.h"
#include "text/coverage.h"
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

// A caption and how long its motion lasts.
struct Segment {
  std::string prompt;
  double seconds = 0.0;
};

// Longest timeline one request may produce; longer work is several requests (each continues the last).
inline constexpr double kMaxTimelineSeconds = 600.0;
// Given motion each window of a timeline sees next to the tokens it samples, unless the request says otherwise.
// Chosen by `moddm eval --rows moddm,continued` (docs/RESULTS.md, "Continuing given motion"): with more context
// the new part follows the caption less (action accuracy 0.72 at 0.8 s, 0.76 at 0.4 s against 0.94 from scratch).
inline constexpr double kDefaultContextSeconds = 0.4;

// What to generate. The new motion is a timeline of segments, each sampled in windows of at most the model's
// max_tokens; every window after the first is in-painted after (and the last one before) the tokens around it, so
// the whole timeline decodes as one continuous motion of any length.
struct GenerationRequest {
  std::string prompt;  // split into clauses in time order (text/clauses.h); empty: unconditional
  double seconds = 6.0;  // the new motion's length, shared equally among the prompt's clauses
  std::vector<Segment> segments;  // when given: exact captions and durations instead of prompt and seconds
  int64_t count = 1;   // variations sampled together
  SamplingOptions sampling;  // start from MotionGenerator::default_sampling()
  std::vector<int64_t> before;  // given tokens the new motion continues (a clip, an earlier generation)
  std::vector<int64_t> after;   // given tokens the new motion leads into (in-betweening)
  double context_seconds = kDefaultContextSeconds;
  // The given tokens of each window are shown noised to its step (KnownTokens::noised): shown clean from the first
  // step, unlike anything in training, they pull the new part towards their own action.
  bool noised_context = true;
};

// Where a caption's motion lies on the timeline, in tokens.
struct PlannedSegment {
  std::string prompt;  // as the model reads it (a clause with its borrowed subject)
  int64_t first_token = 0, tokens = 0;
};

// One sampling pass of a timeline: tokens [begin, end) are shown to the model, [first_new, end_new) of them are
// sampled under segment `segment`'s caption and the rest are given.
struct TimelineWindow {
  int64_t begin = 0, end = 0, first_new = 0, end_new = 0;
  size_t segment = 0;
};

// The windows that sample `segment_tokens` new tokens per segment between `before` and `after` given tokens,
// left to right: each holds at most max_tokens and at least min_tokens, with up to `context` given or already
// sampled tokens on its left, and the last one up to `context` of the `after` tokens on its right. Segments
// longer than a window are sampled in near-equal parts, each continuing the one before.
std::vector<TimelineWindow> plan_timeline(int64_t before, const std::vector<int64_t>& segment_tokens, int64_t after,
                                          int64_t max_tokens, int64_t min_tokens, int64_t context);

struct GenerationResult {
  // [count, frames, 263] raw float32 features of the whole timeline, 20 fps. The given parts are their tokens'
  // own decoding (their reconstruction), fading into the timeline's over kSpliceBlendFrames at each seam.
  torch::Tensor features;
  torch::Tensor tokens;    // [count, frames / 4] int64: the given `before` tokens, the new ones, the given `after`
  std::vector<WordMapping> word_mappings;  // words read through WordNet (or unknown), over all segments
  std::vector<PlannedSegment> segments;
  std::vector<ClauseCoverage> coverage;  // per segment: its content words the model saw rarely or never
  int64_t before_tokens = 0, after_tokens = 0;
  int64_t frames_per_token = 4;
  // Frames [new_begin, new_end) of `features` hold the new motion.
  int64_t new_begin() const { return before_tokens * frames_per_token; }
  int64_t new_end() const { return (tokens.size(1) - after_tokens) * frames_per_token; }
};

class MotionGenerator {
 public:
  // Loads vqvae + diffusion from model_dir and checks they fit together (codebook size).
  static std::shared_ptr<MotionGenerator> load(const std::string& model_dir);

  // Throws std::invalid_argument for a too short or too long timeline, bad counts, steps, tokens or segments;
  // moddm::Cancelled when progress returns false (progress counts the steps of all windows). Not for concurrent
  // use of one instance.
  GenerationResult generate(const GenerationRequest& request, const ProgressFn& progress = {}) const;

  // The captions and token counts a request asks for: its segments, or its prompt's clauses sharing its seconds.
  std::vector<PlannedSegment> plan_segments(const GenerationRequest& request) const;
  // The sampling windows of a request, as generate() runs them.
  std::vector<TimelineWindow> plan_windows(const GenerationRequest& request) const;

  // The caption as the model reads it; punctuation the vocabulary lacks is left out ("walks forward." reads as
  // "walks forward"), other unknown words are mapped through WordNet or read as <unk>. Nothing for a model that
  // reads sentences (its encoder reads every word as written).
  Encoded encode_prompt(const std::string& prompt) const;
  // How well the model knows the content words of each clause of `prompt` (split as plan_segments splits it),
  // from the training-caption counts in diffusion.json ("training"."word_counts"); for a model that reads
  // sentences, how near each clause is to its repertoire instead.
  std::vector<ClauseCoverage> coverage(const std::string& prompt) const;
  ClauseCoverage clause_coverage(const std::string& clause) const;
  // The encoder's token ids of a caption (a model that reads sentences; empty otherwise).
  std::vector<int64_t> sentence_token_ids(const std::string& caption) const;
  // Empty for a model exported without them (then the vocabulary's token counts stand in).
  const CaptionWordCounts& word_counts() const { return word_counts_; }
  // Whole tokens for a duration (seconds * fps / frames_per_token, rounded, at least 1); throws
  // std::invalid_argument for a duration that is not positive or longer than kMaxTimelineSeconds.
  int64_t tokens_for_seconds(double seconds) const;
  // The context of a request in tokens.
  int64_t context_tokens(double seconds) const;
  // Tokens of given motion (raw features at the model's fps) by the tokenizer's search encoding, for a request's
  // `before` or `after`. A length of part of a token drops its first frames when keep_end (motion to continue:
  // its end meets the new motion) and its last ones otherwise (motion to lead into).
  std::vector<int64_t> encode_motion(const Features& raw, bool keep_end, const TokenSearch& search = {}) const;

  const Vocabulary& vocabulary() const { return vocabulary_; }
  const DiffusionConfig& config() const { return model_->config(); }
  // All T steps with the model's tuned guidance and truncation, seed 0.
  SamplingOptions default_sampling() const;
  const nlohmann::json& manifest() const { return manifest_; }
  const MotionTokenizer& tokenizer() const { return tokenizer_; }
  const MaskAndReplaceSchedule& schedule() const { return schedule_; }
  const std::string& directory() const { return dir_; }

 private:
  // The windows of a request whose segments are already planned (the clauses are split once per generation).
  std::vector<TimelineWindow> plan_windows(const GenerationRequest& request,
                                           const std::vector<PlannedSegment>& segments) const;
  MotionGenerator(std::string dir, MotionTokenizer tokenizer, MotionDiffusion model, Vocabulary vocabulary,
                  nlohmann::json manifest);
  std::string dir_;
  MotionTokenizer tokenizer_;
  mutable MotionDiffusion model_;
  Vocabulary vocabulary_;
  CaptionWordCounts word_counts_;
  nlohmann::json manifest_;
  MaskAndReplaceSchedule schedule_;
  const WordNetLexicon* lexicon_ = nullptr;  // null when WordNet is not installed: unknown words stay <unk>
  std::shared_ptr<SentenceEncoder> sentence_encoder_;  // a model that reads sentences: the encoder it was trained with
  Repertoire repertoire_;                              // ... and what it was trained on
};

// The model directory used when none is given: $MODDM_MODEL, else <source tree>/models/default.
std::string default_model_dir();

}  // namespace moddm
