#include "eval/evaluator.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <numeric>
#include <random>
#include <set>
#include <sstream>
#include <stdexcept>

#include "eval/metrics.h"
#include "models/model_file.h"
#include "models/torch_runtime.h"
#include "dataset/motion_dataset.h"

namespace fs = std::filesystem;

namespace moddm {
namespace {

constexpr int kMinVocabularyCount = 2;  // rarer words map to <unk>, so that <unk> gets trained
constexpr int64_t kLossWindow = 50;

std::vector<int64_t> caption_ids(const Vocabulary& vocabulary, const std::string& caption, int64_t max_words) {
  std::vector<int64_t> ids = vocabulary.encode(caption, nullptr).ids;
  if (static_cast<int64_t>(ids.size()) > max_words) ids.resize(max_words);
  if (ids.empty()) ids.push_back(Vocabulary::kUnknownId);  // an empty caption still needs one GRU step
  return ids;
}

std::pair<torch::Tensor, torch::Tensor> collate_words(const std::vector<std::vector<int64_t>>& captions) {
  int64_t width = 0;
  for (const auto& c : captions) width = std::max<int64_t>(width, c.size());
  torch::Tensor words = torch::full({static_cast<int64_t>(captions.size()), width}, Vocabulary::kPadId, torch::kInt64);
  torch::Tensor lengths = torch::empty({static_cast<int64_t>(captions.size())}, torch::kInt64);
  auto w = words.accessor<int64_t, 2>();
  for (size_t i = 0; i < captions.size(); ++i) {
    for (size_t j = 0; j < captions[i].size(); ++j) w[i][j] = captions[i][j];
    lengths[i] = static_cast<int64_t>(captions[i].size());
  }
  return {words, lengths};
}

// Normalised (L, 263) clips, L multiples of 4, zero-padded into (B, Lmax, 263).
std::pair<torch::Tensor, torch::Tensor> collate_motions(const std::vector<torch::Tensor>& clips) {
  int64_t longest = 0;
  for (const auto& c : clips) longest = std::max(longest, c.size(0));
  torch::Tensor x = torch::zeros({static_cast<int64_t>(clips.size()), longest, kFeatureDim});
  torch::Tensor lengths = torch::empty({static_cast<int64_t>(clips.size())}, torch::kInt64);
  for (size_t i = 0; i < clips.size(); ++i) {
    x[i].narrow(0, 0, clips[i].size(0)).copy_(clips[i]);
    lengths[i] = clips[i].size(0);
  }
  return {x, lengths};
}

// Final hidden states of both directions of a packed bi-GRU: (B, 2H).
torch::Tensor bigru_summary(torch::nn::GRU& gru, const torch::Tensor& x, const torch::Tensor& lengths) {
  auto packed = torch::nn::utils::rnn::pack_padded_sequence(x, lengths, /*batch_first=*/true,
                                                            /*enforce_sorted=*/false);
  auto [out, h] = gru->forward_with_packed_input(packed);
  (void)out;
  return torch::cat({h[0], h[1]}, 1);
}

}  // namespace

// ---------------------------------------------------------------------------------------------------- config

void EvaluatorConfig::validate() const {
  auto positive = [](int64_t v, const char* name) {
    if (v <= 0) throw std::runtime_error(std::string("evaluator config: ") + name + " must be positive");
  };
  positive(word_dim, "word_dim");
  positive(text_hidden, "text_hidden");
  positive(motion_width, "motion_width");
  positive(motion_hidden, "motion_hidden");
  positive(embed_dim, "embed_dim");
  positive(max_words, "max_words");
  if (max_frames < kFramesPerToken || max_frames % kFramesPerToken != 0)
    throw std::runtime_error("evaluator config: max_frames must be a positive multiple of 4");
  if (!(temperature > 0)) throw std::runtime_error("evaluator config: temperature must be positive");
  if (actions.empty() || styles.empty())
    throw std::runtime_error("evaluator config: needs at least one action and one style label");
}

nlohmann::json EvaluatorConfig::to_json() const {
  return {{"word_dim", word_dim},       {"text_hidden", text_hidden}, {"motion_width", motion_width},
          {"motion_hidden", motion_hidden}, {"embed_dim", embed_dim}, {"temperature", temperature},
          {"max_words", max_words},     {"max_frames", max_frames},   {"vocabulary", vocabulary.to_json()},
          {"actions", actions},         {"styles", styles}};
}

EvaluatorConfig EvaluatorConfig::from_json(const nlohmann::json& j) {
  EvaluatorConfig c;
  try {
    c.word_dim = j.at("word_dim");
    c.text_hidden = j.at("text_hidden");
    c.motion_width = j.at("motion_width");
    c.motion_hidden = j.at("motion_hidden");
    c.embed_dim = j.at("embed_dim");
    c.temperature = j.at("temperature");
    c.max_words = j.at("max_words");
    c.max_frames = j.at("max_frames");
    c.vocabulary = Vocabulary::from_json(j.at("vocabulary"));
    c.actions = j.at("actions").get<std::vector<std::string>>();
    c.styles = j.at("styles").get<std::vector<std::string>>();
  } catch (const nlohmann::json::exception& e) {
    throw std::runtime_error(std::string("evaluator config is missing a field or has a wrong type: ") + e.what());
  }
  c.validate();
  return c;
}

// ---------------------------------------------------------------------------------------------------- networks

EvaluatorTextEncoderImpl::EvaluatorTextEncoderImpl(const EvaluatorConfig& c) {
  embedding_ = register_module(
      "embedding", torch::nn::Embedding(torch::nn::EmbeddingOptions(c.vocabulary.size(), c.word_dim)
                                                                    .padding_idx(Vocabulary::kPadId)));
  gru_ = register_module("gru", torch::nn::GRU(torch::nn::GRUOptions(c.word_dim, c.text_hidden)
                                                   .batch_first(true).bidirectional(true)));
  head_ = register_module("head", torch::nn::Sequential(torch::nn::Linear(2 * c.text_hidden, 2 * c.text_hidden),
                                                        torch::nn::LeakyReLU(torch::nn::LeakyReLUOptions().negative_slope(0.2)),
                                                        torch::nn::Linear(2 * c.text_hidden, c.embed_dim)));
}

torch::Tensor EvaluatorTextEncoderImpl::forward(const torch::Tensor& words, const torch::Tensor& lengths) {
  torch::Tensor summary = bigru_summary(gru_, embedding_(words), lengths);
  return torch::nn::functional::normalize(head_->forward(summary), torch::nn::functional::NormalizeFuncOptions().dim(1));
}

EvaluatorMotionEncoderImpl::EvaluatorMotionEncoderImpl(const EvaluatorConfig& c) {
  auto act = [] { return torch::nn::LeakyReLU(torch::nn::LeakyReLUOptions().negative_slope(0.2)); };
  // Two stride-2 convolutions (k4, pad 1) turn every 4 frames into one GRU step, as Guo's MovementConvEncoder.
  conv1_ = register_module("conv1", torch::nn::Conv1d(torch::nn::Conv1dOptions(kFeatureDim, c.motion_width, 4)
                                                          .stride(2).padding(1)));
  conv2_ = register_module("conv2", torch::nn::Conv1d(torch::nn::Conv1dOptions(c.motion_width, c.motion_width, 4)
                                                          .stride(2).padding(1)));
  gru_ = register_module("gru", torch::nn::GRU(torch::nn::GRUOptions(c.motion_width, c.motion_hidden)
                                                   .batch_first(true).bidirectional(true)));
  head_ = register_module("head", torch::nn::Sequential(torch::nn::Linear(2 * c.motion_hidden, 2 * c.motion_hidden),
                                                        act(), torch::nn::Linear(2 * c.motion_hidden, c.embed_dim)));
  action_ = register_module("action", torch::nn::Linear(2 * c.motion_hidden, static_cast<int64_t>(c.actions.size())));
  style_ = register_module("style", torch::nn::Linear(2 * c.motion_hidden, static_cast<int64_t>(c.styles.size())));
}

EvaluatorMotionEncoderImpl::Output EvaluatorMotionEncoderImpl::forward(const torch::Tensor& x,
                                                                       const torch::Tensor& lengths) {
  namespace F = torch::nn::functional;
  auto act = [](const torch::Tensor& t) { return F::leaky_relu(t, F::LeakyReLUFuncOptions().negative_slope(0.2)); };
  // Zeroing the first convolution's outputs past each clip's end makes a padded clip encode exactly as alone.
  torch::Tensor h = act(conv1_(x.transpose(1, 2)));  // (B, C, T/2)
  torch::Tensor half = lengths.div(2, "floor");
  torch::Tensor keep = torch::arange(h.size(2), torch::kInt64).unsqueeze(0) < half.unsqueeze(1);
  h = act(conv2_(h * keep.unsqueeze(1).to(h.dtype()))).transpose(1, 2);  // (B, T/4, C)
  torch::Tensor steps = torch::clamp(lengths.div(kFramesPerToken, "floor"), 1, h.size(1));
  torch::Tensor summary = bigru_summary(gru_, h, steps);
  Output o;
  o.embedding = torch::nn::functional::normalize(head_->forward(summary),
                                                 torch::nn::functional::NormalizeFuncOptions().dim(1));
  o.action_logits = action_(summary);
  o.style_logits = style_(summary);
  return o;
}

EvaluatorNetImpl::EvaluatorNetImpl(const EvaluatorConfig& c) {
  text = register_module("text", EvaluatorTextEncoder(c));
  motion = register_module("motion", EvaluatorMotionEncoder(c));
}

// ---------------------------------------------------------------------------------------------------- data

torch::Tensor evaluator_std(const torch::Tensor& dataset_std) {
  torch::Tensor s = dataset_std.clone();
  s.narrow(0, 0, 4).div_(5.0);
  s.narrow(0, FeatureLayout::kFootContact, 4).div_(5.0);
  return s;
}


std::pair<int64_t, int64_t> caption_rows(const MotionClip& clip, const Caption& caption) {
  if (caption.whole_clip()) return {0, clip.length};
  int64_t b = std::clamp<int64_t>(std::llround(caption.start_s * kFps), 0, clip.length);
  int64_t e = std::clamp<int64_t>(std::llround(caption.end_s * kFps), b, clip.length);
  if (e - b < kFramesPerToken) return {0, clip.length};
  return {b, e};
}


namespace {

const ClipLabels& labels_of(const std::unordered_map<std::string, ClipLabels>& labels, const std::string& id,
                            const std::string& dir) {
  const ClipLabels* l = find_clip_labels(labels, id);
  if (!l) throw std::runtime_error("clip " + id + " has no row in " + (fs::path(dir) / "labels.tsv").string());
  return *l;
}


struct Sample {
  size_t clip;
  size_t caption;
};

struct EvalBatch {
  torch::Tensor motion, motion_lengths, words, word_lengths, action, style, same_caption;
};

class TrainingData {
 public:
  TrainingData(const MotionDataset& data, const std::unordered_map<std::string, ClipLabels>& labels,
               const EvaluatorConfig& config, const torch::Tensor& mean, const torch::Tensor& std)
      : data_(data), config_(config), mean_(mean), std_(std) {
    for (size_t i = 0; i < data.size(); ++i) {
      const MotionClip& c = data.clip(i);
      if (c.length < kFramesPerToken) continue;
      const ClipLabels& l = labels_of(labels, c.id, data.dir());
      action_.push_back(index_of(config.actions, l.action));
      style_.push_back(index_of(config.styles, l.style));
      for (size_t k = 0; k < c.captions.size(); ++k) samples_.push_back({i, k});
      eligible_clips_.push_back(i);
    }
    if (samples_.empty())
      throw std::runtime_error("split '" + data.split() + "' of " + data.dir() +
                               " has no captioned clip of at least 4 rows");
  }

