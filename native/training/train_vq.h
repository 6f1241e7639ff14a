// Training loop of the motion tokenizer (VQ-VAE): AdamW with warm-up and cosine decay, gradient clipping,
// periodic validation (reconstruction, MPJPE, codebook usage), CSV log, exact-resume checkpoints, and the
// best-validation-MPJPE weights kept as the model.
#pragma once
#include <atomic>
#include <cstdint>
#include <functional>
#include <nlohmann/json.hpp>
#include <string>

#include "models/vqvae.h"
#include "motion/progress.h"
#include "motion/skeleton.h"
#include "training/window_sampler.h"

namespace moddm {

struct TrainVqOptions {
  std::string data_dir, model_dir;
  VqConfig config;
  int64_t iterations = 8000;
  int64_t batch = 64;
  int64_t window = 64;
  // Clips shorter than the window (in Bandai-Namco most fast runs and dashes) train in their own batches of
  // this many rows (at most the window); 0 skips them. The default is the shortest clip `moddm prepare` keeps.
  int64_t short_window = kMinFrames;
  // Share of the windows that start at a clip's first frame (WindowSampler): every clip is encoded from there.
  double clip_start_fraction = 0.25;
  double lr = 2e-4;
  int64_t warmup = 500;         // linear warm-up steps, then cosine decay to lr * final_lr_fraction
  double final_lr_fraction = 0.05;
  double weight_decay = 0.0;
  double clip_grad_norm = 1.0;
  uint64_t seed = 1234;
  int threads = 2;
  bool resume = false;          // continue from MODEL_DIR/checkpoint.pt
  // Start from a trained tokenizer's weights and architecture (config's loss weights still apply). The run
  // keeps that model's normalisation (its Mean/Std, not the dataset's: a note is logged when they differ), so
  // its codes keep their meaning and a fine-tune on a merged set stays usable with the same normalisation.
  std::string init_from;
  // Share of the training windows from each source of the prepared set (labels.tsv's dataset column); empty:
  // in proportion to the frames.
  SourceWeights source_weights;
  bool freeze_encoder = false;  // train the decoder only (VqVaeImpl::freeze_encoder); kept across --resume
  int64_t val_every = 500;
  int64_t checkpoint_every = 500;
  int64_t log_every = 50;       // CSV rows of running training figures
  int64_t max_val_clips = 0;    // 0: every validation clip
  TokenSearch val_search;       // how validation encodes; its MPJPE picks the saved model
  std::string command_line;     // recorded in the manifest
  ProgressFn progress;          // (step, iterations, status); returning false stops like `stop`
  std::function<void(const std::string&)> log;  // one line per validation/checkpoint
  const std::atomic<bool>* stop = nullptr;      // set (e.g. by SIGINT): checkpoint and return
};

struct VqValidation {
  double reconstruction = 0;  // SmoothL1 on normalised features
  double mpjpe_mm = 0;        // decoded vs real global joint positions (features_to_joints)
  // Each frame's joints relative to its own pelvis, as MoMask/T2M-GPT report tokenizer MPJPE: the root
  // trajectory's drift is left out.
  double root_aligned_mpjpe_mm = 0;
  double usage = 0;           // fraction of codes used on the validation set
  double perplexity = 0;
  int64_t clips = 0, frames = 0;
  nlohmann::json to_json() const;
};

struct TrainVqResult {
  int64_t step = 0;
  bool interrupted = false;
  double seconds = 0;
  int64_t best_step = -1;
  VqValidation best, last;
};

// Whole clips cropped to multiples of 4 frames, encoded with `search`; max_clips 0 means all.
VqValidation validate_vq(VqVae& model, const MotionDataset& val, int64_t max_clips = 0,
                         const TokenSearch& search = {});

// Cosine schedule with linear warm-up (step counts from 0).
double vq_learning_rate(const TrainVqOptions& options, int64_t step);

TrainVqResult train_vq(const TrainVqOptions& options);

inline constexpr const char* kVqCheckpoint = "checkpoint.pt";
inline constexpr const char* kVqTrainLog = "train_vq.csv";

}  // namespace moddm
