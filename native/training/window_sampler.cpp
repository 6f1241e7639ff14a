#include "training/window_sampler.h"

#include <algorithm>
#include <cmath>
#include <sstream>
#include <stdexcept>
#include <tuple>

#include "motion/text_util.h"

namespace moddm {

SourceWeights parse_source_weights(const std::string& text) {
  SourceWeights weights;
  if (trim(text).empty()) return weights;
  const std::string usage = "; expected NAME=WEIGHT[,NAME=WEIGHT...], e.g. bandai=0.6,cmu=0.4";
  std::stringstream ss(text);
  double total = 0;
  for (std::string item; std::getline(ss, item, ',');) {
    item = trim(item);
    const size_t eq = item.find('=');
    if (eq == std::string::npos || eq == 0 || eq + 1 == item.size())
      throw std::invalid_argument("source weight '" + item + "' is not NAME=WEIGHT" + usage);
    const std::string name = trim(item.substr(0, eq)), value = trim(item.substr(eq + 1));
    double w = 0;
    try {
      size_t used = 0;
      w = std::stod(value, &used);
      if (used != value.size()) throw std::invalid_argument("");
    } catch (const std::logic_error&) {
      throw std::invalid_argument("source weight of '" + name + "': '" + value + "' is not a number" + usage);
    }
    if (!std::isfinite(w) || w < 0)
      throw std::invalid_argument("source weight of '" + name + "' is " + value + "; weights must be non-negative");
    if (!weights.emplace(name, w).second)
      throw std::invalid_argument("source '" + name + "' is given two weights" + usage);
    total += w;
  }
  if (!(total > 0)) throw std::invalid_argument("source weights '" + text + "' are all zero; give one a positive weight");
  return weights;
}

std::map<std::string, double> resolve_source_weights(const MotionDataset& dataset, const SourceWeights& weights) {
  const std::vector<std::string> sources = dataset.sources();
  std::string known;
  for (const auto& name : sources) known += (known.empty() ? "" : ", ") + (name.empty() ? "(none)" : name);
  if (sources.size() == 1 && sources[0].empty())
    throw std::invalid_argument("--source-weights: " + dataset.dir() + "/labels.tsv names no source per clip (no "
                                "'dataset' column); prepare the data again with this version of `moddm prepare`");
  for (const auto& [name, w] : weights)
    if (!std::binary_search(sources.begin(), sources.end(), name))
      throw std::invalid_argument("--source-weights: no source '" + name + "' in the " + dataset.split() +
                                  " split of " + dataset.dir() + "; its sources are " + known);
  double total = 0;
  std::map<std::string, double> resolved;
  for (const auto& name : sources) {
    const auto it = weights.find(name);
    if (it == weights.end())
      throw std::invalid_argument("--source-weights gives no weight for source '" + name + "' of " + dataset.dir() +
                                  "; give every source (" + known + ") a weight, 0 to leave one out");
    resolved[name] = it->second;
    total += it->second;
  }
  if (!(total > 0)) throw std::invalid_argument("--source-weights: every source has weight 0");
  for (auto& [name, w] : resolved) w /= total;
  return resolved;
}

std::vector<double> source_item_weights(const std::vector<std::string>& item_sources,
                                        const std::map<std::string, double>& resolved,
                                        const std::vector<double>& item_weights) {
  if (!item_weights.empty() && item_weights.size() != item_sources.size())
    throw std::invalid_argument("source_item_weights: " + std::to_string(item_weights.size()) + " item weights for " +
                                std::to_string(item_sources.size()) + " items");
  auto item_weight = [&](size_t i) { return item_weights.empty() ? 1.0 : item_weights[i]; };
  std::map<std::string, double> total;
  for (size_t i = 0; i < item_sources.size(); ++i) total[item_sources[i]] += item_weight(i);
  for (const auto& [name, w] : resolved)
    if (w > 0 && !(total[name] > 0))
      throw std::runtime_error("--source-weights gives source '" + name + "' a positive weight but it has nothing "
                               "to sample (no clip or caption long enough)");
  std::vector<double> weights;
  weights.reserve(item_sources.size());
  for (size_t i = 0; i < item_sources.size(); ++i) {
    const auto it = resolved.find(item_sources[i]);
    weights.push_back(it == resolved.end() ? 0.0 : it->second * item_weight(i) / total[item_sources[i]]);
  }
  return weights;
}

std::vector<double> rare_label_weights(const std::vector<std::string>& item_labels, double exponent) {
  if (!(exponent >= 0 && std::isfinite(exponent)))
    throw std::invalid_argument("the rare-label exponent must be finite and >= 0, got " + std::to_string(exponent));
  std::map<std::string, int64_t> count;
  for (const std::string& label : item_labels)
    if (!label.empty()) ++count[label];
  std::vector<double> weights(item_labels.size(), 1.0);
  if (count.empty() || exponent == 0) return weights;
  std::vector<int64_t> shared;  // per labelled item: how many items share its label
  for (const std::string& label : item_labels)
    if (!label.empty()) shared.push_back(count[label]);
  std::nth_element(shared.begin(), shared.begin() + ptrdiff_t(shared.size() / 2), shared.end());
  const double median = double(shared[shared.size() / 2]);
  for (size_t i = 0; i < item_labels.size(); ++i)
    if (!item_labels[i].empty())
      weights[i] = std::pow(std::max(1.0, median / double(count[item_labels[i]])), exponent);
  return weights;
}

void WindowSampler::add_clip(Pool& pool, size_t clip, int64_t length) {
  pool.frames += length;
  pool.clips.push_back(clip);
  pool.cumulative.push_back((pool.cumulative.empty() ? 0 : pool.cumulative.back()) + length - pool.window + 1);
}

WindowSampler::WindowSampler(const MotionDataset& dataset, int64_t window, uint64_t seed, int64_t short_window,
                             double clip_start_fraction, const SourceWeights& source_weights)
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
    add_clip(fits ? long_ : short_, i, length);
  }
  if (long_.clips.empty())
    throw std::runtime_error("no clip in split '" + dataset.split() + "' is at least " + std::to_string(window) +
                             " frames long; use a shorter --window");
  const double sampled = static_cast<double>(long_.frames + short_.frames);
  skipped_frame_fraction_ = static_cast<double>(skipped_frames) / (sampled + static_cast<double>(skipped_frames));
  short_batch_fraction_ = static_cast<double>(short_.frames) / sampled;
  if (source_weights.empty()) return;

  // Per source, its clips of each pool; a source's share w splits over its pools as its frames do.
  const std::map<std::string, double> weights = resolve_source_weights(dataset, source_weights);
  std::map<std::string, std::pair<Pool, Pool>> pools;  // long, short
  for (const auto& [name, w] : weights) {
    pools[name].first.window = window;
    pools[name].second.window = short_window;
  }
  for (size_t k = 0; k < long_.clips.size(); ++k)
    add_clip(pools[dataset.clip(long_.clips[k]).source].first, long_.clips[k], dataset.clip(long_.clips[k]).length);
  for (size_t k = 0; k < short_.clips.size(); ++k)
    add_clip(pools[dataset.clip(short_.clips[k]).source].second, short_.clips[k],
             dataset.clip(short_.clips[k]).length);
  double long_mass = 0, short_mass = 0;
  for (const auto& [name, w] : weights) {
    auto& [source_long, source_short] = pools[name];
    const double frames = static_cast<double>(source_long.frames + source_short.frames);
    if (w == 0) continue;
    if (frames == 0)
      throw std::runtime_error("--source-weights gives source '" + name + "' weight " + std::to_string(w) +
                               " but none of its clips in split '" + dataset.split() + "' is long enough to sample");
    for (auto [pool, part, mass] : {std::tuple{&long_, &source_long, &long_mass}, std::tuple{&short_, &source_short, &short_mass}}) {
      if (part->clips.empty()) continue;
      *mass += w * static_cast<double>(part->frames) / frames;
      pool->by_source.push_back(std::move(*part));
      pool->source_cumulative.push_back(*mass);
    }
  }
  if (long_mass == 0)
    throw std::runtime_error("--source-weights: no source with a positive weight has a clip of at least " +
                             std::to_string(window) + " frames; use a shorter --window");
  for (Pool* pool : {&long_, &short_})
    for (auto& c : pool->source_cumulative) c /= pool->source_cumulative.back();
  short_batch_fraction_ = short_mass;
}

