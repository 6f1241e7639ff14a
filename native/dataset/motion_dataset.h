// A split of a prepared motion dataset in HumanML3D layout (written by `moddm prepare`), in memory:
//   DIR/new_joint_vecs/<id>.npy (frames x 263), DIR/texts/<id>.txt, DIR/Mean.npy, DIR/Std.npy, DIR/<split>.txt,
//   and DIR/labels.tsv's source of each clip. Training, evaluation and the Python module read data sets so.
// Features are kept raw (unnormalised) in one float32 tensor; normalisation happens per batch.
#pragma once
#include <torch/torch.h>

#include <cstdint>
#include <string>
#include <vector>

#include "dataset/dataset_files.h"
#include "motion/skeleton.h"

namespace moddm {

struct MotionClip {
  std::string id;
  int64_t offset = 0;  // first row in MotionDataset::frames()
  int64_t length = 0;  // feature rows
  std::vector<Caption> captions;
  // The source it was prepared from: labels.tsv's `dataset` column (empty when the set has no labels.tsv or
  // predates that column).
  std::string source;
};

struct MotionDatasetOptions {
  bool captions = true;     // read texts/<id>.txt (missing file is an error when true)
  int64_t min_frames = 1;   // clips shorter than this are skipped (counted in skipped())
};

class MotionDataset {
 public:
  // Throws std::runtime_error naming the file and the problem: missing files, wrong shapes, NaN/Inf,
  // an empty split, zero std.
  static MotionDataset load(const std::string& dir, const std::string& split,
                            const MotionDatasetOptions& options = {});

  const std::string& dir() const { return dir_; }
  const std::string& split() const { return split_; }
  size_t size() const { return clips_.size(); }
  const MotionClip& clip(size_t i) const { return clips_.at(i); }
  const std::vector<MotionClip>& clips() const { return clips_; }
  int64_t total_frames() const { return frames_.size(0); }
  size_t skipped() const { return skipped_; }
  // The distinct clip sources of this split, sorted (an empty name for clips without one).
  std::vector<std::string> sources() const;

  // All clips' raw features, concatenated: (total_frames, 263) float32.
  const torch::Tensor& frames() const { return frames_; }
  // Raw features of one clip: a (length, 263) view, and as an Eigen matrix.
  torch::Tensor clip_tensor(size_t i) const;
  Features clip_features(size_t i) const;
  // Mean.npy and Std.npy: (263,) float32.
  const torch::Tensor& mean() const { return mean_; }
  const torch::Tensor& std() const { return std_; }
  torch::Tensor normalise(const torch::Tensor& raw) const { return (raw - mean_) / std_; }
  // Replaces Mean/Std (e.g. by a fine-tuned model's own), for normalise() and its users.
  void set_normalisation(const torch::Tensor& mean, const torch::Tensor& std);

 private:
  std::string dir_, split_;
  std::vector<MotionClip> clips_;
  torch::Tensor frames_, mean_, std_;
  size_t skipped_ = 0;
};

// Reads a (263,) Mean.npy or Std.npy, checking shape and finiteness (and positivity for std).
torch::Tensor read_feature_stats(const std::string& path, bool positive);

// DIR/new_joints/<id>.npy: the joint positions clip <id> was encoded from, one frame more than its feature rows.
// Throws std::runtime_error naming the file when it is missing or not finite (T, 22, 3) joints.
Joints read_clip_joints(const std::string& dir, const std::string& id);

}  // namespace moddm
