// Training loop of the motion tokenizer (VQ-VAE): AdamW with warm-up and cosine decay, gradient clipping,
// periodic validation (reconstruction, MPJPE, codebook usage), CSV log, exact-resume checkpoints, and the
// best-validation-MPJPE weights kept as the model (training/trainer.h); data-parallel over c10d.
#pragma once
#include <atomic>
#include <cstdint>
#include <functional>
#include <nlohmann/json.hpp>
#include <string>

#include "models/vqvae.h"
#include "training/decoder_distillation.h"
#include "motion/progress.h"
#include "motion/skeleton.h"
#include "training/window_sampler.h"
#include "eval/tokenizer_validation.h"
#include "training/distributed.h"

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
  DecoderDistillationOptions distillation;  // with freeze_encoder: keep the teacher's decoding where it was good
  int64_t val_every = 500;
  int64_t checkpoint_every = 500;
  int64_t log_every = 50;       // CSV rows of running training figures
  int64_t max_val_clips = 0;    // 0: every validation clip
  TokenSearch val_search;       // how validation encodes; its MPJPE picks the saved model
  std::string command_line;     // recorded in the manifest
  ProgressFn progress;          // (step, iterations, status); returning false stops like `stop`
  std::function<void(const std::string&)> log;  // one line per validation/checkpoint
  const std::atomic<bool>* stop = nullptr;      // set (e.g. by SIGINT): checkpoint and return
  DistributedOptions distributed;               // ranks of a data-parallel run; `batch` is the global batch
};

struct TrainVqResult {
  int64_t step = 0;
  bool interrupted = false;
  double seconds = 0;
  int64_t best_step = -1;
  VqValidation best, last;
  torch::Tensor codebook;  // at the last step: the same on every rank of a data-parallel run
};

TrainVqResult train_vq(const TrainVqOptions& options);

inline constexpr const char* kVqCheckpoint = "checkpoint.pt";
inline constexpr const char* kVqTrainLog = "train_vq.csv";

}  // namespace moddm
