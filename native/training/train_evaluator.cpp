#include "training/train_evaluator.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <numeric>
#include <random>
#include <set>
#include <stdexcept>

#include "dataset/motion_dataset.h"
#include "eval/metrics.h"
#include "models/model_file.h"
#include "models/torch_runtime.h"
#include "training/trainer.h"

namespace fs = std::filesystem;

namespace moddm {
namespace {

constexpr int kMinVocabularyCount = 2;  // rarer words map to <unk>, so that <unk> gets trained
constexpr int64_t kLossWindow = 50;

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
  // This rank's contiguous rows (as even as the batch allows).
  EvalBatch rows(const Distributed& ranks) const {
    if (ranks.world_size() == 1) return *this;
    const int64_t n = motion.size(0), begin = n * ranks.rank() / ranks.world_size(),
                  count = n * (ranks.rank() + 1) / ranks.world_size() - begin;
    const auto part = [&](const torch::Tensor& t) { return t.narrow(0, begin, count); };
    return {part(motion), part(motion_lengths), part(words), part(word_lengths), part(action), part(style),
            part(same_caption).narrow(1, begin, count)};
  }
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
      captions.push_back(evaluator_word_ids(config_.vocabulary, caption.text, config_.max_words));
      texts.push_back(caption.text);
      size_t label = label_slot(s.clip);
      action[b] = action_[label];
      style[b] = style_[label];
    }
    EvalBatch out;
    std::tie(out.motion, out.motion_lengths) = collate_evaluator_motions(clips);
    std::tie(out.words, out.word_lengths) = collate_evaluator_words(captions);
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
  const Distributed ranks(options.distributed);
  if (options.batch < 2 * ranks.world_size())
    throw std::invalid_argument("--batch " + std::to_string(options.batch) + " leaves a rank of " +
                                std::to_string(ranks.world_size()) + " fewer than 2 rows for its contrastive loss");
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
  TrainingState state;
  TrainerOptions to;
  to.iterations = options.iterations;
  to.progress = progress;
  // Cosine decay to 10 % of the learning rate, without warm-up.
  Trainer trainer(to, {options.learning_rate, 0, options.iterations, 0.1}, optimiser, state, ranks);
  Trainer::Hooks hooks;
  hooks.step = [&](int64_t, double) {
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
    // Every rank draws the whole batch (the same random crops) and trains on its contiguous part.
    EvalBatch b = train_data.batch(which, &rng).rows(ranks);
    Losses l = evaluator_losses(net, b, o);
    optimiser.zero_grad();
    l.total.backward();
    ranks.average_gradients(net->parameters());
    torch::nn::utils::clip_grad_norm_(net->parameters(), 1.0);
    optimiser.step();
    const double share = 1.0 / ranks.world_size();
    return std::vector<double>{l.total.item<double>() * share, l.contrastive.item<double>() * share,
                               l.action.item<double>() * share, l.style.item<double>() * share};
  };
  hooks.status = [&](const std::vector<double>& f, double) {
    losses.push_back(f[0]);
    char status[128];
    std::snprintf(status, sizeof status, "loss %.3f (nce %.3f act %.3f sty %.3f)", f[0], f[1], f[2], f[3]);
    return std::string(status);
  };
  if (trainer.run(hooks)) throw Cancelled();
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

  if (!ranks.is_main()) return summary;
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


}  // namespace moddm