  size_t size() const { return samples_.size(); }
  const Sample& sample(size_t i) const { return samples_[i]; }

  // `random` crops long clips to a random max_frames window and the length to a random multiple-of-4 window;
  // otherwise the first max_frames rows, cropped to a multiple of 4.
  EvalBatch batch(const std::vector<size_t>& which, std::mt19937_64* random) const {
    std::vector<torch::Tensor> clips;
    std::vector<std::vector<int64_t>> captions;
    std::vector<std::string> texts;
    torch::Tensor action = torch::empty({static_cast<int64_t>(which.size())}, torch::kInt64);
    torch::Tensor style = torch::empty_like(action);
    for (size_t b = 0; b < which.size(); ++b) {
      const Sample& s = samples_[which[b]];
      const MotionClip& clip = data_.clip(s.clip);
      const Caption& caption = clip.captions[s.caption];
      auto [begin, end] = caption_rows(clip, caption);
      int64_t length = std::min(end - begin, config_.max_frames);
      length -= length % kFramesPerToken;
      int64_t start = begin;
      if (random) {
        std::uniform_int_distribution<int64_t> pick(begin, end - length);
        start = pick(*random);
      }
      clips.push_back(((data_.frames().narrow(0, clip.offset + start, length) - mean_) / std_));
      captions.push_back(caption_ids(config_.vocabulary, caption.text, config_.max_words));
      texts.push_back(caption.text);
      size_t label = label_slot(s.clip);
      action[b] = action_[label];
      style[b] = style_[label];
    }
    EvalBatch out;
    std::tie(out.motion, out.motion_lengths) = collate_motions(clips);
    std::tie(out.words, out.word_lengths) = collate_words(captions);
    out.action = action;
    out.style = style;
    int64_t n = static_cast<int64_t>(texts.size());
    out.same_caption = torch::zeros({n, n}, torch::kBool);
    for (int64_t i = 0; i < n; ++i)
      for (int64_t j = 0; j < n; ++j)
        if (i != j && texts[i] == texts[j]) out.same_caption[i][j] = true;
    return out;
  }

