#include "models/text_encoder.h"

#include <cmath>
#include <stdexcept>
#include <string>

#include "models/model_file.h"

namespace moddm {

namespace {

TextCondition pad_condition(const TextCondition& c, int64_t length) {
  const int64_t extra = length - c.features.size(1);
  if (extra == 0) return c;
  auto f = torch::cat({c.features, torch::zeros({c.batch(), extra, c.features.size(2)}, c.features.options())}, 1);
  auto v = torch::cat({c.valid, torch::zeros({c.batch(), extra}, c.valid.options())}, 1);
  return {f, v};
}

}  // namespace

void TextEncoderConfig::validate() const {
  if (vocab_size < 5) throw std::invalid_argument("text encoder: the vocabulary needs at least one word besides the special tokens");
  if (width <= 0 || layers < 0 || heads <= 0 || width % heads != 0)
    throw std::invalid_argument("text encoder: width must be a positive multiple of heads, got width " +
                                std::to_string(width) + ", heads " + std::to_string(heads));
  if (max_words < 1 || null_tokens < 1) throw std::invalid_argument("text encoder: max_words and null_tokens must be >= 1");
  if (!(dropout >= 0.0 && dropout < 1.0)) throw std::invalid_argument("text encoder: dropout must be in [0, 1)");
  // The shipped model has 304 words, width 256, 2 layers, 4 heads, 32 words and 4 null tokens.
  model_file::require_at_most(vocab_size, 100000, "text encoder: vocab_size");
  model_file::require_at_most(width, 1024, "text encoder: width");
  model_file::require_at_most(layers, 24, "text encoder: layers");
  model_file::require_at_most(heads, 64, "text encoder: heads");
  model_file::require_at_most(max_words, 256, "text encoder: max_words");
  model_file::require_at_most(null_tokens, 64, "text encoder: null_tokens");
  model_file::require_network_size(network_values(), "text encoder");
}

int64_t TextEncoderConfig::network_values() const {
  const int64_t d = width;
  return vocab_size * d + max_words * d + EncoderLayers::values(layers, d) + 2 * d + null_tokens * d;
}

nlohmann::json TextEncoderConfig::to_json() const {
  return {{"vocab_size", vocab_size}, {"width", width},           {"layers", layers},  {"heads", heads},
          {"max_words", max_words},   {"null_tokens", null_tokens}, {"dropout", dropout}};
}

TextEncoderConfig TextEncoderConfig::from_json(const nlohmann::json& j) {
  const char* what = "text encoder";
  TextEncoderConfig c;
  c.vocab_size = model_file::config_int(j, "vocab_size", what);
  c.width = model_file::config_int(j, "width", what);
  c.layers = model_file::config_int(j, "layers", what);
  c.heads = model_file::config_int(j, "heads", what);
  c.max_words = model_file::config_int(j, "max_words", what);
  c.null_tokens = model_file::config_int(j, "null_tokens", what);
  c.dropout = j.value("dropout", 0.0);
  c.validate();
  return c;
}

TextCondition concat_conditions(const TextCondition& a, const TextCondition& b) {
  const int64_t s = std::max(a.features.size(1), b.features.size(1));
  auto pa = pad_condition(a, s), pb = pad_condition(b, s);
  return {torch::cat({pa.features, pb.features}, 0), torch::cat({pa.valid, pb.valid}, 0)};
}

TextCondition select_conditions(const TextCondition& base, const TextCondition& replacement,
                                const torch::Tensor& use_replacement) {
  const int64_t s = std::max(base.features.size(1), replacement.features.size(1));
  auto pa = pad_condition(base, s), pb = pad_condition(replacement, s);
  auto r = use_replacement.to(torch::kBool);
  return {torch::where(r.view({-1, 1, 1}), pb.features, pa.features), torch::where(r.view({-1, 1}), pb.valid, pa.valid)};
}

std::pair<torch::Tensor, torch::Tensor> pack_word_ids(const std::vector<std::vector<int64_t>>& ids, int64_t max_words) {
  int64_t s = 1;
  for (const auto& w : ids) s = std::max<int64_t>(s, std::min<int64_t>(int64_t(w.size()), max_words));
  auto out = torch::zeros({int64_t(ids.size()), s}, torch::kLong);
  auto valid = torch::zeros({int64_t(ids.size()), s}, torch::kBool);
  auto o = out.accessor<int64_t, 2>();
  auto v = valid.accessor<bool, 2>();
  for (size_t b = 0; b < ids.size(); ++b)
    for (int64_t i = 0; i < std::min<int64_t>(int64_t(ids[b].size()), s); ++i) {
      o[b][i] = ids[b][i];
      v[b][i] = true;
    }
  return {out, valid};
}

AttentionImpl::AttentionImpl(int64_t width, int64_t heads, int64_t context_width, double dropout) : heads_(heads) {
  query_ = register_module("query", torch::nn::Linear(width, width));
  key_ = register_module("key", torch::nn::Linear(context_width, width));
  value_ = register_module("value", torch::nn::Linear(context_width, width));
  out_ = register_module("out", torch::nn::Linear(width, width));
  dropout_ = register_module("dropout", torch::nn::Dropout(dropout));
}

torch::Tensor AttentionImpl::forward(const torch::Tensor& x, const torch::Tensor& context, const torch::Tensor& context_valid) {
  return attend(x, project(context), context_valid);
}

KeysValues AttentionImpl::project(const torch::Tensor& context) {
  const int64_t B = context.size(0), S = context.size(1), dh = query_->options.out_features() / heads_;
  return {key_(context).view({B, S, heads_, dh}).transpose(1, 2), value_(context).view({B, S, heads_, dh}).transpose(1, 2)};
}

torch::Tensor AttentionImpl::attend(const torch::Tensor& x, const KeysValues& context, const torch::Tensor& context_valid) {
  const int64_t B = x.size(0), L = x.size(1), S = context.keys.size(2), D = x.size(2), dh = D / heads_;
  auto q = query_(x).view({B, L, heads_, dh}).transpose(1, 2);
  auto scores = torch::matmul(q, context.keys.transpose(-2, -1)) / std::sqrt(double(dh));
  if (context_valid.defined()) scores = scores.masked_fill(~context_valid.view({B, 1, 1, S}), -1e9);
  auto att = dropout_(torch::softmax(scores, -1));
  return out_(torch::matmul(att, context.values).transpose(1, 2).reshape({B, L, D}));
}

torch::nn::Sequential feed_forward(int64_t width, double dropout) {
  return torch::nn::Sequential(torch::nn::Linear(width, 4 * width), torch::nn::GELU(),
                               torch::nn::Linear(4 * width, width), torch::nn::Dropout(dropout));
}

EncoderLayers::EncoderLayers(torch::nn::Module& owner, int64_t layers, int64_t width, int64_t heads, double dropout) {
  for (int64_t i = 0; i < layers; ++i) {
    const std::string n = std::to_string(i);
    norms1_.push_back(owner.register_module("norm1_" + n, torch::nn::LayerNorm(torch::nn::LayerNormOptions({width}))));
    attention_.push_back(owner.register_module("attention" + n, Attention(width, heads, width, dropout)));
    norms2_.push_back(owner.register_module("norm2_" + n, torch::nn::LayerNorm(torch::nn::LayerNormOptions({width}))));
    mlp_.push_back(owner.register_module("mlp" + n, feed_forward(width, dropout)));
  }
}

torch::Tensor EncoderLayers::forward(torch::Tensor x, const torch::Tensor& valid) {
  for (size_t i = 0; i < attention_.size(); ++i) {
    auto h = norms1_[i](x);
    x = x + attention_[i](h, h, valid);
    x = x + mlp_[i]->forward(norms2_[i](x));
  }
  return x;
}

int64_t EncoderLayers::values(int64_t layers, int64_t width) {
  const int64_t d = width;
  return layers * (2 * d + 4 * (d * d + d) + 2 * d + (d * 4 * d + 4 * d) + (4 * d * d + d));
}

TextEncoderImpl::TextEncoderImpl(const TextEncoderConfig& config) : config_(config) {
  config_.validate();
  const int64_t D = config_.width;
  words_ = register_module("words", torch::nn::Embedding(config_.vocab_size, D));
  positions_ = register_module("positions", torch::nn::Embedding(config_.max_words, D));
  layers_ = EncoderLayers(*this, config_.layers, D, config_.heads, config_.dropout);
  final_norm_ = register_module("final_norm", torch::nn::LayerNorm(torch::nn::LayerNormOptions({D})));
  null_ = register_parameter("null_condition", torch::randn({config_.null_tokens, D}) * 0.02);
}

TextCondition TextEncoderImpl::forward(const torch::Tensor& ids, const torch::Tensor& valid) {
  if (ids.dim() != 2 || ids.sizes() != valid.sizes()) throw std::invalid_argument("text encoder: ids and valid must be [B, S]");
  if (ids.size(1) > config_.max_words)
    throw std::invalid_argument("text encoder: at most " + std::to_string(config_.max_words) + " words per caption");
  if ((ids < 0).any().item<bool>() || (ids >= config_.vocab_size).any().item<bool>())
    throw std::invalid_argument("text encoder: word id outside the vocabulary");
  auto x = words_(ids) + positions_(torch::arange(ids.size(1), torch::kLong)).unsqueeze(0);
  return {final_norm_(layers_.forward(x, valid)), valid};
}

TextCondition TextEncoderImpl::null_condition(int64_t batch) const {
  return {null_.unsqueeze(0).expand({batch, -1, -1}), torch::ones({batch, config_.null_tokens}, torch::kBool)};
}

}  // namespace moddm
