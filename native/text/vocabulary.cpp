#include "text/vocabulary.h"

#include <algorithm>
#include <map>
#include <stdexcept>

#include "text/tokenizer.h"

namespace moddm {
namespace {
constexpr int kMaxHypernymDepth = 2;
const char* kFormat = "moddm-vocabulary";
constexpr int kVersion = 1;
}  // namespace

Vocabulary::Vocabulary() {
  for (const char* special : {kPad, kUnknown, kStart, kEnd}) add(special, 0);
}

void Vocabulary::add(const std::string& word, int64_t count) {
  if (ids_.count(word)) throw std::runtime_error("vocabulary word '" + word + "' appears twice");
  ids_.emplace(word, static_cast<int64_t>(words_.size()));
  words_.push_back(word);
  counts_.push_back(count);
}

Vocabulary Vocabulary::build(const std::vector<std::string>& captions, int min_count) {
  if (min_count < 1) throw std::invalid_argument("vocabulary min_count must be >= 1, got " + std::to_string(min_count));
  std::map<std::string, int64_t> counts;
  for (const std::string& caption : captions)
    for (const std::string& token : tokenize_caption(caption)) ++counts[token];
  std::vector<std::pair<std::string, int64_t>> kept;
  for (const auto& [word, n] : counts)
    if (n >= min_count) kept.emplace_back(word, n);
  std::stable_sort(kept.begin(), kept.end(), [](const auto& a, const auto& b) { return a.second > b.second; });
  Vocabulary v;
  v.min_count_ = min_count;
  for (const auto& [word, n] : kept) v.add(word, n);
  return v;
}

int64_t Vocabulary::id(const std::string& word) const {
  const auto it = ids_.find(word);
  return it == ids_.end() ? -1 : it->second;
}

const std::string& Vocabulary::word(int64_t id) const {
  if (id < 0 || id >= size())
    throw std::out_of_range("vocabulary id " + std::to_string(id) + " outside [0, " + std::to_string(size()) + ")");
  return words_[id];
}

int64_t Vocabulary::count(const std::string& word) const {
  const int64_t i = id(word);
  return i < 0 ? 0 : counts_[i];
}

namespace {
// Regular inflections of a lemma ("jump" -> "jumps", "jumped", "jumping"; "wave" -> "waving"; "step" ->
// "stepped"), so that a vocabulary built from raw captions is matched through the lemma it shares.
std::vector<std::string> inflections(const std::string& lemma) {
  std::vector<std::string> out = {lemma, lemma + "s", lemma + "es", lemma + "ed", lemma + "d", lemma + "ing"};
  if (!lemma.empty()) {
    const char last = lemma.back();
    if (last == 'e') out.push_back(lemma.substr(0, lemma.size() - 1) + "ing");
    if (last == 'y') {
      out.push_back(lemma.substr(0, lemma.size() - 1) + "ies");
      out.push_back(lemma.substr(0, lemma.size() - 1) + "ied");
    }
    out.push_back(lemma + last + "ed");
    out.push_back(lemma + last + "ing");
  }
  return out;
}
}  // namespace

std::string Vocabulary::most_frequent(const std::vector<std::string>& lemmas, const std::string& token,
                                      const WordNetLexicon& lexicon) const {
  std::string best;
  int64_t best_count = -1;
  for (const std::string& lemma : lemmas)
    for (const std::string& form : inflections(lemma)) {
      if (form == token || !contains(form) || count(form) <= best_count) continue;
      // An inflected form counts only when WordNet takes it back to the lemma ("sings" is not "sing" + "s").
      bool same_lemma = form == lemma;
      for (PartOfSpeech pos : kAllPartsOfSpeech) {
        if (same_lemma) break;
        const auto bases = lexicon.base_forms(form, pos);
        same_lemma = std::find(bases.begin(), bases.end(), lemma) != bases.end();
      }
      if (same_lemma) {
        best = form;
        best_count = count(form);
      }
    }
  return best;
}

WordMapping Vocabulary::map_with_wordnet(const std::string& token, const WordNetLexicon& lexicon) const {
  // Readings of the token, the most frequent part of speech first.
  struct Reading {
    std::string lemma;
    PartOfSpeech pos;
    int tags;
  };
  std::vector<Reading> readings;
  for (PartOfSpeech pos : kAllPartsOfSpeech)
    for (const std::string& base : lexicon.base_forms(token, pos))
      readings.push_back({base, pos, lexicon.tag_count(base, pos)});
  std::stable_sort(readings.begin(), readings.end(), [](const Reading& a, const Reading& b) { return a.tags > b.tags; });

  std::vector<std::string> lemmas;
  for (const Reading& r : readings) lemmas.push_back(r.lemma);
  if (std::string w = most_frequent(lemmas, token, lexicon); !w.empty()) return {token, w, "lemma"};

  for (const Reading& r : readings)
    for (const auto& sense : lexicon.synonym_sets(r.lemma, r.pos))
      if (std::string w = most_frequent(sense, token, lexicon); !w.empty()) return {token, w, "synonym"};

  for (int depth = 1; depth <= kMaxHypernymDepth; ++depth)
    for (const Reading& r : readings)
      for (const auto& hypernym : lexicon.hypernym_sets(r.lemma, r.pos, depth))
        if (std::string w = most_frequent(hypernym, token, lexicon); !w.empty()) return {token, w, "hypernym"};
  return {};
}

Encoded Vocabulary::encode(const std::string& caption, const WordNetLexicon* lexicon) const {
  Encoded out;
  for (const std::string& token : tokenize_caption(caption)) {
    if (const int64_t i = id(token); i >= 0) {
      out.ids.push_back(i);
      continue;
    }
    WordMapping m = lexicon ? map_with_wordnet(token, *lexicon) : WordMapping{};
    if (m.how.empty()) m = {token, kUnknown, "unknown"};
    out.ids.push_back(id(m.mapped_to));
    out.mappings.push_back(std::move(m));
  }
  return out;
}

nlohmann::json Vocabulary::to_json() const {
  return {{"format", kFormat}, {"version", kVersion}, {"min_count", min_count_}, {"words", words_}, {"counts", counts_}};
}

Vocabulary Vocabulary::from_json(const nlohmann::json& j) {
  const auto fail = [](const std::string& what) {
    throw std::runtime_error("invalid vocabulary in model file: " + what +
                             "; the file is damaged or was not written by moddm");
  };
  if (!j.is_object() || j.value("format", "") != kFormat) fail("\"format\" is not \"moddm-vocabulary\"");
  if (!j.contains("version") || !j["version"].is_number_integer() || j["version"].get<int>() != kVersion)
    fail("unsupported \"version\" (this build reads version " + std::to_string(kVersion) + ")");
  if (!j.contains("words") || !j["words"].is_array()) fail("\"words\" is not an array");
  if (!j.contains("counts") || !j["counts"].is_array()) fail("\"counts\" is not an array");
  const auto& words = j["words"];
  const auto& counts = j["counts"];
  if (words.size() != counts.size())
    fail("\"words\" has " + std::to_string(words.size()) + " entries but \"counts\" " + std::to_string(counts.size()));
  const char* specials[] = {kPad, kUnknown, kStart, kEnd};
  if (words.size() < 4) fail("the special tokens are missing");
  for (int i = 0; i < 4; ++i)
    if (!words[i].is_string() || words[i].get<std::string>() != specials[i])
      fail(std::string("word ") + std::to_string(i) + " must be " + specials[i]);
  Vocabulary v;
  v.min_count_ = j.value("min_count", 1);
  for (size_t i = 4; i < words.size(); ++i) {
    if (!words[i].is_string() || words[i].get<std::string>().empty()) fail("word " + std::to_string(i) + " is not a non-empty string");
    if (!counts[i].is_number_integer() || counts[i].get<int64_t>() < 0) fail("count " + std::to_string(i) + " is not a count");
    const std::string w = words[i].get<std::string>();
    if (v.contains(w)) fail("word '" + w + "' appears twice");
    v.add(w, counts[i].get<int64_t>());
  }
  return v;
}

}  // namespace moddm