 private:
  static int64_t index_of(const std::vector<std::string>& names, const std::string& name) {
    auto it = std::lower_bound(names.begin(), names.end(), name);
    return (it != names.end() && *it == name) ? it - names.begin() : -100;  // -100: ignored by cross-entropy
  }
  size_t label_slot(size_t clip) const {
    return std::lower_bound(eligible_clips_.begin(), eligible_clips_.end(), clip) - eligible_clips_.begin();
  }

  const MotionDataset& data_;
  const EvaluatorConfig& config_;
  torch::Tensor mean_, std_;
  std::vector<Sample> samples_;
  std::vector<size_t> eligible_clips_;  // eligible clips, ascending
  std::vector<int64_t> action_, style_;
};

struct Losses {
  torch::Tensor total, contrastive, action, style;
};

Losses evaluator_losses(EvaluatorNet& net, const EvalBatch& b, const EvaluatorTrainOptions& o) {
  namespace F = torch::nn::functional;
  torch::Tensor t = net->text(b.words, b.word_lengths);
  auto m = net->motion(b.motion, b.motion_lengths);
  // Identical captions of different clips are not negatives of each other (template captions repeat).
  torch::Tensor logits = torch::matmul(t, m.embedding.t()) / o.config.temperature;
  logits = logits.masked_fill(b.same_caption, -1e4);
  torch::Tensor target = torch::arange(t.size(0), torch::kInt64);
  Losses l;
  l.contrastive = 0.5 * (F::cross_entropy(logits, target) + F::cross_entropy(logits.t(), target));
  l.action = F::cross_entropy(m.action_logits, b.action, F::CrossEntropyFuncOptions().ignore_index(-100));
  l.style = F::cross_entropy(m.style_logits, b.style, F::CrossEntropyFuncOptions().ignore_index(-100));
  l.total = l.contrastive + o.classifier_weight * (l.action + l.style);
  return l;
}

struct ValidationFigures {
  double top1 = 0, top3 = 0, action = 0, style = 0;
};

ValidationFigures validate(EvaluatorNet& net, const TrainingData& val, uint64_t seed) {
  torch::NoGradGuard no_grad;
  net->eval();
  // One caption per clip in a seeded order; pools of 32 (fewer when the split is small).
  std::mt19937_64 rng(seed);
  std::vector<size_t> pick;
  std::set<size_t> seen;
  for (size_t i = 0; i < val.size(); ++i)
    if (seen.insert(val.sample(i).clip).second) pick.push_back(i);
  std::shuffle(pick.begin(), pick.end(), rng);
  int64_t right_action = 0, right_style = 0, labelled_action = 0, labelled_style = 0;
  std::vector<float> t_flat, m_flat;
  int64_t dim = 0;
  for (size_t start = 0; start < pick.size(); start += 128) {
    std::vector<size_t> which(pick.begin() + start, pick.begin() + std::min(pick.size(), start + 128));
    EvalBatch b = val.batch(which, nullptr);
    torch::Tensor t = net->text(b.words, b.word_lengths).contiguous();
    auto m = net->motion(b.motion, b.motion_lengths);
    dim = t.size(1);
    t_flat.insert(t_flat.end(), t.data_ptr<float>(), t.data_ptr<float>() + t.numel());
    torch::Tensor me = m.embedding.contiguous();
    m_flat.insert(m_flat.end(), me.data_ptr<float>(), me.data_ptr<float>() + me.numel());
    torch::Tensor a_ok = b.action >= 0, s_ok = b.style >= 0;
    right_action += (m.action_logits.argmax(1).eq(b.action) & a_ok).sum().item<int64_t>();
    right_style += (m.style_logits.argmax(1).eq(b.style) & s_ok).sum().item<int64_t>();
    labelled_action += a_ok.sum().item<int64_t>();
    labelled_style += s_ok.sum().item<int64_t>();
  }
  net->train();
  int64_t n = static_cast<int64_t>(pick.size());
  Eigen::MatrixXd t = Eigen::Map<Eigen::Matrix<float, -1, -1, Eigen::RowMajor>>(t_flat.data(), n, dim).cast<double>();
  Eigen::MatrixXd m = Eigen::Map<Eigen::Matrix<float, -1, -1, Eigen::RowMajor>>(m_flat.data(), n, dim).cast<double>();
  ValidationFigures f;
  if (n >= 2) {
    int pool = static_cast<int>(std::min<int64_t>(32, n));
    auto r = metrics::r_precision_in_order(t, m, pool, std::min(3, pool));
    f.top1 = r[0];
    f.top3 = r.back();
  }
  f.action = labelled_action ? static_cast<double>(right_action) / labelled_action : 0.0;
  f.style = labelled_style ? static_cast<double>(right_style) / labelled_style : 0.0;
  return f;
}

std::vector<std::string> sorted_labels(const MotionDataset& data, const std::unordered_map<std::string, ClipLabels>& labels,
                                       bool action) {
  std::set<std::string> names;
  for (const MotionClip& c : data.clips()) {
    const ClipLabels& l = labels_of(labels, c.id, data.dir());
    names.insert(action ? l.action : l.style);
  }
  return {names.begin(), names.end()};
}

Vocabulary training_vocabulary(const MotionDataset& data) {
  std::vector<std::string> captions;
  for (const MotionClip& c : data.clips())
    for (const Caption& cap : c.captions) captions.push_back(cap.text);
  return Vocabulary::build(captions, kMinVocabularyCount);
}

}  // namespace

nlohmann::json EvaluatorTrainSummary::to_json() const {
  return {{"iterations", iterations},
          {"first_loss", first_loss},
          {"final_loss", final_loss},
          {"val_r_precision_top1", val_r_precision_top1},
          {"val_r_precision_top3", val_r_precision_top3},
          {"val_action_accuracy", val_action_accuracy},
          {"val_style_accuracy", val_style_accuracy},
          {"seconds", seconds}};
}

EvaluatorTrainSummary train_evaluator(const EvaluatorTrainOptions& options, const ProgressFn& progress) {
  if (options.iterations < 1) throw std::invalid_argument("--iterations must be at least 1");
  if (options.batch < 2) throw std::invalid_argument("the evaluator's contrastive loss needs a batch of at least 2");
  if (options.out_dir.empty()) throw std::invalid_argument("an output directory (--out) is required");
  auto started = std::chrono::steady_clock::now();
  configure_torch_threads(options.threads);
  torch::manual_seed(options.seed);
  std::mt19937_64 rng(options.seed);

  MotionDataset train = MotionDataset::load(options.data_dir, "train");
  MotionDataset val = MotionDataset::load(options.data_dir, "val");
  auto labels = read_clip_labels(options.data_dir);

  EvaluatorConfig config = options.config;
  config.vocabulary = training_vocabulary(train);
  config.actions = sorted_labels(train, labels, true);
  config.styles = sorted_labels(train, labels, false);
  config.validate();

  torch::Tensor mean = train.mean(), std = evaluator_std(train.std());
  TrainingData train_data(train, labels, config, mean, std);
  TrainingData val_data(val, labels, config, mean, std);

  EvaluatorTrainOptions o = options;
  o.config = config;
  EvaluatorNet net(config);
  net->train();
  torch::optim::AdamW optimiser(net->parameters(), torch::optim::AdamWOptions(options.learning_rate).weight_decay(1e-4));

  const int64_t batch = std::min<int64_t>(options.batch, static_cast<int64_t>(train_data.size()));
  std::vector<size_t> order(train_data.size());
  std::iota(order.begin(), order.end(), 0);
  size_t cursor = order.size();
  std::vector<double> losses;
  EvaluatorTrainSummary summary;
  for (int64_t it = 0; it < options.iterations; ++it) {
    // Epoch order over (clip, caption) samples; one clip at most once per batch, so a batch has no two
    // positives of the same motion.
    std::vector<size_t> which;
    std::set<size_t> clips_in_batch;
    while (static_cast<int64_t>(which.size()) < batch) {
      if (cursor >= order.size()) {
        std::shuffle(order.begin(), order.end(), rng);
        cursor = 0;
      }
      size_t s = order[cursor++];
      if (clips_in_batch.insert(train_data.sample(s).clip).second) which.push_back(s);
      if (clips_in_batch.size() >= train.size()) break;
    }
    EvalBatch b = train_data.batch(which, &rng);
    // Cosine decay to 10 % of the learning rate.
    double lr = options.learning_rate * (0.1 + 0.9 * 0.5 * (1 + std::cos(M_PI * it / options.iterations)));
    for (auto& g : optimiser.param_groups()) static_cast<torch::optim::AdamWOptions&>(g.options()).lr(lr);
    Losses l = evaluator_losses(net, b, o);
    optimiser.zero_grad();
    l.total.backward();
    torch::nn::utils::clip_grad_norm_(net->parameters(), 1.0);
    optimiser.step();
    double value = l.total.item<double>();
    if (!std::isfinite(value)) throw std::runtime_error("evaluator training diverged (loss is not finite) at iteration " + std::to_string(it));
    losses.push_back(value);
    char status[128];
    std::snprintf(status, sizeof status, "loss %.3f (nce %.3f act %.3f sty %.3f)", value, l.contrastive.item<double>(),
                  l.action.item<double>(), l.style.item<double>());
    report_progress(progress, it + 1, options.iterations, status);
  }
  auto window_mean = [&](bool first) {
    // A fifth of the run at most, so that the first and last windows never overlap.
    int64_t n = std::max<int64_t>(1, std::min<int64_t>(kLossWindow, losses.size() / 5));
    auto b = first ? losses.begin() : losses.end() - n;
    return std::accumulate(b, b + n, 0.0) / n;
  };
  summary.iterations = options.iterations;
  summary.first_loss = window_mean(true);
  summary.final_loss = window_mean(false);
  ValidationFigures f = validate(net, val_data, options.seed);
  summary.val_r_precision_top1 = f.top1;
  summary.val_r_precision_top3 = f.top3;
  summary.val_action_accuracy = f.action;
  summary.val_style_accuracy = f.style;
  summary.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();

  fs::create_directories(options.out_dir);
  model_file::save_tensors((fs::path(options.out_dir) / kEvaluatorWeights).string(), model_file::module_tensors(*net));
  nlohmann::json training = summary.to_json();
  training["seed"] = options.seed;
  training["batch"] = batch;
  training["learning_rate"] = options.learning_rate;
  training["classifier_weight"] = options.classifier_weight;
  training["dataset"] = fs::absolute(options.data_dir).string();
  training["train_clips"] = train.size();
  training["val_clips"] = val.size();
  nlohmann::json manifest = {{"format", kEvaluatorFormat},
                             {"format_version", kEvaluatorFormatVersion},
                             {"weights", kEvaluatorWeights},
                             {"description", "text and motion encoders (contrastive, InfoNCE) with action and style "
                                             "classifiers, for R-precision, FID, MM-Dist, Diversity, MultiModality"},
                             {"config", config.to_json()},
                             {"normalisation", {{"mean", model_file::tensor_to_json(mean)},
                                                {"std", model_file::tensor_to_json(std)},
                                                {"note", "dataset Std with dims 0:4 and 259:263 divided by 5"}}},
                             {"training", training}};
  model_file::write_manifest(options.out_dir, kEvaluatorManifest, manifest);
  return summary;
}

// ---------------------------------------------------------------------------------------------------- inference

Evaluator::Evaluator(EvaluatorConfig config, EvaluatorNet net, torch::Tensor mean, torch::Tensor std,
                     nlohmann::json manifest)
    : config_(std::move(config)), net_(std::move(net)), mean_(std::move(mean)), std_(std::move(std)),
      manifest_(std::move(manifest)) {}

Evaluator Evaluator::load(const std::string& dir) {
  nlohmann::json m = model_file::read_manifest(dir, kEvaluatorManifest, kEvaluatorFormat, kEvaluatorFormatVersion);
  std::string path = (fs::path(dir) / kEvaluatorManifest).string();
  if (!m.contains("config")) throw std::runtime_error(path + " lacks \"config\"");
  EvaluatorConfig config;
  try {
    config = EvaluatorConfig::from_json(m["config"]);
  } catch (const std::runtime_error& e) {
    throw std::runtime_error(path + ": " + e.what());
  }
  if (!m.contains("normalisation") || !m["normalisation"].is_object())
    throw std::runtime_error(path + " lacks \"normalisation\" (mean and std)");
  torch::Tensor mean = model_file::tensor_from_json(m["normalisation"].value("mean", nlohmann::json()), kFeatureDim,
                                                    path + " normalisation.mean");
  torch::Tensor std = model_file::tensor_from_json(m["normalisation"].value("std", nlohmann::json()), kFeatureDim,
                                                   path + " normalisation.std");
  if (!(std > 0).all().item<bool>()) throw std::runtime_error(path + ": normalisation.std must be positive");
  EvaluatorNet net(config);
  std::string weights = model_file::weights_path(dir, kEvaluatorManifest, m, kEvaluatorWeights);
  model_file::assign_module_tensors(*net, model_file::load_tensors(weights), weights);
  net->eval();
  return Evaluator(std::move(config), std::move(net), std::move(mean), std::move(std), std::move(m));
}

std::vector<int64_t> Evaluator::encode_words(const std::string& caption) const {
  return caption_ids(config_.vocabulary, caption, config_.max_words);
}

int Evaluator::action_index(const std::string& action) const {
  auto it = std::find(config_.actions.begin(), config_.actions.end(), action);
  return it == config_.actions.end() ? -1 : static_cast<int>(it - config_.actions.begin());
}

int Evaluator::style_index(const std::string& style) const {
  auto it = std::find(config_.styles.begin(), config_.styles.end(), style);
  return it == config_.styles.end() ? -1 : static_cast<int>(it - config_.styles.begin());
}

namespace {
Eigen::MatrixXd to_eigen(const torch::Tensor& t) {
  torch::Tensor c = t.to(torch::kFloat64).contiguous();
  return Eigen::Map<const Eigen::Matrix<double, -1, -1, Eigen::RowMajor>>(c.data_ptr<double>(), c.size(0), c.size(1));
}
}  // namespace

Evaluator::MotionAnalysis Evaluator::analyse_motions(const std::vector<Features>& raw, int64_t batch) const {
  torch::NoGradGuard no_grad;
  MotionAnalysis out;
  out.embeddings.resize(static_cast<int64_t>(raw.size()), config_.embed_dim);
  for (size_t start = 0; start < raw.size(); start += batch) {
    size_t end = std::min(raw.size(), start + static_cast<size_t>(batch));
    std::vector<torch::Tensor> clips;
    for (size_t i = start; i < end; ++i) {
      const Features& f = raw[i];
      if (f.cols() != kFeatureDim)
        throw std::invalid_argument("motion " + std::to_string(i) + " has " + std::to_string(f.cols()) +
                                    " feature columns, expected 263");
      int64_t length = std::min<int64_t>(f.rows(), config_.max_frames);
      length -= length % kFramesPerToken;
      if (length < kFramesPerToken)
        throw std::invalid_argument("motion " + std::to_string(i) + " has " + std::to_string(f.rows()) +
                                    " rows; the evaluator needs at least 4");
      if (!f.topRows(length).allFinite())
        throw std::invalid_argument("motion " + std::to_string(i) + " holds NaN or Inf values");
      torch::Tensor t = torch::from_blob(const_cast<double*>(f.data()), {length, kFeatureDim}, torch::kFloat64)
                            .to(torch::kFloat32);
      clips.push_back((t - mean_) / std_);
    }
    auto [x, lengths] = collate_motions(clips);
    auto o = net_->motion(x, lengths);
    out.embeddings.middleRows(start, end - start) = to_eigen(o.embedding);
    torch::Tensor a = o.action_logits.argmax(1), s = o.style_logits.argmax(1);
    for (int64_t i = 0; i < a.size(0); ++i) {
      out.action.push_back(static_cast<int>(a[i].item<int64_t>()));
      out.style.push_back(static_cast<int>(s[i].item<int64_t>()));
    }
  }
  return out;
}

Eigen::MatrixXd Evaluator::embed_texts(const std::vector<std::string>& captions, int64_t batch) const {
  torch::NoGradGuard no_grad;
  Eigen::MatrixXd out(static_cast<int64_t>(captions.size()), config_.embed_dim);
  for (size_t start = 0; start < captions.size(); start += batch) {
    size_t end = std::min(captions.size(), start + static_cast<size_t>(batch));
    std::vector<std::vector<int64_t>> ids;
    for (size_t i = start; i < end; ++i) ids.push_back(encode_words(captions[i]));
    auto [words, lengths] = collate_words(ids);
    out.middleRows(start, end - start) = to_eigen(net_->text(words, lengths));
  }
  return out;
}

}  // namespace moddm
