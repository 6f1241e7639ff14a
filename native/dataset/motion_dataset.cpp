#include "dataset/motion_dataset.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <set>
#include <stdexcept>

#include "motion/feature_codec.h"
#include "motion/npy.h"

namespace fs = std::filesystem;

namespace moddm {

torch::Tensor read_feature_stats(const std::string& path, bool positive) {
  if (!fs::exists(path))
    throw std::runtime_error("missing " + path + "; the dataset directory must hold Mean.npy and Std.npy "
                             "(run `moddm prepare` to create them)");
  NpyArray a = read_npy(path);
  if (a.shape.size() != 1 || a.shape[0] != kFeatureDim)
    throw std::runtime_error(path + ": expected shape (" + std::to_string(kFeatureDim) + ",), got " +
                             std::to_string(a.shape.size()) + " dimensions of size " +
                             (a.shape.empty() ? std::string("?") : std::to_string(a.shape[0])));
  torch::Tensor t = torch::empty({kFeatureDim}, torch::kFloat32);
  float* p = t.data_ptr<float>();
  for (int i = 0; i < kFeatureDim; ++i) {
    double v = a.data[i];
    if (!std::isfinite(v)) throw std::runtime_error(path + ": value " + std::to_string(i) + " is not finite");
    if (positive && v <= 0)
      throw std::runtime_error(path + ": std of feature " + std::to_string(i) + " is " + std::to_string(v) +
                               "; every std must be positive");
    p[i] = static_cast<float>(v);
  }
  return t;
}

Joints read_clip_joints(const std::string& dir, const std::string& id) {
  const std::string path = (fs::path(dir) / "new_joints" / (id + ".npy")).string();
  if (!fs::exists(path)) throw std::runtime_error("clip '" + id + "' has no joint file " + path);
  try {
    return joints_from_npy(read_npy(path));
  } catch (const std::invalid_argument& e) {
    throw std::runtime_error(path + ": " + e.what());
  }
}

std::vector<std::string> MotionDataset::sources() const {
  std::set<std::string> names;
  for (const auto& clip : clips_) names.insert(clip.source);
  return {names.begin(), names.end()};
}

void MotionDataset::set_normalisation(const torch::Tensor& mean, const torch::Tensor& std) {
  if (mean.numel() != kFeatureDim || std.numel() != kFeatureDim)
    throw std::invalid_argument("normalisation must have " + std::to_string(kFeatureDim) + " values");
  mean_ = mean.to(torch::kFloat32).reshape({kFeatureDim}).clone();
  std_ = std.to(torch::kFloat32).reshape({kFeatureDim}).clone();
}

MotionDataset MotionDataset::load(const std::string& dir, const std::string& split,
                                  const MotionDatasetOptions& options) {
  if (!fs::is_directory(dir))
    throw std::runtime_error("dataset directory " + dir + " does not exist; run `moddm prepare` first");
  MotionDataset ds;
  ds.dir_ = dir;
  ds.split_ = split;
  ds.mean_ = read_feature_stats((fs::path(dir) / "Mean.npy").string(), false);
  ds.std_ = read_feature_stats((fs::path(dir) / "Std.npy").string(), true);

  std::vector<std::string> ids = read_split_ids(dir, split);
  const std::map<std::string, std::string> clip_sources = read_clip_sources(dir);
  std::vector<std::vector<float>> rows;
  int64_t total = 0;
  for (const std::string& id : ids) {
    std::string path = (fs::path(dir) / "new_joint_vecs" / (id + ".npy")).string();
    if (!fs::exists(path))
      throw std::runtime_error("clip '" + id + "' listed in " + split + ".txt has no feature file " + path);
    NpyArray a = read_npy(path);
    if (a.shape.size() != 2 || a.shape[1] != kFeatureDim)
      throw std::runtime_error(path + ": expected shape (frames, " + std::to_string(kFeatureDim) + ")");
    if (a.shape[0] < options.min_frames) {
      ++ds.skipped_;
      continue;
    }
    for (size_t k = 0; k < a.data.size(); ++k)
      if (!std::isfinite(a.data[k]))
        throw std::runtime_error(path + ": non-finite value at row " + std::to_string(k / kFeatureDim) +
                                 ", column " + std::to_string(k % kFeatureDim) + "; re-run `moddm prepare`");
    MotionClip clip;
    clip.id = id;
    clip.offset = total;
    clip.length = a.shape[0];
    if (const auto it = clip_sources.find(id); it != clip_sources.end()) clip.source = it->second;
    if (options.captions) clip.captions = read_captions((fs::path(dir) / "texts" / (id + ".txt")).string());
    total += clip.length;
    rows.emplace_back(a.data.begin(), a.data.end());
    ds.clips_.push_back(std::move(clip));
  }
  if (ds.clips_.empty())
    throw std::runtime_error("split '" + split + "' of " + dir + " has no clip of at least " +
                             std::to_string(options.min_frames) + " frames");
  ds.frames_ = torch::empty({total, kFeatureDim}, torch::kFloat32);
  float* out = ds.frames_.data_ptr<float>();
  for (const auto& r : rows) {
    std::copy(r.begin(), r.end(), out);
    out += r.size();
  }
  return ds;
}

torch::Tensor MotionDataset::clip_tensor(size_t i) const {
  const MotionClip& c = clips_.at(i);
  return frames_.narrow(0, c.offset, c.length);
}

Features MotionDataset::clip_features(size_t i) const {
  torch::Tensor t = clip_tensor(i).to(torch::kFloat64).contiguous();
  return Eigen::Map<const Features>(t.data_ptr<double>(), t.size(0), kFeatureDim);
}

}  // namespace moddm
