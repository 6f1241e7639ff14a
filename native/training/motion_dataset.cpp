#include "training/motion_dataset.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>

#include "motion/npy.h"

namespace fs = std::filesystem;

namespace moddm {
namespace {

std::string trim(const std::string& s) {
  size_t b = s.find_first_not_of(" \t\r\n");
  if (b == std::string::npos) return {};
  size_t e = s.find_last_not_of(" \t\r\n");
  return s.substr(b, e - b + 1);
}

double parse_seconds(const std::string& text, const std::string& path, int line) {
  std::string t = trim(text);
  if (t == "nan" || t == "NaN") return 0.0;  // a few HumanML3D caption files write nan for "whole clip"
  try {
    size_t used = 0;
    double v = std::stod(t, &used);
    if (used != t.size() || !std::isfinite(v) || v < 0) throw std::invalid_argument("");
    return v;
  } catch (const std::logic_error&) {
    throw std::runtime_error(path + ":" + std::to_string(line) + ": start/end time '" + t +
                             "' is not a non-negative number of seconds; expected `caption#tokens#start#end`");
  }
}

}  // namespace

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

std::vector<std::string> read_split_ids(const std::string& dir, const std::string& split) {
  std::string path = (fs::path(dir) / (split + ".txt")).string();
  std::ifstream in(path);
  if (!in) throw std::runtime_error("missing split file " + path + "; expected one clip id per line");
  std::vector<std::string> ids;
  std::string line;
  while (std::getline(in, line)) {
    line = trim(line);
    if (!line.empty()) ids.push_back(line);
  }
  if (ids.empty()) throw std::runtime_error("split file " + path + " lists no clips");
  return ids;
}

std::vector<Caption> read_captions(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error("missing caption file " + path);
  std::vector<Caption> captions;
  std::string line;
  int number = 0;
  while (std::getline(in, line)) {
    ++number;
    if (trim(line).empty()) continue;
    std::vector<std::string> parts;
    std::stringstream ss(line);
    std::string part;
    while (std::getline(ss, part, '#')) parts.push_back(part);
    if (parts.size() != 4)
      throw std::runtime_error(path + ":" + std::to_string(number) + ": expected 4 '#'-separated fields "
                               "(caption#tokens#start#end), got " + std::to_string(parts.size()));
    Caption c;
    c.text = trim(parts[0]);
    c.tagged_tokens = trim(parts[1]);
    c.start_s = parse_seconds(parts[2], path, number);
    c.end_s = parse_seconds(parts[3], path, number);
    if (c.text.empty()) throw std::runtime_error(path + ":" + std::to_string(number) + ": empty caption");
    if (!c.whole_clip() && c.end_s <= c.start_s)
      throw std::runtime_error(path + ":" + std::to_string(number) + ": end time must be after start time");
    captions.push_back(std::move(c));
  }
  if (captions.empty()) throw std::runtime_error(path + ": no captions");
  return captions;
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

WindowSampler::WindowSampler(const MotionDataset& dataset, int64_t window, uint64_t seed, int64_t short_window,
                             double clip_start_fraction)
    : dataset_(dataset), clip_start_fraction_(clip_start_fraction), rng_(seed) {
  if (window <= 0) throw std::invalid_argument("window length must be positive");
  if (!(clip_start_fraction >= 0 && clip_start_fraction <= 1))
    throw std::invalid_argument("the share of windows at clip starts must lie in [0, 1]");
  if (short_window < 0 || short_window > window)
    throw std::invalid_argument("the short window must lie between 0 and the window (" + std::to_string(window) +
                                ")");
  long_.window = window;
  short_.window = short_window;
  int64_t skipped_frames = 0;
  for (size_t i = 0; i < dataset.size(); ++i) {
    const int64_t length = dataset.clip(i).length;
    const bool fits = length >= window;
    if (!fits && (short_window == 0 || length < short_window)) {
      skipped_frames += length;
      continue;
    }
    Pool& pool = fits ? long_ : short_;
    pool.frames += length;
    pool.clips.push_back(i);
    pool.cumulative.push_back((pool.cumulative.empty() ? 0 : pool.cumulative.back()) + length - pool.window + 1);
  }
  if (long_.clips.empty())
    throw std::runtime_error("no clip in split '" + dataset.split() + "' is at least " + std::to_string(window) +
                             " frames long; use a shorter --window");
  const double sampled = static_cast<double>(long_.frames + short_.frames);
  skipped_frame_fraction_ = static_cast<double>(skipped_frames) / (sampled + static_cast<double>(skipped_frames));
  short_batch_fraction_ = static_cast<double>(short_.frames) / sampled;
}

torch::Tensor WindowSampler::draw(const Pool& pool, int64_t batch) {
  std::uniform_int_distribution<int64_t> pick(0, pool.cumulative.back() - 1);
  std::vector<torch::Tensor> windows;
  windows.reserve(batch);
  for (int64_t b = 0; b < batch; ++b) {
    int64_t r = pick(rng_);
    size_t k = std::upper_bound(pool.cumulative.begin(), pool.cumulative.end(), r) - pool.cumulative.begin();
    int64_t start = r - (k == 0 ? 0 : pool.cumulative[k - 1]);
    // Drawn only when asked for, so that runs without clip starts keep their random stream.
    if (clip_start_fraction_ > 0 && std::uniform_real_distribution<double>(0.0, 1.0)(rng_) < clip_start_fraction_)
      start = 0;
    windows.push_back(dataset_.clip_tensor(pool.clips[k]).narrow(0, start, pool.window));
  }
  return dataset_.normalise(torch::stack(windows));
}

torch::Tensor WindowSampler::sample(int64_t batch) {
  if (short_.clips.empty()) return draw(long_, batch);
  const bool from_short = std::uniform_real_distribution<double>(0.0, 1.0)(rng_) < short_batch_fraction_;
  return draw(from_short ? short_ : long_, batch);
}

std::string WindowSampler::state() const {
  std::ostringstream out;
  out << rng_;
  return out.str();
}

void WindowSampler::set_state(const std::string& state) {
  std::istringstream in(state);
  in >> rng_;
  if (in.fail()) throw std::runtime_error("corrupt window sampler state in checkpoint");
}

}  // namespace moddm
