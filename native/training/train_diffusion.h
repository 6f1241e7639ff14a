// Training loop of the text-conditioned discrete diffusion (the MoDDM second stage): the dataset is tokenised
// once with the model directory's VQ-VAE (cached next to it), the vocabulary is built from the training
// captions, and the text encoder + denoiser are trained with VQ-Diffusion's objective (importance-sampled steps,
// KL + auxiliary loss), caption dropout for classifier-free guidance, AdamW with warm-up and cosine decay,
// periodic validation, CSV log, resumable checkpoints (training/trainer.h); the best-validation weights are kept
// as the model. Data-parallel over c10d.
#pragma once
#include <atomic>
#include <cstdint>
#include <functional>
#include <nlohmann/json.hpp>
#include <random>
#include <string>
#include <vector>

#include "models/motion_generator.h"
#include "motion/progress.h"
#include "training/window_sampler.h"
#include "training/distributed.h"

namespace moddm {

// A clip's tokens with its captions.
struct TokenClip {
  std::string id;
  std::vector<int64_t> tokens;
  std::vector<Caption> captions;
};

// Encodes every clip of `dataset` with `tokenizer` and `search`, reusing cache_path when it was written for the
// same clips, VQ-VAE weights and search (and rewriting it otherwise, when write_cache). An empty cache_path
// disables caching.
std::vector<TokenClip> tokenize_dataset(const MotionTokenizer& tokenizer, const MotionDataset& dataset,
                                        const std::string& cache_path,
                                        const TokenSearch& search = TokenSearch::nearest(),
                                        const ProgressFn& progress = {}, bool write_cache = true);

// One training example: a caption and the token range it describes.
struct TokenSegment {
  size_t clip = 0;
  int64_t begin = 0, end = 0;
  std::vector<int64_t> word_ids;  // a model with its own vocabulary
  int64_t caption_row = -1;       // a model that reads sentences: the caption's row of the feature table
};

// Every (clip, caption) pair with at least min_tokens tokens; captions with a start/end use that part. With
// `captions`, each segment refers to its caption's encoded features instead of holding word ids.
std::vector<TokenSegment> make_segments(const std::vector<TokenClip>& clips, const Vocabulary& vocabulary,
                                        int64_t fps, int64_t frames_per_token, int64_t min_tokens,
                                        const CaptionFeatureTable* captions = nullptr);

// A padded batch: tokens [B, L] (padding = [MASK]), valid [B, L], word ids and caption rows per row.
struct TokenBatch {
  torch::Tensor tokens, valid;
  std::vector<std::vector<int64_t>> word_ids;
  std::vector<int64_t> caption_rows;
  // The condition of rows [begin, end), drop[b] giving the null one: word ids, or the table's features.
  TextCondition condition(MotionDiffusion& model, const CaptionFeatureTable* captions, size_t begin, size_t end,
                          const std::vector<bool>& drop = {}) const;
};
// Segments longer than max_tokens are cropped at a random offset.
TokenBatch make_batch(const std::vector<TokenClip>& clips, const std::vector<const TokenSegment*>& segments,
                      int64_t max_tokens, int64_t mask_index, std::mt19937_64& rng);

// Training captions that mean nearly the same as `segment`'s: their sentence embeddings at least this close (cosine).
// At 0.7, all-MiniLM-L6-v2 groups "a person jumps forward" with other jumps but not with walks.
constexpr double kNearCaptionCosine = 0.7;

// Sampling weights that draw a caption the less often the more training captions mean nearly the same:
// 1 / n^exponent, n the segments (itself included) whose captions are within kNearCaptionCosine of its own, so that
// a few jump captions are not drowned by hundreds of walks. exponent 0: every segment weight 1.
std::vector<double> caption_rarity_weights(const std::vector<TokenSegment>& segments,
                                           const CaptionFeatureTable& captions, double exponent);

// Replaces each word id by <unk> with probability `share` (word dropout).
void drop_words(std::vector<std::vector<int64_t>>& word_ids, double share, std::mt19937_64& rng);

// The repertoire of a model that reads sentences: the training clips' captions with their recordings and lengths
// (train_seconds: each clip's; a caption with a start and end lasts that part), their features taken from
// `captions`. Logs how many of the validation clips' captions it calls outside.
Repertoire build_repertoire(const std::vector<TokenClip>& train, const std::vector<double>& train_seconds,
                            const std::vector<TokenClip>& val,
                            const CaptionFeatureTable& captions, const std::function<void(const std::string&)>& log,
                            double min_similarity = Repertoire::kDefaultMinSimilarity,
                            int64_t min_support = Repertoire::kDefaultMinSupport);

struct TrainDiffusionOptions {
  std::string data_dir, model_dir;  // model_dir must hold a trained vqvae
  DiffusionConfig config;           // text.vocab_size is set from the built vocabulary
  int min_word_count = 1;
  // Share of caption words replaced by <unk> in each training batch, so that a word the vocabulary lacks reads as
  // "something" instead of an untrained embedding. 0 (the default) reproduces runs made before it existed; a new
  // model should use about 0.05 to 0.1.
  double word_dropout = 0.0;
  int64_t iterations = 6000;
  // Stops after this step (0: at the end); the learning-rate schedule still spans `iterations`, and the checkpoint
  // written on stopping resumes exactly, so a long schedule can be trained in sessions.
  int64_t stop_after = 0;
  int64_t batch = 64;
  double lr = 4e-4;
  int64_t warmup = 300;
  double final_lr_fraction = 0.05;
  double weight_decay = 0.01;
  double clip_grad_norm = 1.0;
  uint64_t seed = 1234;
  int threads = 1;
  bool resume = false;
  // Start from a trained diffusion model directory: its architecture, vocabulary and weights (a fine-tune, e.g. on
  // a retrained tokenizer's codes); config's caption_drop and aux_weight still apply.
  std::string init_from;
  // How the clips become training tokens. Nearest codes, as v3 learnt: searched tokens decode the global path far
  // better, but score a worse reconstruction FID (docs/RESULTS.md), and no diffusion model is measured on them yet.
  TokenSearch token_search = TokenSearch::nearest();
  int64_t val_every = 500;
  int64_t checkpoint_every = 500;
  int64_t log_every = 50;
  int64_t val_samples = 512;  // validation (segment, step) pairs, fixed across the run
  // A sentence-encoder directory (scripts/fetch_text_encoder.py): the new model reads captions through that frozen
  // encoder instead of learning a vocabulary (then word_dropout and min_word_count apply to sentence_lexicon only).
  // Empty: its own vocabulary, as v3.
  std::string text_encoder;
  // With text_encoder: trainable transformer layers over the frozen encoder's projected features (0: the features
  // go to the denoiser's cross-attention as they are, as in v4).
  int64_t sentence_layers = 0;
  // With text_encoder: a trainable offset for every word piece of at least min_word_count training captions, added
  // to its frozen features; word_dropout is the share of pieces read without it in training.
  bool sentence_lexicon = false;
  // Share of the training captions drawn from each source of the prepared set (labels.tsv's dataset column),
  // uniform within a source (or by caption_balance); empty: every caption segment equally likely, as before the option.
  SourceWeights source_weights;
  // A model that reads sentences: draw its captions by caption_rarity_weights with this exponent (0: off; 0.5
  // evens out a set whose kinds of motion have very different numbers of captions, without repeating a rare one
  // as often as a common one).
  double caption_balance = 0.0;
  // Draw the captions of clips with a rarely labelled action (labels.tsv's content column) more often, by
  // rare_label_weights with this exponent, inside each source's weight; clips without a label keep theirs. 0: off.
  double action_balance = 0.0;
  // Write the model at every validation instead of only when the validation loss improves: for a run whose
  // validation captions are not drawn as its training captions are (caption_balance), so that their loss does not
  // say which step is best.
  bool keep_last = false;
  // Decay of an exponential moving average of the weights (ParameterAverage), validated and saved as the model in
  // place of the trained weights; checkpointed with them. 0: off, as runs before the option; about 0.999 for a run
  // of a few thousand steps.
  double weight_average = 0.0;
  std::string command_line;
  ProgressFn progress;
  std::function<void(const std::string&)> log;
  const std::atomic<bool>* stop = nullptr;
  DistributedOptions distributed;  // ranks of a data-parallel run; `batch` is the global batch
};

struct DiffusionValidation {
  double loss = 0, vb = 0, aux = 0;  // per token; vb averaged over uniformly spread steps
  int64_t samples = 0;
  nlohmann::json to_json() const;
};

struct TrainDiffusionResult {
  int64_t step = 0;
  bool interrupted = false;
  double seconds = 0;
  double iterations_per_second = 0;
  int64_t best_step = -1;
  DiffusionValidation best, last;
  double last_train_loss = 0;
};

// Validation loss with uniformly spread steps and fixed noise (seed), dropout off, captions kept.
DiffusionValidation validate_diffusion(MotionDiffusion& model, const MaskAndReplaceSchedule& schedule,
                                       const std::vector<TokenClip>& clips, const std::vector<TokenSegment>& segments,
                                       int64_t samples, int64_t batch, uint64_t seed,
                                       const CaptionFeatureTable* captions = nullptr);

TrainDiffusionResult train_diffusion(const TrainDiffusionOptions& options);

inline constexpr const char* kDiffusionCheckpoint = "diffusion_checkpoint.pt";
inline constexpr const char* kDiffusionTrainLog = "train_diffusion.csv";

}  // namespace moddm
