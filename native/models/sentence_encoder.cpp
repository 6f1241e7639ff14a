#include "models/sentence_encoder.h"

#include <algorithm>
#include <cmath>
#include <malloc.h>

#include <filesystem>
#include <limits>
#include <stdexcept>

#include "models/model_file.h"

namespace fs = std::filesystem;

namespace moddm {
namespace {

const char* const kInstall = "install it with scripts/fetch_text_encoder.py";

// One post-LayerNorm transformer layer of BERT.
class BertLayerImpl : public torch::nn::Module {
 public:
  explicit BertLayerImpl(const SentenceEncoderConfig& c) : heads_(c.heads) {
    const auto norm = torch::nn::LayerNormOptions({c.width}).eps(c.layer_norm_eps);
    query_ = register_module("query", torch::nn::Linear(c.width, c.width));
    key_ = register_module("key", torch::nn::Linear(c.width, c.width));
    value_ = register_module("value", torch::nn::Linear(c.width, c.width));
    attention_output_ = register_module("attention_output", torch::nn::Linear(c.width, c.width));
    attention_norm_ = register_module("attention_norm", torch::nn::LayerNorm(norm));
    intermediate_ = register_module("intermediate", torch::nn::Linear(c.width, c.intermediate));
    output_ = register_module("output", torch::nn::Linear(c.intermediate, c.width));
    output_norm_ = register_module("output_norm", torch::nn::LayerNorm(norm));
  }

  // x [B, S, D]; key_bias [B, 1, 1, S]: 0 for real tokens, a large negative number for padding.
  torch::Tensor forward(const torch::Tensor& x, const torch::Tensor& key_bias) {
    const int64_t b = x.size(0), s = x.size(1), d = x.size(2), h = heads_;
    auto split = [&](const torch::Tensor& t) { return t.view({b, s, h, d / h}).transpose(1, 2); };
    const torch::Tensor q = split(query_(x)), k = split(key_(x)), v = split(value_(x));
    const torch::Tensor scores = torch::matmul(q, k.transpose(-2, -1)) / std::sqrt(double(d / h)) + key_bias;
    const torch::Tensor context = torch::matmul(scores.softmax(-1), v).transpose(1, 2).reshape({b, s, d});
    const torch::Tensor attended = attention_norm_(x + attention_output_(context));
    return output_norm_(attended + output_(torch::gelu(intermediate_(attended))));
  }

