// The diffusion network: a transformer over motion tokens (K codes + [MASK]) that predicts logits of the clean
// tokens k_0 (the x0 parameterisation). Blocks as in VQ-Diffusion's text-to-image transformer: AdaLayerNorm(step)
// -> self-attention, AdaLayerNorm(step) -> cross-attention to the text features, LayerNorm -> MLP x4.
#pragma once
#include <torch/torch.h>

#include <cstdint>
#include <nlohmann/json.hpp>
#include <vector>

#include "models/text_encoder.h"

namespace moddm {

struct DenoiserConfig {
  int64_t num_codes = 512;     // K; the token vocabulary is K + 1 with [MASK] = K
  int64_t max_tokens = 49;     // longest sequence (196 frames / 4)
  int64_t steps = 100;         // T, the number of step embeddings
  int64_t width = 256;
  int64_t layers = 4;
  int64_t heads = 4;
  int64_t context_width = 256;  // text feature width
  double dropout = 0.1;

  void validate() const;
  // Parameters and buffers of a Denoiser built from this config, known before building it.
  int64_t network_values() const;
  nlohmann::json to_json() const;
  static DenoiserConfig from_json(const nlohmann::json& j);
};

// LN(x) (1 + scale(t)) + shift(t), scale and shift from a learned step embedding.
class AdaLayerNormImpl : public torch::nn::Module {
 public:
  AdaLayerNormImpl(int64_t width, int64_t steps);
  torch::Tensor forward(const torch::Tensor& x, const torch::Tensor& t);

 private:
  torch::nn::Embedding step_{nullptr};
  torch::nn::Linear modulation_{nullptr};
  torch::nn::LayerNorm norm_{nullptr};
};
TORCH_MODULE(AdaLayerNorm);

// What stays fixed while one condition is sampled: the text's cross-attention keys and values in every block,
// projected once instead of at each of the T steps.
struct DenoiserContext {
  std::vector<KeysValues> blocks;
  torch::Tensor valid;  // [B, S] text positions attended to
  int64_t batch() const { return valid.size(0); }
  // Rows [start, start + count) of the batch (the caption rows of a guided batch).
  DenoiserContext rows(int64_t start, int64_t count) const;
};

class DenoiserBlockImpl : public torch::nn::Module {
 public:
  explicit DenoiserBlockImpl(const DenoiserConfig& c);
  torch::Tensor forward(torch::Tensor x, const torch::Tensor& t, const torch::Tensor& valid, const KeysValues& text,
                        const torch::Tensor& text_valid);
  KeysValues project_text(const torch::Tensor& features) { return cross_attention_->project(features); }

 private:
  AdaLayerNorm norm_self_{nullptr}, norm_cross_{nullptr};
  Attention self_attention_{nullptr}, cross_attention_{nullptr};
  torch::nn::LayerNorm norm_mlp_{nullptr};
  torch::nn::Sequential mlp_{nullptr};
};
TORCH_MODULE(DenoiserBlock);

class DenoiserImpl : public torch::nn::Module {
 public:
  explicit DenoiserImpl(const DenoiserConfig& config);
  // x_t [B, L] tokens in [0, K], t [B] steps in [1, T] (or [1], the same step for every row), valid [B, L] bool
  // (false at padding, never attended to; undefined: no padding), text the condition. Returns x0 logits [B, L, K].
  torch::Tensor forward(const torch::Tensor& x_t, const torch::Tensor& t, const torch::Tensor& valid,
                        const TextCondition& text);
  torch::Tensor forward(const torch::Tensor& x_t, const torch::Tensor& t, const torch::Tensor& valid,
                        const DenoiserContext& context);
  DenoiserContext prepare(const TextCondition& text);
  const DenoiserConfig& config() const { return config_; }

 private:
  DenoiserConfig config_;
  torch::nn::Embedding tokens_{nullptr}, positions_{nullptr};
  std::vector<DenoiserBlock> blocks_;
  torch::nn::LayerNorm final_norm_{nullptr};
  torch::nn::Linear head_{nullptr};
};
TORCH_MODULE(Denoiser);

}  // namespace moddm
