// What the training loops (VQ-VAE, diffusion, evaluator) share: the learning-rate schedule, the checkpoint
// archive with its random-generator state, the CSV log, and the step loop with its progress, interrupt,
// validation and checkpoint cadence, best-checkpoint rule and data-parallel ranks (training/distributed.h).
#pragma once
#include <torch/torch.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <fstream>
#include <functional>
#include <random>
#include <string>
#include <vector>

#include "motion/progress.h"
#include "training/distributed.h"

namespace moddm {

// Linear warm-up over `warmup` steps, then cosine decay from lr to lr * final_fraction at `iterations`.
struct LearningRateSchedule {
  double lr = 1e-3;
  int64_t warmup = 0;
  int64_t iterations = 1;
  double final_fraction = 0.05;
  double at(int64_t step) const;  // step counts from 0
};

// Checkpoint values that are not tensors.
torch::Tensor string_tensor(const std::string& s);
std::string tensor_string(const torch::Tensor& t);
torch::Tensor rng_tensor(const std::mt19937_64& rng);
void set_rng(std::mt19937_64& rng, const torch::Tensor& state);

// Where a run stands, besides its model, optimiser and the loop's own random state.
struct TrainingState {
  int64_t step = 0;
  double seconds = 0;      // training time up to `step`
  double best = INFINITY;  // the best validation score so far; lower is better
  int64_t best_step = -1;
};

// A run's checkpoint: model weights, optimiser, TrainingState and what the loop adds, saved atomically.
// `best_key` is the archive name of TrainingState::best ("best_mpjpe", "best_loss"), as older checkpoints have it.
class CheckpointFile {
 public:
  using Writer = std::function<void(torch::serialize::OutputArchive&)>;
  using Reader = std::function<void(torch::serialize::InputArchive&)>;
  CheckpointFile(std::string path, std::string best_key);
  const std::string& path() const { return path_; }
  void save(const torch::nn::Module& model, const torch::optim::Optimizer& optimizer, const TrainingState& state,
            const Writer& extra) const;
  TrainingState load(torch::nn::Module& model, torch::optim::Optimizer& optimizer, const Reader& extra) const;
  // Reads what the model must be built as before load(); a damaged file is reported as such.
  void read(const Reader& read) const;

 private:
  std::string path_, best_key_;
};

// An exponential moving average of a model's parameters, which VQ-Diffusion's trainer keeps and samples with: it
// smooths the step-to-step noise of the trained weights. The decay ramps up as
// min(decay, (1 + n) / (10 + n)) over the n updates so far, so that the first updates do not keep the starting
// weights for thousands of steps.
class ParameterAverage {
 public:
  ParameterAverage(const torch::nn::Module& model, double decay);
  double decay() const { return decay_; }
  int64_t updates() const { return updates_; }
  // After each optimiser step.
  void update(const torch::nn::Module& model);
  // Runs `use` with the model's parameters replaced by their averages; the trained ones are back afterwards,
  // even when `use` throws.
  void with_averages(torch::nn::Module& model, const std::function<void()>& use) const;
  // In a checkpoint: `average/<parameter>` and the update count.
  void write(torch::serialize::OutputArchive& archive) const;
  // Restores a written average; false when the archive holds none (a checkpoint from a run without it).
  bool read(torch::serialize::InputArchive& archive, const std::string& path);

 private:
  double decay_;
  int64_t updates_ = 0;
  std::vector<std::string> names_;
  std::vector<torch::Tensor> averages_;  // in the order of names_, the model's named parameters
};

struct TrainerOptions {
  int64_t iterations = 1;  // the schedule's end
  int64_t stop_after = 0;  // stop there (0: at `iterations`); the checkpoint resumes the schedule exactly
  int64_t val_every = 0, checkpoint_every = 0, log_every = 0;  // 0: validate and log at the end only
  ProgressFn progress;     // (step, iterations, status); returning false stops like `stop`
  std::function<void(const std::string&)> log;
  const std::atomic<bool>* stop = nullptr;  // set (e.g. by SIGINT): checkpoint and return
};

// The loop settings of a training command's options (TrainVqOptions, TrainDiffusionOptions), which name them alike.
template <class Options>
TrainerOptions trainer_options(const Options& o) {
  TrainerOptions t;
  t.iterations = o.iterations;
  t.val_every = o.val_every;
  t.checkpoint_every = o.checkpoint_every;
  t.log_every = o.log_every;
  t.progress = o.progress;
  t.log = o.log;
  t.stop = o.stop;
  return t;
}

// The step loop. Rank 0 alone logs, reports progress and writes the CSV and the checkpoint; every rank steps,
// validates and takes the same decisions (an interrupt on one rank stops all).
class Trainer {
 public:
  struct Hooks {
    // One optimisation step at `step` (from 0) at learning rate `lr`. Returns this rank's share of the whole
    // batch's figures, the loss first; the trainer sums them over the ranks.
    std::function<std::vector<double>(int64_t step, double lr)> step;
    // The summed figures of the step just taken (every rank): the progress status.
    std::function<std::string(const std::vector<double>& figures, double lr)> status;
    // A CSV row is due after `step`: the figures' means since the last row; validate when `validating`.
    struct Row {
      int64_t step;
      double lr;
      std::vector<double> means;
      bool validating;
      double steps_per_second;  // since the last row, validation excluded
    };
    std::function<std::string(const Row& row)> row;
    // Writes the checkpoint (rank 0, after state() is brought up to date); empty: the run keeps none.
    std::function<void()> save_checkpoint;
    // After the last step, before the final checkpoint (may be empty).
    std::function<void(int64_t step, bool interrupted)> finish;
  };

  // `state` is the run's (resumed or fresh); `csv` receives the rows (nullptr: none).
  Trainer(TrainerOptions options, const LearningRateSchedule& schedule, torch::optim::Optimizer& optimizer,
          TrainingState& state, const Distributed& ranks, std::ofstream* csv = nullptr);

  // Runs from state().step to the last step; returns true when interrupted. The final checkpoint is written
  // however the run ends.
  bool run(const Hooks& hooks);

  double elapsed() const;  // the run's training seconds, sessions before this one included
  void log(const std::string& line) const;  // rank 0
  bool is_main() const { return ranks_.is_main(); }
  const Distributed& ranks() const { return ranks_; }
  // The best-checkpoint rule: a validation score below the best so far becomes the best.
  bool improves(int64_t step, double score);
  const TrainingState& state() const { return state_; }
  int64_t last_step() const;

 private:
  TrainerOptions options_;
  LearningRateSchedule schedule_;
  torch::optim::Optimizer& optimizer_;
  TrainingState& state_;
  const Distributed& ranks_;
  std::ofstream* csv_;
  std::chrono::steady_clock::time_point started_;
  double seconds_before_;
};

// Opens a run's CSV log for appending (rank 0; others get nullptr): a fresh run writes the header, a resumed
// one keeps the rows up to the checkpoint's step.
std::unique_ptr<std::ofstream> open_training_log(const std::string& path, const std::string& header, bool resuming,
                                                 int64_t step, const Distributed& ranks);

// "%.*g" of v.
std::string format_figure(double v, int precision = 6);

}  // namespace moddm
