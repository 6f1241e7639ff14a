#include "models/denoiser.h"

#include <stdexcept>
#include <string>

#include "models/model_file.h"

namespace moddm {

void DenoiserConfig::validate() const {
  if (num_codes < 2) throw std::invalid_argument("denoiser: needs at least 2 codes");
  if (max_tokens < 1 || steps < 2) throw std::invalid_argument("denoiser: max_tokens must be >= 1 and steps >= 2");
  if (width <= 0 || layers < 1 || heads <= 0 || width % heads != 0)
    throw std::invalid_argument("denoiser: width must be a positive multiple of heads and layers >= 1, got width " +
                                std::to_string(width) + ", heads " + std::to_string(heads) + ", layers " +
                                std::to_string(layers));
  if (context_width <= 0) throw std::invalid_argument("denoiser: context_width must be positive");
  if (!(dropout >= 0.0 && dropout < 1.0)) throw std::invalid_argument("denoiser: dropout must be in [0, 1)");
  // The shipped model: 512 codes, 49 tokens, 100 steps, width 256, 4 layers, 4 heads. The limits: the VQ-VAE's
  // largest codebook, 204.8 s of motion per window, a schedule whose four
  // (steps + 1)^2 transition tables stay at 8 MB each.
  model_file::require_at_most(num_codes, 65536, "denoiser: num_codes");
  model_file::require_at_most(max_tokens, 1024, "denoiser: max_tokens");
  model_file::require_at_most(steps, 1000, "denoiser: steps");
  model_file::require_at_most(width, 1024, "denoiser: width");
  model_file::require_at_most(layers, 24, "denoiser: layers");
  model_file::require_at_most(heads, 64, "denoiser: heads");
  model_file::require_at_most(context_width, 1024, "denoiser: context_width");
  model_file::require_network_size(network_values(), "denoiser");
}

int64_t DenoiserConfig::network_values() const {
  const int64_t w = width;
  const int64_t ada_norm = (steps + 1) * w + (w * 2 * w + 2 * w);
  const int64_t self_attention = 4 * (w * w + w);
  const int64_t cross_attention = 2 * (w * w + w) + 2 * (context_width * w + w);
  const int64_t mlp = (w * 4 * w + 4 * w) + (4 * w * w + w);
  const int64_t block = 2 * ada_norm + self_attention + cross_attention + 2 * w + mlp;
  return (num_codes + 1) * w + max_tokens * w + layers * block + 2 * w + (w * num_codes + num_codes);
}

nlohmann::json DenoiserConfig::to_json() const {
  return {{"num_codes", num_codes}, {"max_tokens", max_tokens}, {"steps", steps},
          {"width", width},         {"layers", layers},         {"heads", heads},
          {"context_width", context_width}, {"dropout", dropout}};
}

DenoiserConfig DenoiserConfig::from_json(const nlohmann::json& j) {
  DenoiserConfig c;
  c.num_codes = model_file::config_int(j, "num_codes", "denoiser");
  c.max_tokens = model_file::config_int(j, "max_tokens", "denoiser");
  c.steps = model_file::config_int(j, "steps", "denoiser");
  c.width = model_file::config_int(j, "width", "denoiser");
  c.layers = model_file::config_int(j, "layers", "denoiser");
  c.heads = model_file::config_int(j, "heads", "denoiser");
  c.context_width = model_file::config_int(j, "context_width", "denoiser");
  c.dropout = j.value("dropout", 0.0);
  c.validate();
  return c;
}

AdaLayerNormImpl::AdaLayerNormImpl(int64_t width, int64_t steps) {
  step_ = register_module("step", torch::nn::Embedding(steps + 1, width));
  modulation_ = register_module("modulation", torch::nn::Linear(width, 2 * width));
  norm_ = register_module("norm", torch::nn::LayerNorm(torch::nn::LayerNormOptions({width}).elementwise_affine(false)));
}

torch::Tensor AdaLayerNormImpl::forward(const torch::Tensor& x, const torch::Tensor& t) {
  auto m = modulation_(torch::silu(step_(t))).unsqueeze(1);  // [B, 1, 2D]
  auto parts = m.chunk(2, -1);
  return norm_(x) * (1 + parts[0]) + parts[1];
}

DenoiserBlockImpl::DenoiserBlockImpl(const DenoiserConfig& c) {
  norm_self_ = register_module("norm_self", AdaLayerNorm(c.width, c.steps));
  self_attention_ = register_module("self_attention", Attention(c.width, c.heads, c.width, c.dropout));
  norm_cross_ = register_module("norm_cross", AdaLayerNorm(c.width, c.steps));
  cross_attention_ = register_module("cross_attention", Attention(c.width, c.heads, c.context_width, c.dropout));
  norm_mlp_ = register_module("norm_mlp", torch::nn::LayerNorm(torch::nn::LayerNormOptions({c.width})));
  mlp_ = register_module("mlp", feed_forward(c.width, c.dropout));
}

torch::Tensor DenoiserBlockImpl::forward(torch::Tensor x, const torch::Tensor& t, const torch::Tensor& valid,
                                         const KeysValues& text, const torch::Tensor& text_valid) {
  auto h = norm_self_(x, t);
  x = x + self_attention_(h, h, valid);
  x = x + cross_attention_->attend(norm_cross_(x, t), text, text_valid);
  return x + mlp_->forward(norm_mlp_(x));
}

DenoiserContext DenoiserContext::rows(int64_t start, int64_t count) const {
  DenoiserContext out{{}, valid.narrow(0, start, count)};
  for (const KeysValues& kv : blocks) out.blocks.push_back(kv.rows(start, count));
  return out;
}

DenoiserImpl::DenoiserImpl(const DenoiserConfig& config) : config_(config) {
  config_.validate();
  tokens_ = register_module("tokens", torch::nn::Embedding(config_.num_codes + 1, config_.width));
  positions_ = register_module("positions", torch::nn::Embedding(config_.max_tokens, config_.width));
  for (int64_t i = 0; i < config_.layers; ++i)
    blocks_.push_back(register_module("block" + std::to_string(i), DenoiserBlock(config_)));
  final_norm_ = register_module("final_norm", torch::nn::LayerNorm(torch::nn::LayerNormOptions({config_.width})));
  head_ = register_module("head", torch::nn::Linear(config_.width, config_.num_codes));
}

DenoiserContext DenoiserImpl::prepare(const TextCondition& text) {
  DenoiserContext context{{}, text.valid};
  for (auto& block : blocks_) context.blocks.push_back(block->project_text(text.features));
  return context;
}

torch::Tensor DenoiserImpl::forward(const torch::Tensor& x_t, const torch::Tensor& t, const torch::Tensor& valid,
                                    const TextCondition& text) {
  return forward(x_t, t, valid, prepare(text));
}

torch::Tensor DenoiserImpl::forward(const torch::Tensor& x_t, const torch::Tensor& t, const torch::Tensor& valid,
                                    const DenoiserContext& context) {
  if (x_t.dim() != 2 || (valid.defined() && x_t.sizes() != valid.sizes()))
    throw std::invalid_argument("denoiser: x_t and valid must be [B, L]");
  if (x_t.size(1) > config_.max_tokens)
    throw std::invalid_argument("denoiser: at most " + std::to_string(config_.max_tokens) + " tokens, got " +
                                std::to_string(x_t.size(1)));
  if (t.dim() != 1 || (t.size(0) != x_t.size(0) && t.size(0) != 1) || context.batch() != x_t.size(0))
    throw std::invalid_argument("denoiser: steps [B] or [1] and text condition must match the token batch");
  auto x = tokens_(x_t) + positions_(torch::arange(x_t.size(1), torch::kLong)).unsqueeze(0);
  for (size_t i = 0; i < blocks_.size(); ++i) x = blocks_[i](x, t, valid, context.blocks[i], context.valid);
  return head_(final_norm_(x));
}

}  // namespace moddm
