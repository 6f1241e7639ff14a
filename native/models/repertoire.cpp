#include "models/repertoire.h"

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <map>
#include <regex>
#include <set>
#include <stdexcept>

#include "models/model_file.h"

namespace fs = std::filesystem;

namespace moddm {

namespace {

constexpr size_t kSuggestions = 3;
// A caption the report suggests lies where the model knows much: this many times min_support recordings near it
// (the Bandai-Namco captions have hundreds, most CMU ones 6 to 11; a lone cartwheel has 4).
constexpr int64_t kWellKnownFactor = 4;
constexpr int64_t kRowsPerChunk = 256;

std::string format_similarity(double s) {
  char buf[16];
  std::snprintf(buf, sizeof buf, "%.2f", s);
  return buf;
}

}  // namespace

std::string recording_of_clip(const std::string& clip_id) {
  static const std::regex parts("(_s[0-9]+)?(_w[0-9]+)?$");
  std::string id = std::regex_replace(clip_id, parts, "");
  if (id.size() > 1 && id[0] == 'M') id.erase(0, 1);
  return id;
}

std::vector<int64_t> Repertoire::support(const torch::Tensor& similarities) const {
  std::vector<int64_t> out;
  const auto near = similarities.ge(min_similarity_).contiguous();
  const auto rows = near.accessor<bool, 2>();
  for (int64_t r = 0; r < near.size(0); ++r) {
    std::set<int32_t> seen;
    for (int64_t c = 0; c < near.size(1); ++c)
      if (rows[r][c]) seen.insert(recording_[size_t(c)]);
    out.push_back(int64_t(seen.size()));
  }
  return out;
}

Repertoire Repertoire::build(const std::vector<std::string>& captions, const std::vector<std::string>& recordings,
                             const std::vector<double>& seconds, const CaptionFeatureTable& table,
                             double min_similarity, int64_t min_support) {
  if (captions.size() != recordings.size() || captions.size() != seconds.size() || captions.empty())
    throw std::invalid_argument("repertoire: needs one recording and length per caption and at least one caption");
  Repertoire r;
  r.min_similarity_ = min_similarity;
  r.min_support_ = min_support;
  std::map<std::string, int32_t> recording_index;
  std::map<std::pair<std::string, std::string>, size_t> entry_of_pair;
  std::vector<torch::Tensor> rows;
  for (size_t i = 0; i < captions.size(); ++i) {
    if (!(seconds[i] > 0.0)) throw std::invalid_argument("repertoire: the clip of \"" + captions[i] + "\" has no length");
    const auto [pair, added] = entry_of_pair.emplace(std::make_pair(captions[i], recordings[i]), r.captions_.size());
    if (!added) {
      double& longest = r.seconds_[pair->second];
      longest = std::max(longest, seconds[i]);
      continue;
    }
    const int64_t row = table.find(captions[i]);
    if (row < 0) throw std::invalid_argument("repertoire: the caption \"" + captions[i] + "\" was not encoded");
    r.captions_.push_back(captions[i]);
    r.recording_.push_back(recording_index.emplace(recordings[i], int32_t(recording_index.size())).first->second);
    r.seconds_.push_back(seconds[i]);
    rows.push_back(table[size_t(row)].sentence.to(torch::kFloat32));
  }
  r.recordings_ = int64_t(recording_index.size());
  r.sentences_ = torch::stack(rows);
  const int64_t n = r.sentences_.size(0);
  for (int64_t start = 0; start < n; start += kRowsPerChunk) {
    const int64_t count = std::min(kRowsPerChunk, n - start);
    for (int64_t s : r.support(torch::matmul(r.sentences_.narrow(0, start, count), r.sentences_.t())))
      r.well_known_.push_back(s >= kWellKnownFactor * min_support);
  }
  return r;
}

void Repertoire::save(const std::string& dir) const {
  // A repertoire read from a format-1 file has no clip lengths: it is written back as format 1.
  nlohmann::json m = {{"format", kFormat},
                      {"format_version", records_seconds() ? kFormatVersion : kOldestFormatVersion},
                      {"weights", kTensors},
                      {"min_similarity", min_similarity_},
                      {"min_support", min_support_},
                      {"recordings", recordings_},
                      {"captions", captions_},
                      {"caption_recording", recording_},
                      {"well_known", well_known_}};
  if (records_seconds()) m["caption_seconds"] = seconds_;
  fs::create_directories(dir);
  model_file::save_tensors((fs::path(dir) / kTensors).string(), {{"sentences", sentences_.to(torch::kHalf)}});
  model_file::write_manifest(dir, kManifest, m);
}

bool Repertoire::exists(const std::string& dir) { return fs::exists(fs::path(dir) / kManifest); }

Repertoire Repertoire::load(const std::string& dir) {
  const std::string path = (fs::path(dir) / kManifest).string();
  const nlohmann::json m = model_file::read_manifest(dir, kManifest, kFormat, kFormatVersion, kOldestFormatVersion);
  Repertoire r;
  const bool with_seconds = m.at("format_version").get<int>() >= 2;
  try {
    r.min_similarity_ = m.at("min_similarity").get<double>();
    r.min_support_ = m.at("min_support").get<int64_t>();
    r.recordings_ = m.at("recordings").get<int64_t>();
    r.captions_ = m.at("captions").get<std::vector<std::string>>();
    r.recording_ = m.at("caption_recording").get<std::vector<int32_t>>();
    r.well_known_ = m.at("well_known").get<std::vector<bool>>();
    if (with_seconds) r.seconds_ = m.at("caption_seconds").get<std::vector<double>>();
  } catch (const std::exception& e) {
    throw std::runtime_error(path + ": " + e.what() + "; rebuild it with `moddm model repertoire`");
  }
  const size_t n = r.captions_.size();
  if (n == 0 || r.recording_.size() != n || r.well_known_.size() != n || (with_seconds && r.seconds_.size() != n) ||
      !(r.min_similarity_ >= -1.0 && r.min_similarity_ <= 1.0) || r.min_support_ < 1)
    throw std::runtime_error(path + ": the captions, recordings, lengths and flags differ in number or the thresholds "
                             "are out of range; rebuild it with `moddm model repertoire`");
  for (double s : r.seconds_)
    if (!(s > 0.0)) throw std::runtime_error(path + ": a caption's clip length is not positive; rebuild it with `moddm model repertoire`");
  for (int32_t k : r.recording_)
    if (k < 0 || k >= r.recordings_) throw std::runtime_error(path + ": a caption's recording index is out of range");
  const std::string weights = model_file::weights_path(dir, kManifest, m, kTensors);
  const model_file::TensorMap tensors = model_file::load_tensors(weights);
  const auto it = tensors.find("sentences");
  if (it == tensors.end() || it->second.dim() != 2 || it->second.size(0) != int64_t(n))
    throw std::runtime_error(weights + ": needs \"sentences\" [" + std::to_string(n) + ", width]; rebuild it with `moddm model repertoire`");
  r.sentences_ = it->second.to(torch::kFloat32);
  return r;
}

RepertoireReport Repertoire::match(const std::string& clause, const torch::Tensor& sentence) const {
  if (sentence.dim() != 1 || sentence.size(0) != sentences_.size(1))
    throw std::invalid_argument("repertoire: the sentence embedding must be [" + std::to_string(sentences_.size(1)) + "]");
  const torch::Tensor similarity = torch::matmul(sentences_, sentence.to(torch::kFloat32));
  RepertoireReport report;
  report.min_similarity = min_similarity_;
  report.min_support = min_support_;
  report.similarity = similarity.max().item<double>();
  report.support = support(similarity.unsqueeze(0)).front();
  report.outside = report.support < min_support_;
  if (records_seconds()) {
    std::vector<double> near;
    const auto sims = similarity.accessor<float, 1>();
    for (size_t c = 0; c < seconds_.size(); ++c)
      if (sims[int64_t(c)] >= min_similarity_) near.push_back(seconds_[c]);
    if (!near.empty()) {
      std::nth_element(near.begin(), near.begin() + near.size() / 2, near.end());
      report.clip_seconds = near[near.size() / 2];
    }
  }
  const torch::Tensor order = similarity.argsort(0, /*descending=*/true);
  // The well-known captions nearest the clause; the nearest of all where the repertoire has none well known.
  const auto suggest = [&](bool well_known_only) {
    std::set<std::string> named;
    for (int64_t k = 0; k < order.size(0) && report.nearest.size() < kSuggestions; ++k) {
      const size_t c = size_t(order[k].item<int64_t>());
      if ((well_known_[c] || !well_known_only) && named.insert(captions_[c]).second) report.nearest.push_back(captions_[c]);
    }
  };
  suggest(/*well_known_only=*/true);
  if (report.nearest.empty()) suggest(/*well_known_only=*/false);
  if (report.outside) {
    std::string nearest;
    for (const std::string& n : report.nearest) nearest += (nearest.empty() ? "\"" : ", \"") + n + "\"";
    report.message = "\"" + clause + "\" is outside what this model knows (training recordings with a caption near it: " +
                     std::to_string(report.support) + ", it needs " + std::to_string(min_support_) +
                     "; nearest caption similarity " + format_similarity(report.similarity) +
                     "), so it will make some other motion. Nearest things it can do: " + nearest;
  }
  return report;
}

double Repertoire::outside_share(const torch::Tensor& sentences) const {
  if (sentences.size(0) == 0) return 0.0;
  int64_t outside = 0;
  const torch::Tensor s = sentences.to(torch::kFloat32);
  for (int64_t start = 0; start < s.size(0); start += kRowsPerChunk) {
    const int64_t count = std::min(kRowsPerChunk, s.size(0) - start);
    for (int64_t support_of_row : support(torch::matmul(s.narrow(0, start, count), sentences_.t())))
      outside += support_of_row < min_support_;
  }
  return double(outside) / double(s.size(0));
}

}  // namespace moddm