 private:
  int64_t heads_;
  torch::nn::Linear query_{nullptr}, key_{nullptr}, value_{nullptr}, attention_output_{nullptr};
  torch::nn::Linear intermediate_{nullptr}, output_{nullptr};
  torch::nn::LayerNorm attention_norm_{nullptr}, output_norm_{nullptr};
};
TORCH_MODULE(BertLayer);

}  // namespace

void SentenceEncoderConfig::validate() const {
  const std::string what = "sentence encoder: ";
  if (vocab_size < 1 || width < 1 || layers < 1 || heads < 1 || intermediate < 1 || max_positions < 2 ||
      token_types < 1)
    throw std::invalid_argument(what + "vocab_size, width, layers, heads, intermediate, token_types must be >= 1 "
                                "and max_positions >= 2");
  if (width % heads != 0)
    throw std::invalid_argument(what + "width " + std::to_string(width) + " is not a multiple of heads " +
                                std::to_string(heads));
  if (max_tokens < 2 || max_tokens > max_positions)
    throw std::invalid_argument(what + "max_tokens must be in [2, max_positions = " + std::to_string(max_positions) +
                                "], got " + std::to_string(max_tokens));
  if (!(layer_norm_eps > 0.0 && layer_norm_eps < 1.0))
    throw std::invalid_argument(what + "layer_norm_eps must be in (0, 1)");
  // all-MiniLM-L6-v2: 30,522 pieces, width 384, 6 layers, 12 heads, 1536, 512 positions (22.6 M parameters without the unused pooler).
  model_file::require_at_most(vocab_size, 250000, what + "vocab_size");
  model_file::require_at_most(width, 4096, what + "width");
  model_file::require_at_most(layers, 48, what + "layers");
  model_file::require_at_most(intermediate, 16384, what + "intermediate");
  model_file::require_at_most(max_positions, 8192, what + "max_positions");
  model_file::require_at_most(token_types, 16, what + "token_types");
  model_file::require_network_size(network_values(), "sentence encoder");
}

int64_t SentenceEncoderConfig::network_values() const {
  const int64_t d = width;
  const int64_t layer = 4 * (d * d + d) + 2 * d + (d * intermediate + intermediate) + (intermediate * d + d) + 2 * d;
  return (vocab_size + max_positions + token_types) * d + 2 * d + layers * layer;
}

nlohmann::json SentenceEncoderConfig::to_json() const {
  return {{"vocab_size", vocab_size},       {"width", width},
          {"layers", layers},               {"heads", heads},
          {"intermediate", intermediate},   {"max_positions", max_positions},
          {"token_types", token_types},     {"layer_norm_eps", layer_norm_eps},
          {"max_tokens", max_tokens}};
}

SentenceEncoderConfig SentenceEncoderConfig::from_json(const nlohmann::json& j) {
  const std::string what = "sentence encoder";
  SentenceEncoderConfig c;
  c.vocab_size = model_file::config_int(j, "vocab_size", what);
  c.width = model_file::config_int(j, "width", what);
  c.layers = model_file::config_int(j, "layers", what);
  c.heads = model_file::config_int(j, "heads", what);
  c.intermediate = model_file::config_int(j, "intermediate", what);
  c.max_positions = model_file::config_int(j, "max_positions", what);
  c.token_types = model_file::config_int(j, "token_types", what);
  c.max_tokens = model_file::config_int(j, "max_tokens", what);
  if (!j.contains("layer_norm_eps") || !j["layer_norm_eps"].is_number())
    throw std::runtime_error(what + ": config field \"layer_norm_eps\" is missing or not a number");
  c.layer_norm_eps = j["layer_norm_eps"].get<double>();
  c.validate();
  return c;
}

BertEncoderImpl::BertEncoderImpl(const SentenceEncoderConfig& config) : config_(config) {
  config_.validate();
  word_embeddings_ =
      register_buffer("word_embeddings", torch::zeros({config_.vocab_size, config_.width}, torch::kFloat16));
  position_embeddings_ =
      register_module("position_embeddings", torch::nn::Embedding(config_.max_positions, config_.width));
  token_type_embeddings_ =
      register_module("token_type_embeddings", torch::nn::Embedding(config_.token_types, config_.width));
  embedding_norm_ = register_module(
      "embedding_norm", torch::nn::LayerNorm(torch::nn::LayerNormOptions({config_.width}).eps(config_.layer_norm_eps)));
  layers_ = register_module("layers", torch::nn::ModuleList());
  for (int64_t i = 0; i < config_.layers; ++i) layers_->push_back(BertLayer(config_));
}

SentenceFeatures BertEncoderImpl::forward(const torch::Tensor& ids, const torch::Tensor& valid) {
  const int64_t s = ids.size(1);
  if (s > config_.max_positions)
    throw std::invalid_argument("sentence encoder: " + std::to_string(s) + " tokens, more than its " +
                                std::to_string(config_.max_positions) + " positions");
  // Every sentence is one segment: token type 0.
  const torch::Tensor words = word_embeddings_.index_select(0, ids.reshape(-1)).to(torch::kFloat32);
  torch::Tensor x = words.view({ids.size(0), s, config_.width}) +
                    position_embeddings_->weight.narrow(0, 0, s).unsqueeze(0) + token_type_embeddings_->weight[0];
  x = embedding_norm_(x);
  // Padding gets the most negative float as additive attention bias, as the reference's extended mask does.
  const torch::Tensor key_bias = torch::zeros(valid.sizes(), x.options())
                                     .masked_fill(valid.logical_not(), std::numeric_limits<float>::lowest())
                                     .view({ids.size(0), 1, 1, s});
  for (const auto& layer : *layers_) x = layer->as<BertLayer>()->forward(x, key_bias);
  const torch::Tensor weights = valid.to(x.scalar_type()).unsqueeze(-1);
  const torch::Tensor mean = (x * weights).sum(1) / weights.sum(1).clamp_min(1e-9);
  return {x, valid, torch::nn::functional::normalize(mean, torch::nn::functional::NormalizeFuncOptions().dim(1))};
}

SentenceEncoder::SentenceEncoder(SentenceEncoderConfig config, WordPieceTokenizer tokenizer, nlohmann::json manifest)
    : config_(config), tokenizer_(std::move(tokenizer)), manifest_(std::move(manifest)), network_(config_) {
  network_->eval();
  for (auto& p : network_->parameters()) p.set_requires_grad(false);
}

std::shared_ptr<SentenceEncoder> SentenceEncoder::load(const std::string& dir) {
  if (!fs::exists(fs::path(dir) / kManifest))
    throw std::runtime_error("no sentence encoder in " + dir + " (" + kManifest + " is missing); " + kInstall);
  nlohmann::json manifest = model_file::read_manifest(dir, kManifest, kFormat, kFormatVersion);
  if (!manifest.contains("config") || !manifest["config"].is_object())
    throw std::runtime_error((fs::path(dir) / kManifest).string() + " has no \"config\" object; " + kInstall + " again");
  SentenceEncoderConfig config = SentenceEncoderConfig::from_json(manifest["config"]);
  WordPieceTokenizer tokenizer = WordPieceTokenizer::from_vocab_file((fs::path(dir) / "vocab.txt").string());
  if (tokenizer.size() != config.vocab_size)
    throw std::runtime_error((fs::path(dir) / "vocab.txt").string() + " holds " + std::to_string(tokenizer.size()) +
                             " word pieces, the encoder's config " + std::to_string(config.vocab_size) +
                             ": they are not from the same model; " + kInstall + " again");
  const std::string weights = model_file::weights_path(dir, kManifest, manifest, "sentence_encoder.pt");
  if (!fs::exists(weights)) throw std::runtime_error("missing weight file " + weights + "; " + kInstall + " again");
  // Read before the network is built: the file's bytes are gone by then, so that the peak holds two copies of the
  // weights (stored and built), not three.
  model_file::TensorMap tensors = model_file::load_tensors(weights);
  std::shared_ptr<SentenceEncoder> encoder(new SentenceEncoder(config, std::move(tokenizer), std::move(manifest)));
  model_file::assign_module_tensors(*encoder->network_, tensors, weights);
  tensors.clear();
  // The stored copy was freed in blocks of a few MB, below glibc's mmap threshold: without a trim its 66 MB would stay
  // resident in the heap, doubling what the encoder adds to a process.
  malloc_trim(0);
  return encoder;
}

std::vector<int64_t> SentenceEncoder::token_ids(const std::string& sentence) const {
  return tokenizer_.encode(sentence, config_.max_tokens);
}

SentenceFeatures SentenceEncoder::encode(const std::vector<std::string>& sentences) const {
  std::vector<std::vector<int64_t>> ids;
  size_t longest = 0;
  for (const std::string& s : sentences) {
    ids.push_back(token_ids(s));
    longest = std::max(longest, ids.back().size());
  }
  const int64_t batch = static_cast<int64_t>(sentences.size()), length = static_cast<int64_t>(longest);
  if (batch == 0)
    return {torch::zeros({0, 0, config_.width}), torch::zeros({0, 0}, torch::kBool), torch::zeros({0, config_.width})};
  torch::Tensor packed = torch::full({batch, length}, tokenizer_.pad_id(), torch::kInt64);
  torch::Tensor valid = torch::zeros({batch, length}, torch::kBool);
  for (int64_t b = 0; b < batch; ++b) {
    const int64_t n = static_cast<int64_t>(ids[b].size());
    packed[b].narrow(0, 0, n).copy_(torch::tensor(ids[b], torch::kInt64));
    valid[b].narrow(0, 0, n).fill_(true);
  }
  torch::InferenceMode inference;
  SentenceFeatures features = network_->forward(packed, valid);
  features.ids = packed;
  return features;
}

}  // namespace moddm
