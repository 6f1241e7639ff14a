// Sampling a prepared data set for training: how much each of its sources counts (--source-weights), and
// random fixed-length windows of its clips.
#pragma once
#include <torch/torch.h>

#include <cstdint>
#include <map>
#include <random>
#include <string>
#include <vector>

#include "dataset/motion_dataset.h"

namespace moddm {

// How often training draws from each source, as `--source-weights bandai=0.6,cmu=0.4` gives it: names of the
// prepared set's sources (labels.tsv's dataset column) with non-negative weights, normalised to sum to 1 when
// applied. Empty: each source in proportion to its frames (or segments), as without the option.
using SourceWeights = std::map<std::string, double>;
// Throws std::invalid_argument for malformed text, a repeated name, a negative or non-finite weight, or all zero.
SourceWeights parse_source_weights(const std::string& text);
// The normalised weight of each source the dataset has; throws naming the known sources when `weights` names
// one the dataset lacks or leaves one out, or when the dataset records no sources.
std::map<std::string, double> resolve_source_weights(const MotionDataset& dataset, const SourceWeights& weights);
// Sampling weights of items (e.g. caption segments) from their sources' names, so that each source gets its
// resolved weight and its items shares of it in proportion to `item_weights` (equal shares when empty). Throws
// when a source with a positive weight has no item (or only items of weight 0).
std::vector<double> source_item_weights(const std::vector<std::string>& item_sources,
                                        const std::map<std::string, double>& resolved,
                                        const std::vector<double>& item_weights = {});
// Draw weights that raise items of rare labels (e.g. labels.tsv's actions) towards the common ones without
// lowering any: an item whose label n items share weighs max(1, m / n)^exponent, m the median of n over the
// labelled items; unlabelled items (an empty label) weigh 1. Lowering the common labels instead, as a plain 1/n^E
// does, takes draws from a large class that needs them (its captions vary while their meaning does not).
// Throws std::invalid_argument for a negative or non-finite exponent.
std::vector<double> rare_label_weights(const std::vector<std::string>& item_labels, double exponent);

// Random fixed-length windows over a dataset: a window start is drawn uniformly over every valid start of
// every clip at least `window` rows long, so long clips are sampled in proportion to their length.
// Clips shorter than the window but at least `short_window` rows long are not lost: a share of the batches
// equal to their share of the frames is drawn from them alone, as `short_window`-row windows (one length per
// batch). Training only on short windows does not do instead: a convolutional tokenizer trained on 40-row
// windows reconstructs whole clips three times worse.
// A share `clip_start_fraction` of the windows starts at its clip's first row instead: HumanML3D's frame 0
// carries the heading offset between its unsmoothed facing and the smoothed root rotation as a one-row yaw-rate
// spike, which sets the heading of the whole clip, yet uniform starts almost never show it.
// With source weights, a share of the windows equal to each source's weight comes from that source (uniform
// over its starts), and the short batches take the weighted share of the short clips' frames.
class WindowSampler {
 public:
  // short_window 0: clips shorter than the window are skipped.
  WindowSampler(const MotionDataset& dataset, int64_t window, uint64_t seed, int64_t short_window = 0,
                double clip_start_fraction = 0, const SourceWeights& source_weights = {});
  // (batch, window or short_window, 263) normalised float32.
  torch::Tensor sample(int64_t batch);
  int64_t eligible_clips() const { return static_cast<int64_t>(long_.clips.size()); }
  int64_t short_clips() const { return static_cast<int64_t>(short_.clips.size()); }
  // Clips too short for either window, never sampled, and their share of the dataset's frames.
  int64_t skipped_clips() const { return static_cast<int64_t>(dataset_.size()) - eligible_clips() - short_clips(); }
  double skipped_frame_fraction() const { return skipped_frame_fraction_; }
  // The share of batches drawn from the short clips.
  double short_batch_fraction() const { return short_batch_fraction_; }
  // Dataset clip index of each window of the last sample().
  const std::vector<size_t>& last_clips() const { return last_clips_; }
  // The generator state, for checkpoints that resume exactly.
  std::string state() const;
  void set_state(const std::string& state);

 private:
  struct Pool {
    int64_t window = 0;
    int64_t frames = 0;  // of its clips, whole
    std::vector<size_t> clips;
    std::vector<int64_t> cumulative;  // cumulative count of valid starts
    // With source weights: one pool per source, drawn with these probabilities (cumulative).
    std::vector<Pool> by_source;
    std::vector<double> source_cumulative;
  };
  static void add_clip(Pool& pool, size_t clip, int64_t length);
  torch::Tensor draw(const Pool& pool, int64_t batch);

  const MotionDataset& dataset_;
  Pool long_, short_;
  std::vector<size_t> last_clips_;
  double skipped_frame_fraction_ = 0, short_batch_fraction_ = 0, clip_start_fraction_ = 0;
  std::mt19937_64 rng_;
};

}  // namespace moddm
