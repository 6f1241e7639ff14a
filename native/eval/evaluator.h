// The evaluator of the metric suite (REFERENCE.md section 5): a text encoder and a motion encoder trained
// contrastively on the training split only, plus action (content) and style classifiers on the motion
// encoder's summary. Independent of the generator: its own architecture, vocabulary, normalisation and seed.
// Trained by training/train_evaluator.h.
#pragma once
#include <torch/torch.h>

#include <Eigen/Core>
#include <cstdint>
#include <nlohmann/json.hpp>
#include <string>
#include <unordered_map>
#include <vector>

#include "motion/progress.h"
#include "motion/skeleton.h"
#include "text/vocabulary.h"
#include "dataset/motion_dataset.h"

namespace moddm {

// Architecture and data settings; what evaluator.json stores under "config".
struct EvaluatorConfig {
  int64_t word_dim = 128;
  int64_t text_hidden = 192;     // per GRU direction
  int64_t motion_width = 192;    // conv channels (two stride-2 convolutions: 4 frames per step)
  int64_t motion_hidden = 192;   // per GRU direction
  int64_t embed_dim = 256;       // shared embedding space; embeddings are L2-normalised
  double temperature = 0.1;      // InfoNCE
  int64_t max_words = 40;
  int64_t max_frames = kMaxFrames;
  Vocabulary vocabulary;             // the evaluator's own, from the training captions (words seen twice or more)
  std::vector<std::string> actions;  // labels.tsv content values, sorted
  std::vector<std::string> styles;   // labels.tsv style values, sorted

  void validate() const;
  nlohmann::json to_json() const;
  static EvaluatorConfig from_json(const nlohmann::json& j);
};

class EvaluatorTextEncoderImpl : public torch::nn::Module {
 public:
  explicit EvaluatorTextEncoderImpl(const EvaluatorConfig& c);
  // words: (B, W) int64 padded with 0; lengths: (B,) int64 >= 1. Returns (B, E) unit vectors.
  torch::Tensor forward(const torch::Tensor& words, const torch::Tensor& lengths);

 private:
  torch::nn::Embedding embedding_{nullptr};
  torch::nn::GRU gru_{nullptr};
  torch::nn::Sequential head_{nullptr};
};
TORCH_MODULE(EvaluatorTextEncoder);

class EvaluatorMotionEncoderImpl : public torch::nn::Module {
 public:
  EvaluatorMotionEncoderImpl(const EvaluatorConfig& c);
  struct Output {
    torch::Tensor embedding;      // (B, E) unit vectors
    torch::Tensor action_logits;  // (B, actions)
    torch::Tensor style_logits;   // (B, styles)
  };
  // x: (B, T, 263) evaluator-normalised, T a multiple of 4, padded with zeros; lengths (B,) rows, multiples of 4.
  Output forward(const torch::Tensor& x, const torch::Tensor& lengths);

 private:
  torch::nn::Conv1d conv1_{nullptr}, conv2_{nullptr};
  torch::nn::GRU gru_{nullptr};
  torch::nn::Sequential head_{nullptr};
  torch::nn::Linear action_{nullptr}, style_{nullptr};
};
TORCH_MODULE(EvaluatorMotionEncoder);

// Both encoders under one module, so that their tensors save and load by one set of names.
struct EvaluatorNetImpl : torch::nn::Module {
  explicit EvaluatorNetImpl(const EvaluatorConfig& c);
  EvaluatorTextEncoder text{nullptr};
  EvaluatorMotionEncoder motion{nullptr};
};
TORCH_MODULE(EvaluatorNet);

inline constexpr const char* kEvaluatorManifest = "evaluator.json";
inline constexpr const char* kEvaluatorWeights = "evaluator.pt";
inline constexpr const char* kEvaluatorFormat = "moddm-evaluator";
inline constexpr int kEvaluatorFormatVersion = 1;

// Dataset std with the root (0:4) and foot-contact (259:263) dims divided by 5, as Guo et al.'s evaluator.
torch::Tensor evaluator_std(const torch::Tensor& dataset_std);

// Rows of a clip that a caption describes: its [start, end) seconds at 20 fps, or the whole clip (also when the
// segment is shorter than 4 rows).
std::pair<int64_t, int64_t> caption_rows(const MotionClip& clip, const Caption& caption);

// Caption -> word ids of the evaluator's vocabulary (unknown words -> <unk>, no WordNet), at most max_words;
// an empty caption gives one <unk>.
std::vector<int64_t> evaluator_word_ids(const Vocabulary& vocabulary, const std::string& caption, int64_t max_words);
// Word ids padded into (B, W) with their lengths (B,).
std::pair<torch::Tensor, torch::Tensor> collate_evaluator_words(const std::vector<std::vector<int64_t>>& captions);
// Normalised (L, 263) clips, L multiples of 4, zero-padded into (B, Lmax, 263), with their lengths (B,).
std::pair<torch::Tensor, torch::Tensor> collate_evaluator_motions(const std::vector<torch::Tensor>& clips);

// A trained evaluator, inference only. Motions are raw (unnormalised) features; longer than max_frames they are
// cut to their first max_frames rows; every motion is cropped to a multiple of 4 rows (at least 4 needed).
class Evaluator {
 public:
  static Evaluator load(const std::string& dir);

  struct MotionAnalysis {
    Eigen::MatrixXd embeddings;        // (N, E)
    std::vector<int> action, style;    // predicted label indices into config().actions / styles
  };
  MotionAnalysis analyse_motions(const std::vector<Features>& raw, int64_t batch = 64) const;
  Eigen::MatrixXd embed_texts(const std::vector<std::string>& captions, int64_t batch = 128) const;

  // Caption -> word ids of the evaluator's vocabulary (unknown words -> <unk>, no WordNet), at most max_words.
  std::vector<int64_t> encode_words(const std::string& caption) const;
  int action_index(const std::string& action) const;  // -1 when unknown
  int style_index(const std::string& style) const;

  const EvaluatorConfig& config() const { return config_; }
  const nlohmann::json& manifest() const { return manifest_; }
  const torch::Tensor& mean() const { return mean_; }
  const torch::Tensor& std() const { return std_; }  // evaluator normalisation (see evaluator_std)

 private:
  Evaluator(EvaluatorConfig config, EvaluatorNet net, torch::Tensor mean, torch::Tensor std, nlohmann::json manifest);
  EvaluatorConfig config_;
  mutable EvaluatorNet net_;
  torch::Tensor mean_, std_;
  nlohmann::json manifest_;
};

}  // namespace moddm
