#include "models/sentence_condition.h"

#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <stdexcept>
#include <unordered_set>

#include "models/model_file.h"

namespace fs = std::filesystem;

namespace moddm {

void SentenceConditionConfig::validate() const {
  const std::string what = "sentence condition";
  if (encoder_model.empty()) throw std::invalid_argument(what + ": names no encoder model");
  if (encoder_width < 1 || width < 1 || max_tokens < 3 || null_tokens < 1)
    throw std::invalid_argument(what + ": encoder_width, width and null_tokens must be >= 1 and max_tokens >= 3");
  // heads only shape the layers: a model without them (every one written before they existed) may have any width.
  if (layers < 0 || heads < 1 || (layers > 0 && width % heads != 0))
    throw std::invalid_argument(what + ": layers must be >= 0 and width a multiple of heads, got layers " +
                                std::to_string(layers) + ", width " + std::to_string(width) + ", heads " +
                                std::to_string(heads));
  if (!(dropout >= 0.0 && dropout < 1.0)) throw std::invalid_argument(what + ": dropout must be in [0, 1)");
  if (!(lexicon_dropout >= 0.0 && lexicon_dropout < 1.0))
    throw std::invalid_argument(what + ": lexicon dropout must be in [0, 1)");
  for (size_t i = 0; i < lexicon.size(); ++i)
    if (lexicon[i] < 0 || (i > 0 && lexicon[i] <= lexicon[i - 1]))
      throw std::invalid_argument(what + ": the lexicon's word-piece ids must be >= 0 and ascending, without repeats");
  model_file::require_at_most(int64_t(lexicon.size()), 1 << 20, what + ": lexicon size");
  model_file::require_at_most(encoder_width, 4096, what + ": encoder_width");
  model_file::require_at_most(width, 1024, what + ": width");
  model_file::require_at_most(max_tokens, 512, what + ": max_tokens");
  model_file::require_at_most(null_tokens, 64, what + ": null_tokens");
  model_file::require_at_most(layers, 24, what + ": layers");
  model_file::require_at_most(heads, 64, what + ": heads");
  model_file::require_network_size(network_values(), what);
}

int64_t SentenceConditionConfig::network_values() const {
  const int64_t lexicon_rows = lexicon.empty() ? 0 : int64_t(lexicon.size()) + 1;
  return 2 * (encoder_width * width + width) + 2 * width + EncoderLayers::values(layers, width) +
         lexicon_rows * width + null_tokens * width;
}

nlohmann::json SentenceConditionConfig::to_json() const {
  return {{"encoder", {{"model", encoder_model}, {"safetensors_sha256", encoder_sha256}, {"width", encoder_width}}},
          {"width", width},
          {"max_tokens", max_tokens},
          {"null_tokens", null_tokens},
          {"layers", layers},
          {"heads", heads},
          {"dropout", dropout},
          {"lexicon", {{"pieces", lexicon}, {"dropout", lexicon_dropout}}}};
}

SentenceConditionConfig SentenceConditionConfig::from_json(const nlohmann::json& j) {
  const std::string what = "sentence condition";
  if (!j.is_object() || !j.contains("encoder") || !j["encoder"].is_object())
    throw std::runtime_error(what + ": needs an \"encoder\" object naming the sentence encoder");
  const nlohmann::json& e = j["encoder"];
  SentenceConditionConfig c;
  if (!e.contains("model") || !e["model"].is_string())
    throw std::runtime_error(what + ": \"encoder\".\"model\" is missing or not a string");
  c.encoder_model = e["model"].get<std::string>();
  c.encoder_sha256 = e.value("safetensors_sha256", "");
  c.encoder_width = model_file::config_int(e, "width", what + " encoder");
  c.width = model_file::config_int(j, "width", what);
  c.max_tokens = model_file::config_int(j, "max_tokens", what);
  c.null_tokens = model_file::config_int(j, "null_tokens", what);
  // Models written before the condition had layers of its own have none.
  if (j.contains("layers")) c.layers = model_file::config_int(j, "layers", what);
  if (j.contains("heads")) c.heads = model_file::config_int(j, "heads", what);
  c.dropout = j.value("dropout", 0.0);
  if (j.contains("lexicon")) {
    const nlohmann::json& l = j["lexicon"];
    if (!l.is_object() || !l.contains("pieces") || !l["pieces"].is_array())
      throw std::runtime_error(what + ": \"lexicon\" must be an object with a \"pieces\" array of word-piece ids");
    for (const nlohmann::json& id : l["pieces"]) {
      if (!id.is_number_integer()) throw std::runtime_error(what + ": \"lexicon\".\"pieces\" holds a non-integer");
      c.lexicon.push_back(id.get<int64_t>());
    }
    c.lexicon_dropout = l.value("dropout", 0.0);
  }
  c.validate();
  return c;
}

void SentenceConditionConfig::describe_encoder(const SentenceEncoder& encoder) {
  const nlohmann::json source = encoder.manifest().value("source", nlohmann::json::object());
  encoder_model = source.value("model", std::string("unnamed"));
  encoder_sha256 = source.value("safetensors_sha256", std::string());
  encoder_width = encoder.config().width;
}

void SentenceConditionConfig::check_encoder(const SentenceEncoder& encoder, const std::string& model_path) const {
  SentenceConditionConfig found = *this;
  found.describe_encoder(encoder);
  if (found.encoder_model != encoder_model || found.encoder_width != encoder_width ||
      (!encoder_sha256.empty() && found.encoder_sha256 != encoder_sha256))
    throw std::runtime_error(model_path + " was trained with the sentence encoder " + encoder_model + " (weights " +
                             (encoder_sha256.empty() ? "unhashed" : encoder_sha256.substr(0, 12)) + ", width " +
                             std::to_string(encoder_width) + ") but the one found is " + found.encoder_model +
                             " (weights " + found.encoder_sha256.substr(0, 12) + ", width " +
                             std::to_string(found.encoder_width) +
                             "); install the right one with scripts/fetch_text_encoder.py or point MODDM_TEXT_ENCODER at it");
  if (!lexicon.empty() && lexicon.back() >= encoder.config().vocab_size)
    throw std::runtime_error(model_path + ": its lexicon names word piece " + std::to_string(lexicon.back()) +
                             " but the encoder's vocabulary has " + std::to_string(encoder.config().vocab_size) +
                             "; the model file is damaged or was written for another encoder");
}

std::vector<CaptionFeatures> encode_captions(const SentenceEncoder& encoder, const std::vector<std::string>& sentences,
                                             int64_t max_tokens) {
  std::vector<CaptionFeatures> out;
  if (sentences.empty()) return out;
  const SentenceFeatures f = encoder.encode(sentences);
  for (size_t i = 0; i < sentences.size(); ++i) {
    const int64_t real = std::min<int64_t>(f.valid[int64_t(i)].sum().item<int64_t>(), max_tokens);
    // Copies made outside inference mode, so that training can differentiate through what reads them.
    out.push_back({f.tokens[int64_t(i)].narrow(0, 0, real).to(torch::kHalf).clone(),
                   f.ids[int64_t(i)].narrow(0, 0, real).clone(), f.sentences[int64_t(i)].to(torch::kHalf).clone()});
  }
  return out;
}

CaptionFeatureTable CaptionFeatureTable::encode(const SentenceEncoder& encoder, const std::vector<std::string>& texts,
                                                int64_t max_tokens, const ProgressFn& progress) {
  CaptionFeatureTable table;
  std::vector<std::string> distinct;
  for (const std::string& text : texts)
    if (table.index_.emplace(text, int64_t(distinct.size())).second) distinct.push_back(text);
  // Batches of captions of similar length pad little.
  constexpr size_t kBatch = 32;
  table.rows_.resize(distinct.size());
  for (size_t start = 0; start < distinct.size(); start += kBatch) {
    const size_t end = std::min(distinct.size(), start + kBatch);
    std::vector<std::string> batch(distinct.begin() + long(start), distinct.begin() + long(end));
    std::vector<CaptionFeatures> encoded = encode_captions(encoder, batch, max_tokens);
    for (size_t i = start; i < end; ++i) table.rows_[i] = std::move(encoded[i - start]);
    report_progress(progress, int64_t(end), int64_t(distinct.size()), "encoding captions");
  }
  return table;
}

int64_t CaptionFeatureTable::find(const std::string& text) const {
  auto it = index_.find(text);
  return it == index_.end() ? -1 : it->second;
}

std::vector<int64_t> caption_lexicon(const SentenceEncoder& encoder, const std::vector<std::string>& captions,
                                     int64_t min_captions) {
  std::unordered_set<std::string> seen;
  std::unordered_map<int64_t, int64_t> captions_with;
  for (const std::string& caption : captions) {
    if (!seen.insert(caption).second) continue;
    std::vector<int64_t> ids = encoder.token_ids(caption);
    if (ids.size() < 2) continue;
    std::sort(ids.begin() + 1, ids.end() - 1);
    const auto pieces_end = std::unique(ids.begin() + 1, ids.end() - 1);
    for (auto it = ids.begin() + 1; it != pieces_end; ++it) ++captions_with[*it];
  }
  std::vector<int64_t> lexicon;
  for (const auto& [id, n] : captions_with)
    if (n >= min_captions) lexicon.push_back(id);
  std::sort(lexicon.begin(), lexicon.end());
  return lexicon;
}

SentenceConditionImpl::SentenceConditionImpl(const SentenceConditionConfig& config) : config_(config) {
  config_.validate();
  tokens_ = register_module("tokens", torch::nn::Linear(config_.encoder_width, config_.width));
  sentence_ = register_module("sentence", torch::nn::Linear(config_.encoder_width, config_.width));
  norm_ = register_module("norm", torch::nn::LayerNorm(torch::nn::LayerNormOptions({config_.width})));
  layers_ = EncoderLayers(*this, config_.layers, config_.width, config_.heads, config_.dropout);
  if (!config_.lexicon.empty()) {
    const int64_t rows = int64_t(config_.lexicon.size()) + 1;
    lexicon_ = register_module(
        "lexicon", torch::nn::Embedding(torch::nn::EmbeddingOptions(rows, config_.width).padding_idx(0)));
    // Offsets start at zero: a new lexicon reads every caption as the frozen features do.
    torch::NoGradGuard no_grad;
    lexicon_->weight.zero_();
    for (size_t i = 0; i < config_.lexicon.size(); ++i) lexicon_rows_.emplace(config_.lexicon[i], int64_t(i) + 1);
  }
  null_ = register_parameter("null_condition", torch::randn({config_.null_tokens, config_.width}) * 0.02);
}

TextCondition SentenceConditionImpl::null_condition(int64_t batch) const {
  return {null_.unsqueeze(0).expand({batch, -1, -1}), torch::ones({batch, config_.null_tokens}, torch::kBool)};
}

TextCondition SentenceConditionImpl::forward(const std::vector<const CaptionFeatures*>& captions,
                                             const std::vector<bool>& drop) {
  const int64_t B = int64_t(captions.size());
  std::vector<bool> null_row(captions.size());
  int64_t longest = 0;
  for (size_t b = 0; b < size_t(B); ++b) {
    null_row[b] = captions[b] == nullptr || (!drop.empty() && drop[b]);
    if (!null_row[b]) longest = std::max(longest, captions[b]->tokens.size(0));
  }
  TextCondition null = null_condition(B);
  if (longest == 0) return null;
  // Position 0: the sentence embedding; then the caption's tokens. Null rows hold zeros until replaced.
  auto tokens = torch::zeros({B, longest, config_.encoder_width});
  auto sentences = torch::zeros({B, config_.encoder_width});
  auto valid = torch::zeros({B, longest + 1}, torch::kBool);
  valid.narrow(1, 0, 1).fill_(true);
  auto use_null = torch::zeros({B}, torch::kBool);
  std::vector<int64_t> lexicon_rows(size_t(B * longest), 0);
  for (int64_t b = 0; b < B; ++b) {
    if (null_row[size_t(b)]) {
      use_null[b] = true;
      continue;
    }
    const CaptionFeatures& c = *captions[size_t(b)];
    const int64_t n = c.tokens.size(0);
    tokens[b].narrow(0, 0, n).copy_(c.tokens);
    sentences[b].copy_(c.sentence);
    valid[b].narrow(0, 1, n).fill_(true);
    if (lexicon_) {
      const auto ids = c.ids.accessor<int64_t, 1>();
      for (int64_t i = 0; i < n; ++i) {
        const auto row = lexicon_rows_.find(ids[i]);
        if (row != lexicon_rows_.end()) lexicon_rows[size_t(b * longest + i)] = row->second;
      }
    }
  }
  torch::Tensor token_features = tokens_(tokens);
  if (lexicon_) {
    torch::Tensor rows = torch::tensor(lexicon_rows, torch::kInt64).view({B, longest});
    // Dropped pieces teach the denoiser to read a caption whose words it has no offset for.
    if (is_training() && config_.lexicon_dropout > 0)
      rows = rows * (torch::rand({B, longest}) >= config_.lexicon_dropout).to(torch::kInt64);
    token_features = token_features + lexicon_(rows);
  }
  auto features =
      norm_(layers_.forward(torch::cat({sentence_(sentences).unsqueeze(1), token_features}, 1), valid));
  return select_conditions({features, valid}, null, use_null);
}

std::string find_text_encoder(const std::string& model_dir) {
  std::vector<std::string> tried;
  auto holds_encoder = [&](const fs::path& dir) {
    tried.push_back(dir.string());
    return fs::exists(dir / SentenceEncoder::kManifest);
  };
  if (const char* env = std::getenv("MODDM_TEXT_ENCODER"); env && *env) {
    if (holds_encoder(env)) return env;
    throw std::runtime_error(std::string("MODDM_TEXT_ENCODER=") + env + " holds no " + SentenceEncoder::kManifest +
                             "; point it at a directory written by scripts/fetch_text_encoder.py");
  }
  const fs::path model = fs::absolute(model_dir);
  for (const fs::path& candidate : {model / "text_encoder", model.parent_path() / "text_encoder"})
    if (holds_encoder(candidate)) return candidate.string();
  const std::string shipped = model_file::shipped_model_dir("text_encoder", SentenceEncoder::kManifest);
  if (!shipped.empty()) return shipped;
  std::string where;
  for (const std::string& t : tried) where += (where.empty() ? "" : ", ") + t;
  throw std::runtime_error(model_dir + " reads text through a pretrained sentence encoder, which is not installed (looked in " +
                           where + " and the source tree's models/text_encoder); install it with "
                           "scripts/fetch_text_encoder.py or set MODDM_TEXT_ENCODER to its directory");
}

}  // namespace moddm
