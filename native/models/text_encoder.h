// Caption encoder trained with the diffusion model: word embeddings + positions + a small pre-LN transformer
// encoder, giving one feature vector per word that the denoiser cross-attends to. Also holds the learnable
// null condition used for dropped captions and unconditional/guided sampling (classifier-free guidance).
#pragma once
#include <torch/torch.h>

#include <cstdint>
#include <nlohmann/json.hpp>
#include <vector>

namespace moddm {

struct TextEncoderConfig {
  int64_t vocab_size = 0;
  int64_t width = 256;
  int64_t layers = 2;
  int64_t heads = 4;
  int64_t max_words = 32;   // longer captions are cut
  int64_t null_tokens = 4;  // length of the learned null-condition sequence
  double dropout = 0.1;

  void validate() const;
  // Parameters and buffers of a TextEncoder built from this config, known before building it.
  int64_t network_values() const;
  nlohmann::json to_json() const;
  static TextEncoderConfig from_json(const nlohmann::json& j);
};

// Text features [B, S, D] and which of the S positions are real ([B, S] bool).
struct TextCondition {
  torch::Tensor features, valid;
  int64_t batch() const { return features.size(0); }
};

// Pads both conditions to a common length and stacks them along the batch: rows of a, then rows of b.
TextCondition concat_conditions(const TextCondition& a, const TextCondition& b);
// Row b is taken from `replacement` where use_replacement[b], else from `base` (both padded to a common length).
TextCondition select_conditions(const TextCondition& base, const TextCondition& replacement,
                                const torch::Tensor& use_replacement);

// Word-id lists -> ids [B, S] (pad id 0) and valid [B, S], S the longest list cut to max_words.
std::pair<torch::Tensor, torch::Tensor> pack_word_ids(const std::vector<std::vector<int64_t>>& ids, int64_t max_words);

// A context's keys and values, split into heads: [B, heads, S, D / heads] each.
struct KeysValues {
  torch::Tensor keys, values;
  KeysValues rows(int64_t start, int64_t count) const { return {keys.narrow(0, start, count), values.narrow(0, start, count)}; }
};

// Multi-head attention of x [B, L, D] over a context [B, S, C], masked by context_valid [B, S] (undefined: every
// position is valid).
class AttentionImpl : public torch::nn::Module {
 public:
  AttentionImpl(int64_t width, int64_t heads, int64_t context_width, double dropout);
  torch::Tensor forward(const torch::Tensor& x, const torch::Tensor& context, const torch::Tensor& context_valid);
  // forward() in two parts, so that a context that stays fixed (the text, over all sampling steps) is projected once.
  KeysValues project(const torch::Tensor& context);
  torch::Tensor attend(const torch::Tensor& x, const KeysValues& context, const torch::Tensor& context_valid);

 private:
  int64_t heads_;
  torch::nn::Linear query_{nullptr}, key_{nullptr}, value_{nullptr}, out_{nullptr};
  torch::nn::Dropout dropout_{nullptr};
};
TORCH_MODULE(Attention);

// Linear(D, 4D) -> GELU -> Linear(4D, D) -> dropout.
torch::nn::Sequential feed_forward(int64_t width, double dropout);

// Pre-LN transformer encoder layers (self-attention over the valid positions, then an MLP), registered on their
// owner as norm1_<i>, attention<i>, norm2_<i> and mlp<i>, so that the owner's weight file names them directly.
class EncoderLayers {
 public:
  EncoderLayers() = default;
  EncoderLayers(torch::nn::Module& owner, int64_t layers, int64_t width, int64_t heads, double dropout);
  // x [B, S, D], valid [B, S] bool.
  torch::Tensor forward(torch::Tensor x, const torch::Tensor& valid);
  // Parameters of `layers` such layers of width `width`.
  static int64_t values(int64_t layers, int64_t width);

 private:
  std::vector<torch::nn::LayerNorm> norms1_, norms2_;
  std::vector<Attention> attention_;
  std::vector<torch::nn::Sequential> mlp_;
};

class TextEncoderImpl : public torch::nn::Module {
 public:
  explicit TextEncoderImpl(const TextEncoderConfig& config);
  // ids [B, S] int64 word ids, valid [B, S] bool.
  TextCondition forward(const torch::Tensor& ids, const torch::Tensor& valid);
  // The learned null condition repeated for `batch` rows.
  TextCondition null_condition(int64_t batch) const;
  const TextEncoderConfig& config() const { return config_; }

 private:
  TextEncoderConfig config_;
  torch::nn::Embedding words_{nullptr}, positions_{nullptr};
  EncoderLayers layers_;
  torch::nn::LayerNorm final_norm_{nullptr};
  torch::Tensor null_;  // [null_tokens, width]
};
TORCH_MODULE(TextEncoder);

}  // namespace moddm
