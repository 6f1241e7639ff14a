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

std::vector<int64_t> evaluator_word_ids(const Vocabulary& vocabulary, const std::string& caption, int64_t max_words) {
  std::vector<int64_t> ids = vocabulary.encode(caption, nullptr).ids;
  if (static_cast<int64_t>(ids.size()) > max_words) ids.resize(max_words);
  if (ids.empty()) ids.push_back(Vocabulary::kUnknownId);  // an empty caption still needs one GRU step
  return ids;
}

std::pair<torch::Tensor, torch::Tensor> collate_evaluator_words(const std::vector<std::vector<int64_t>>& captions) {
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

std::pair<torch::Tensor, torch::Tensor> collate_evaluator_motions(const std::vector<torch::Tensor>& clips) {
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

namespace {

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
  return evaluator_word_ids(config_.vocabulary, caption, config_.max_words);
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
    auto [x, lengths] = collate_evaluator_motions(clips);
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
    auto [words, lengths] = collate_evaluator_words(ids);
    out.middleRows(start, end - start) = to_eigen(net_->text(words, lengths));
  }
  return out;
}

}  // namespace moddm
