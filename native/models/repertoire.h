// What a model that reads sentences was trained on, to tell a prompt it knows from one far from everything it saw
// ("does a cartwheel" when a single recording had one): the sentence embeddings of its distinct training captions
// and the recording each came from, with the length of the clip it describes. A clause is within the repertoire
// when at least min_support recordings have a caption at least min_similarity near it; the defaults were chosen on
// the validation captions of Bandai-Namco + CMU x HumanML3D (docs/RESULTS.md, "What the model knows"). The clips
// near a clause say how long the model saw its motion last (a run 3 s, a wave 7 s). Stored beside the model as
// repertoire.json (format, thresholds, captions, recordings, seconds) and repertoire.pt (the embeddings, float16);
// format version 1 has no seconds.
#pragma once
#include <torch/torch.h>

#include <cstdint>
#include <string>
#include <vector>

#include "models/sentence_condition.h"
#include "text/coverage.h"

namespace moddm {

// The recording a prepared clip comes from: its id without the mirrored copy's "M" and the "_s<n>" / "_w<n>"
// parts moddm prepare appends for caption spans and windows.
std::string recording_of_clip(const std::string& clip_id);

class Repertoire {
 public:
  static constexpr const char* kManifest = "repertoire.json";
  static constexpr const char* kTensors = "repertoire.pt";
  static constexpr const char* kFormat = "moddm-repertoire";
  static constexpr int kFormatVersion = 2;
  static constexpr int kOldestFormatVersion = 1;
  static constexpr double kDefaultMinSimilarity = 0.55;
  static constexpr int64_t kDefaultMinSupport = 5;

  Repertoire() = default;
  // Captions with the recording each describes and the seconds of its clip (parallel lists; a repeated caption and
  // recording pair counts once, with its longest clip) and their features in `table`.
  static Repertoire build(const std::vector<std::string>& captions, const std::vector<std::string>& recordings,
                          const std::vector<double>& seconds, const CaptionFeatureTable& table,
                          double min_similarity = kDefaultMinSimilarity, int64_t min_support = kDefaultMinSupport);
  void save(const std::string& dir) const;
  // Throws std::runtime_error naming the file and what is wrong.
  static Repertoire load(const std::string& dir);
  static bool exists(const std::string& dir);

  // The report of one clause from its sentence embedding [width], with the lengths of the clips whose captions
  // are at least min_similarity near it (0 for a version 1 repertoire or none that near).
  RepertoireReport match(const std::string& clause, const torch::Tensor& sentence) const;
  // Share of `sentences` [N, width] that match() would call outside.
  double outside_share(const torch::Tensor& sentences) const;

  size_t size() const { return captions_.size(); }
  bool records_seconds() const { return !seconds_.empty(); }
  double min_similarity() const { return min_similarity_; }
  int64_t min_support() const { return min_support_; }

 private:
  // Recordings with a caption at least min_similarity near each row of `similarities` [R, N].
  std::vector<int64_t> support(const torch::Tensor& similarities) const;

  std::vector<std::string> captions_;
  std::vector<int32_t> recording_;   // per caption, an index into the distinct recordings
  std::vector<bool> well_known_;     // per caption: in a well-covered part of the repertoire (what the report suggests)
  std::vector<double> seconds_;      // per caption: its clip's length (empty: version 1)
  torch::Tensor sentences_;          // [N, width] float32, unit rows
  int64_t recordings_ = 0;
  double min_similarity_ = kDefaultMinSimilarity;
  int64_t min_support_ = kDefaultMinSupport;
};

}  // namespace moddm