torch::Tensor WindowSampler::draw(const Pool& pool, int64_t batch) {
  std::vector<torch::Tensor> windows;
  windows.reserve(batch);
  last_clips_.clear();
  for (int64_t b = 0; b < batch; ++b) {
    const Pool* from = &pool;
    if (!pool.by_source.empty()) {
      const double u = std::uniform_real_distribution<double>(0.0, 1.0)(rng_);
      const size_t s = std::min<size_t>(
          std::upper_bound(pool.source_cumulative.begin(), pool.source_cumulative.end(), u) -
              pool.source_cumulative.begin(),
          pool.by_source.size() - 1);
      from = &pool.by_source[s];
    }
    int64_t r = std::uniform_int_distribution<int64_t>(0, from->cumulative.back() - 1)(rng_);
    size_t k = std::upper_bound(from->cumulative.begin(), from->cumulative.end(), r) - from->cumulative.begin();
    int64_t start = r - (k == 0 ? 0 : from->cumulative[k - 1]);
    // Drawn only when asked for, so that runs without clip starts keep their random stream.
    if (clip_start_fraction_ > 0 && std::uniform_real_distribution<double>(0.0, 1.0)(rng_) < clip_start_fraction_)
      start = 0;
    windows.push_back(dataset_.clip_tensor(from->clips[k]).narrow(0, start, from->window));
    last_clips_.push_back(from->clips[k]);
  }
  return dataset_.normalise(torch::stack(windows));
}

torch::Tensor WindowSampler::sample(int64_t batch) {
  if (short_.clips.empty() || short_batch_fraction_ == 0) return draw(long_, batch);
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
