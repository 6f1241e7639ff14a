// The diffusion's condition read from a frozen pretrained sentence encoder (models/sentence_encoder.h): the
// encoder's last-layer token features and its pooled, normalised sentence embedding, projected to the width the
// denoiser cross-attends to. The sentence embedding becomes the first context position, the token features the
// rest; optional trainable transformer layers then read them together, so that the condition can weigh the words
// that tell motions apart ("left" against "right") over what the frozen sentence embedding holds. An optional
// lexicon gives each word piece of the training captions a trainable offset on its projected features, the
// word-level capacity of a learned vocabulary (v3's) over the encoder's generality. A learned null
// sequence stands for a dropped caption (classifier-free guidance). The encoder stays frozen, so training encodes
// each caption once (CaptionFeatureTable).
#pragma once
#include <torch/torch.h>

#include <cstdint>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <unordered_map>
#include <vector>

#include "models/sentence_encoder.h"
#include "models/text_encoder.h"
#include "motion/progress.h"

namespace moddm {

struct SentenceConditionConfig {
  // The encoder the model was trained with, as its sentence_encoder.json names it ("source"."model" and the
  // weights' hash): a model only runs with that encoder.
  std::string encoder_model = "sentence-transformers/all-MiniLM-L6-v2";
  std::string encoder_sha256;
  int64_t encoder_width = 384;
  int64_t width = 256;       // the context width the denoiser attends to
  int64_t max_tokens = 64;   // encoder tokens of a caption kept ([CLS] ... [SEP]); longer captions are cut
  int64_t null_tokens = 4;   // length of the learned null-condition sequence
  int64_t layers = 0;        // trainable encoder layers over the projected features (models before them have none)
  int64_t heads = 4;
  double dropout = 0.0;
  // Encoder word-piece ids with a trainable offset, ascending (models before the lexicon have none). A piece outside
  // it, as in a sentence nobody trained on, is read through the frozen features alone.
  std::vector<int64_t> lexicon;
  double lexicon_dropout = 0.0;  // share of training caption pieces read without their offset

  void validate() const;
  int64_t network_values() const;
  nlohmann::json to_json() const;
  static SentenceConditionConfig from_json(const nlohmann::json& j);
  // This config's encoder fields taken from an encoder directory's manifest and config.
  void describe_encoder(const SentenceEncoder& encoder);
  // Throws std::runtime_error when `encoder` is not the one the model was trained with.
  void check_encoder(const SentenceEncoder& encoder, const std::string& model_path) const;
};

// One caption through the encoder: its real tokens' features [S, encoder_width], their word-piece ids [S] (int64)
// and its sentence embedding [encoder_width]; the features float16 (the table of a training set is held in memory).
struct CaptionFeatures {
  torch::Tensor tokens, ids, sentence;
};

// Every distinct caption of a set, encoded once.
class CaptionFeatureTable {
 public:
  CaptionFeatureTable() = default;
  // Encodes the distinct texts in batches; progress counts captions.
  static CaptionFeatureTable encode(const SentenceEncoder& encoder, const std::vector<std::string>& texts,
                                    int64_t max_tokens, const ProgressFn& progress = {});
  // The row of `text`, -1 when the table lacks it.
  int64_t find(const std::string& text) const;
  const CaptionFeatures& operator[](size_t row) const { return rows_.at(row); }
  size_t size() const { return rows_.size(); }

 private:
  std::vector<CaptionFeatures> rows_;
  std::unordered_map<std::string, int64_t> index_;
};

// Encodes `sentences` and keeps each one's features as CaptionFeatures (what generation conditions on).
std::vector<CaptionFeatures> encode_captions(const SentenceEncoder& encoder, const std::vector<std::string>& sentences,
                                             int64_t max_tokens);

// The word pieces (ids, ascending) of at least `min_captions` of `captions`, [CLS] and [SEP] left out: a lexicon.
std::vector<int64_t> caption_lexicon(const SentenceEncoder& encoder, const std::vector<std::string>& captions,
                                     int64_t min_captions);

class SentenceConditionImpl : public torch::nn::Module {
 public:
  explicit SentenceConditionImpl(const SentenceConditionConfig& config);
  // One row per caption; nullptr (or a caption under drop[b]) gives the null condition.
  TextCondition forward(const std::vector<const CaptionFeatures*>& captions, const std::vector<bool>& drop = {});
  TextCondition null_condition(int64_t batch) const;
  const SentenceConditionConfig& config() const { return config_; }

 private:
  SentenceConditionConfig config_;
  torch::nn::Linear tokens_{nullptr}, sentence_{nullptr};
  torch::nn::LayerNorm norm_{nullptr};
  EncoderLayers layers_;
  torch::nn::Embedding lexicon_{nullptr};  // row 0: pieces outside the lexicon, kept at zero
  std::unordered_map<int64_t, int64_t> lexicon_rows_;
  torch::Tensor null_;  // [null_tokens, width]
};
TORCH_MODULE(SentenceCondition);

// The sentence encoder directory for a model directory: $MODDM_TEXT_ENCODER, else <model>/text_encoder, else a
// text_encoder directory beside the model directory, else <source tree>/models/text_encoder. Throws
// std::runtime_error listing where it looked and how to install the encoder.
std::string find_text_encoder(const std::string& model_dir);

}  // namespace moddm
