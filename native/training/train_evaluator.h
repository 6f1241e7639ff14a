// Training of the metric suite's evaluator (eval/evaluator.h): the text and motion encoders, contrastively
// (InfoNCE) with action and style classifiers, on the training split, with the trainer of all training loops
// (training/trainer.h).
#pragma once
#include <cstdint>
#include <nlohmann/json.hpp>
#include <string>

#include "eval/evaluator.h"
#include "motion/progress.h"
#include "training/distributed.h"

namespace moddm {

struct EvaluatorTrainOptions {
  std::string data_dir, out_dir;
  uint64_t seed = 1234;
  int64_t iterations = 800;  // about 0.3-0.7 s each on the 2-core machine: within 10 minutes
  int64_t batch = 64;
  double learning_rate = 1e-3;
  double classifier_weight = 0.5;  // weight of each cross-entropy (action, style) next to InfoNCE
  // One ATen thread: measured on the shared 2-core machine, 2 threads took 8 s per iteration against 0.7 s.
  int threads = 1;
  EvaluatorConfig config;  // architecture; words/actions/styles are filled from the data
  // Ranks of a data-parallel run; `batch` is the global batch. Each rank's contrastive loss takes its negatives
  // from its own rows only, so N ranks are not the same training as one process with the whole batch.
  DistributedOptions distributed;
};

struct EvaluatorTrainSummary {
  int64_t iterations = 0;
  double first_loss = 0, final_loss = 0;  // mean total loss of the first / last 50 iterations (a fifth of shorter runs)
  double val_r_precision_top1 = 0, val_r_precision_top3 = 0, val_action_accuracy = 0, val_style_accuracy = 0;
  double seconds = 0;
  nlohmann::json to_json() const;
};

// Trains on the "train" split, reports on "val", writes evaluator.json + evaluator.pt to out_dir.
EvaluatorTrainSummary train_evaluator(const EvaluatorTrainOptions& options, const ProgressFn& progress = {});

}  // namespace moddm
