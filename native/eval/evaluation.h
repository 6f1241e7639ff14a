// `moddm eval`: the metric suite over the rows of a results table (real motions, VQ-VAE reconstruction,
// MoDDM under several sampling settings) and a guidance-scale sweep, on held-out captions: a sweep tunes a
// setting, so it runs on the validation split only, and the test split is then reported once with the setting chosen.
//
// Protocol (REFERENCE.md section 5, adapted to CPU budgets):
// - One caption per test clip, drawn with the seed; the clip's motion is the caption's segment, cut to its first
//   196 rows. `texts` of these items, in a seeded order, are evaluated by every row, paired: the same captions,
//   durations and generation seeds.
// - Generated rows synthesise one motion per text once; the R repeats redraw the pools of 32 (R-precision), the
//   Diversity pairs and the MultiModality pairs. FID and MM-Dist therefore have no spread over the repeats
//   (their CI is reported as 0), unlike Guo et al., who regenerate every repeat.
// - FID compares a row's motions with the embeddings of every test item (the real reference set).
#pragma once
#include <cstdint>
#include <functional>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "eval/metrics.h"
#include "eval/motion_physics.h"
#include "models/vqvae.h"
#include "motion/progress.h"

namespace moddm {

struct EvalOptions {
  std::string data_dir, model_dir, evaluator_dir;
  std::string model_t200_dir, model_t50_dir;  // optional models trained with T = 200 / 50
  std::string split = "test";  // "val" or "test"; a guidance sweep needs "val"
  std::vector<std::string> rows = {"real", "recon", "moddm", "noguide", "t200", "t50", "fast25"};
  std::vector<double> guidance_sweep;  // empty: no sweep
  // Sampling of the generated rows; unset: the model's tuned defaults (diffusion.json config.sampling).
  std::optional<double> guidance, truncation;
  bool pieces = false;  // GenerationRequest::pieces of the generated rows
  TokenSearch recon_search;  // how the recon row encodes; TokenSearch::nearest() is plain nearest-code encoding
  int64_t texts = 64;
  int repeats = 20;
  int pool = 32;
  int diversity_pairs = 300;
  int64_t mm_texts = 0;  // MultiModality texts (0 skips it); mm_generations motions each, mm_pairs pairs
  int64_t mm_generations = 30;
  int mm_pairs = 10;
  uint64_t seed = 0;
  int threads = 1;  // see EvaluatorTrainOptions::threads
};

struct MetricRow {
  std::string key;    // "real", "recon", "moddm", ... or "guidance=2"
  std::string name;   // what the row is, honestly: model T, steps and guidance
  std::string skipped;  // reason, empty when evaluated
  metrics::Interval top1, top2, top3, fid, mm_dist, diversity, multimodality;
  bool has_multimodality = false;
  double action_accuracy = 0, style_accuracy = 0;
  // Per action label of the texts: how many of its motions the classifier recognised, out of how many.
  std::map<std::string, std::pair<int64_t, int64_t>> action_hits;
  physics::MotionPhysics physics;
  int64_t motions = 0;
  double seconds_per_motion = 0;  // generation (or reconstruction) time
  double guidance = 0;
  double truncation = 1;
  int64_t steps = 0;
  nlohmann::json to_json() const;
};

struct EvalReport {
  std::vector<MetricRow> rows;
  std::vector<MetricRow> sweep;  // one row per guidance scale
  nlohmann::json settings;
  std::string to_markdown() const;
  nlohmann::json to_json() const;
};

// Logs plain lines (the time estimate, skipped rows) through `log`; progress counts motions.
EvalReport run_evaluation(const EvalOptions& options, const ProgressFn& progress = {},
                          const std::function<void(const std::string&)>& log = {});

}  // namespace moddm
