// Text-to-motion generation (MoDDM): each clause of a prompt is read by the model's text condition (its vocabulary,
// unknown words mapped through WordNet, or the pretrained sentence encoder), the discrete diffusion samples motion
// tokens under classifier-free guidance window by window along the timeline, and the VQ-VAE decodes them to
// HumanML3D features. A model directory holds vqvae.json/.pt and diffusion.json/.pt (models/motion_diffusion.h),
// and for a model that reads sentences repertoire.json/.pt.
#pragma once
#include <torch/torch.h>

#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "models/diffusion_sampler.h"
#include "models/motion_diffusion.h"
#include "models/repertoire.h"
#include "models/timeline.h"
#include "models/vqvae.h"
#include "motion/progress.h"
#include "text/coverage.h"
#include "text/vocabulary.h"

namespace moddm {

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
  // Sample a clause longer than the training clips near it (its repertoire report's clip_seconds, their median
  // length: a run 3 s) in pieces no longer than them, each continuing the last: stretched past what it saw, a
  // model slows a 5-s run down. Off by default: Bandai-Namco's own captions at their clips' lengths, half of them
  // longer than the median, score a little worse so (docs/RESULTS.md, "Long clauses in pieces"). A model without
  // recorded clip lengths (its own vocabulary, repertoire version 1) has no pieces.
  bool pieces = false;
  // Each clause of the prompt as long as the training clips whose captions are near it (its repertoire report's
  // clip_seconds: a jog 3 s, a wave 6.8 s), as text-to-motion models that predict a length from the text do, instead
  // of an equal share of `seconds`; a clause outside the repertoire, or an empty prompt, keeps its share. Needs a
  // model that reads sentences with recorded clip lengths (repertoire version 2); segments keep their own lengths.
  bool lengths_from_text = false;
};

// Where a caption's motion lies on the timeline, in tokens.
struct PlannedSegment {
  std::string prompt;  // as the model reads it (a clause with its borrowed subject)
  int64_t first_token = 0, tokens = 0;
  int64_t piece_tokens = 0;  // sampled in pieces of at most this many tokens (GenerationRequest::pieces); 0: none
};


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

  // The captions and token counts a request asks for: its segments, or its prompt's clauses sharing its seconds;
  // with their pieces.
  std::vector<PlannedSegment> plan_segments(const GenerationRequest& request) const;
  // The sampling windows of a request, as generate() runs them; of its segments when planned already.
  std::vector<TimelineWindow> plan_windows(const GenerationRequest& request) const;
  std::vector<TimelineWindow> plan_windows(const GenerationRequest& request,
                                           const std::vector<PlannedSegment>& segments) const;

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
  // plan_segments() before the pieces, which need each caption's coverage (generate() encodes each once).
  std::vector<PlannedSegment> timeline_segments(const GenerationRequest& request) const;
  // The longest piece of a clause of `tokens` tokens from its coverage (0: one piece).
  int64_t piece_tokens(const ClauseCoverage& coverage, int64_t tokens) const;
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
