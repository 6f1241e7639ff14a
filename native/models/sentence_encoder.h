// A frozen pretrained sentence encoder run natively: the BERT encoder of all-MiniLM-L6-v2 (post-LayerNorm
// transformer, learned absolute positions, token type 0, GELU with erf) behind the uncased WordPiece tokenizer.
// It gives the last layer's features of every token and the sentence embedding of sentence-transformers (the
// token features mean-pooled over the real tokens, then L2-normalised). Inference only.
//
// Its directory (written by scripts/fetch_text_encoder.py): sentence_encoder.json (format
// "moddm-sentence-encoder": config, source and licence), sentence_encoder.pt (named tensors: the embedding tables stored as
// float16, the layers as float32; computed in float32) and vocab.txt.
#pragma once
#include <torch/torch.h>

#include <cstdint>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "text/wordpiece_tokenizer.h"

namespace moddm {

struct SentenceEncoderConfig {
  int64_t vocab_size = 30522;
  int64_t width = 384;
  int64_t layers = 6;
  int64_t heads = 12;
  int64_t intermediate = 1536;
  int64_t max_positions = 512;
  int64_t token_types = 2;
  double layer_norm_eps = 1e-12;
  int64_t max_tokens = 256;  // [CLS] + word pieces + [SEP]; longer sentences are cut, as sentence-transformers does

  // Throws std::invalid_argument naming the field that is out of range.
  void validate() const;
  int64_t network_values() const;
  nlohmann::json to_json() const;
  static SentenceEncoderConfig from_json(const nlohmann::json& j);
};

// Last-layer features [B, S, width] of each token ([CLS] and [SEP] included), which of them are real tokens
// ([B, S] bool; the rest is padding), the sentence embeddings [B, width], of unit length, and, from
// SentenceEncoder::encode, the token ids [B, S] (int64, padded with [PAD]).
struct SentenceFeatures {
  torch::Tensor tokens, valid, sentences, ids;
};

// The network. Tensor names: word_embeddings (a float16 buffer), position_embeddings, token_type_embeddings,
// embedding_norm, layers.N.{query,key,value,attention_output,attention_norm,intermediate,output,output_norm}.
class BertEncoderImpl : public torch::nn::Module {
 public:
  explicit BertEncoderImpl(const SentenceEncoderConfig& config);
  // ids [B, S] int64 (padding anywhere valid is false), valid [B, S] bool.
  SentenceFeatures forward(const torch::Tensor& ids, const torch::Tensor& valid);

 private:
  SentenceEncoderConfig config_;
  // Half of the parameters: kept in float16 (23 MB less memory) and converted row by row as they are read, which
  // gives the same values as converting the whole table.
  torch::Tensor word_embeddings_;
  torch::nn::Embedding position_embeddings_{nullptr}, token_type_embeddings_{nullptr};
  torch::nn::LayerNorm embedding_norm_{nullptr};
  torch::nn::ModuleList layers_{nullptr};
};
TORCH_MODULE(BertEncoder);

class SentenceEncoder {
 public:
  static constexpr const char* kManifest = "sentence_encoder.json";
  static constexpr const char* kFormat = "moddm-sentence-encoder";
  static constexpr int kFormatVersion = 1;

  // Reads the directory described above. Throws std::runtime_error saying which file is missing or wrong and how
  // to install the encoder again.
  static std::shared_ptr<SentenceEncoder> load(const std::string& dir);

  // Token ids of each sentence ([CLS] ... [SEP], cut to config().max_tokens).
  std::vector<int64_t> token_ids(const std::string& sentence) const;
  // The sentences encoded as one padded batch.
  SentenceFeatures encode(const std::vector<std::string>& sentences) const;

  const SentenceEncoderConfig& config() const { return config_; }
  const WordPieceTokenizer& tokenizer() const { return tokenizer_; }
  // The manifest's "source" (package, version, hashes) and "license" fields.
  const nlohmann::json& manifest() const { return manifest_; }

 private:
  SentenceEncoder(SentenceEncoderConfig config, WordPieceTokenizer tokenizer, nlohmann::json manifest);

  SentenceEncoderConfig config_;
  WordPieceTokenizer tokenizer_;
  nlohmann::json manifest_;
  mutable BertEncoder network_{nullptr};
};

}  // namespace moddm
