#include "text/vocabulary.h"

#include <algorithm>
#include <cctype>
#include <limits>
#include <map>
#include <stdexcept>

#include "text/pos_tagger.h"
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

Vocabulary Vocabulary::extended(const std::vector<std::string>& captions, int min_count) const {
  if (min_count < 1) throw std::invalid_argument("vocabulary min_count must be >= 1, got " + std::to_string(min_count));
  const Vocabulary fresh = build(captions, 1);
  Vocabulary v = *this;
  // Existing words count their occurrences in these captions from now on, however rare.
  for (int64_t i = 0; i < v.size(); ++i) v.counts_[i] = fresh.count(v.words_[i]);
  for (int64_t i = 0; i < fresh.size(); ++i)
    if (fresh.counts_[i] >= min_count && !v.contains(fresh.words_[i])) v.add(fresh.words_[i], fresh.counts_[i]);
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

// Determiners, pronouns, conjunctions and interjections carry no movement: no word is read as one ("hi" is not
// the plural "his"). Directions ("up", "down") and numbers stay possible readings.
bool is_function_word(const std::string& word) {
  const std::string tag = closed_class_tag(word);
  return !tag.empty() && tag != "ADP" && tag != "ADV" && tag != "ADJ" && tag != "NUM";
}
}  // namespace

std::string Vocabulary::most_frequent(const std::vector<std::string>& lemmas, const std::string& token,
                                      const WordNetLexicon& lexicon) const {
  std::string best;
  int64_t best_count = -1;
  for (const std::string& lemma : lemmas)
    for (const std::string& form : inflections(lemma)) {
      if (form == token || !contains(form) || count(form) <= best_count || is_function_word(form)) continue;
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
  // Irregular forms ("feet" for "foot", "ran" for "run"): vocabulary words WordNet takes back to a lemma.
  for (size_t i = 4; i < words_.size(); ++i) {
    const std::string& form = words_[i];
    if (form == token || counts_[i] <= best_count || !is_alphabetic_token(form) || is_function_word(form)) continue;
    bool irregular = false;
    for (PartOfSpeech pos : kAllPartsOfSpeech) {
      for (const std::string& base : lexicon.base_forms(form, pos))
        if (base != form && std::find(lemmas.begin(), lemmas.end(), base) != lemmas.end()) irregular = true;
      if (irregular) break;
    }
    if (irregular) {
      best = form;
      best_count = counts_[i];
    }
  }
  return best;
}

namespace {
// The WordNet part of speech a caption's tag allows: one for an open-class tag, none for a closed-class one,
// all for an unknown tag ("").
std::vector<PartOfSpeech> parts_of_speech(const std::string& tag) {
  if (tag.empty()) return {kAllPartsOfSpeech.begin(), kAllPartsOfSpeech.end()};
  if (tag == "NOUN") return {PartOfSpeech::Noun};
  if (tag == "VERB") return {PartOfSpeech::Verb};
  if (tag == "ADJ") return {PartOfSpeech::Adjective};
  if (tag == "ADV") return {PartOfSpeech::Adverb};
  return {};
}

bool is_punctuation_token(const std::string& token) {
  if (token.empty()) return false;
  for (char c : token)
    if (!std::ispunct(static_cast<unsigned char>(c))) return false;
  return true;
}
}  // namespace

WordMapping Vocabulary::map_with_wordnet(const std::string& token, const std::string& tag,
                                         const WordNetLexicon& lexicon) const {
  // An interjection ("hello", "okay") is left alone: whatever WordNet lists for it ("hi" as Hawaii) is unrelated.
  if (closed_class_tag(token) == "INTJ") return {};
  // Readings of the token, the most frequent part of speech first.
  struct Reading {
    std::string lemma;
    PartOfSpeech pos;
    int tags;
  };
  std::vector<Reading> all, readings;
  for (PartOfSpeech pos : kAllPartsOfSpeech)
    for (const std::string& base : lexicon.base_forms(token, pos))
      all.push_back({base, pos, lexicon.tag_count(base, pos)});
  std::stable_sort(all.begin(), all.end(), [](const Reading& a, const Reading& b) { return a.tags > b.tags; });
  const std::vector<PartOfSpeech> allowed = parts_of_speech(tag);
  for (const Reading& r : all)
    if (std::find(allowed.begin(), allowed.end(), r.pos) != allowed.end()) readings.push_back(r);

  // The same word in another form is safe in any part of speech.
  std::vector<std::string> lemmas;
  for (const Reading& r : all)
    if (std::find(lemmas.begin(), lemmas.end(), r.lemma) == lemmas.end()) lemmas.push_back(r.lemma);
  if (std::string w = most_frequent(lemmas, token, lexicon); !w.empty()) return {token, w, "lemma"};

  for (int depth = 0; depth <= kMaxHypernymDepth; ++depth)
    for (const Reading& r : readings)
      for (const auto& set : lexicon.backoff_sets(r.lemma, r.pos, depth))
        if (std::string w = most_frequent(set, token, lexicon); !w.empty())
          return {token, w, depth == 0 ? "synonym" : "hypernym"};
  return {};
}

WordMapping Vocabulary::read_word(const std::string& token, const std::string& tag,
                                  const WordNetLexicon* lexicon) const {
  if (contains(token)) return {token, token, "exact"};
  WordMapping m = lexicon ? map_with_wordnet(token, tag, *lexicon) : WordMapping{};
  if (m.how.empty()) m = {token, kUnknown, "unknown"};
  return m;
}

Encoded Vocabulary::encode(const std::string& caption, const WordNetLexicon* lexicon,
                           bool drop_unknown_punctuation) const {
  Encoded out;
  const std::vector<std::string> tokens = tokenize_caption(caption);
  std::vector<std::string> tags(tokens.size());
  if (lexicon) {
    bool any_unknown = false;
    for (const std::string& token : tokens) any_unknown = any_unknown || !contains(token);
    if (any_unknown) {
      try {
        tags = tag_tokens(caption, *lexicon);
      } catch (const std::exception&) {
        // Without the tagger's phrase table every part of speech is tried.
      }
    }
  }
  for (size_t k = 0; k < tokens.size(); ++k) {
    const std::string& token = tokens[k];
    if (const int64_t i = id(token); i >= 0) {
      out.ids.push_back(i);
      continue;
    }
    if (drop_unknown_punctuation && is_punctuation_token(token)) continue;
    WordMapping m = read_word(token, tags[k], lexicon);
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
  if (j.contains("min_count") && !(j["min_count"].is_number_integer() && j["min_count"].get<int64_t>() >= 1 &&
                                   j["min_count"].get<int64_t>() <= std::numeric_limits<int>::max()))
    fail("\"min_count\" is not a count of at least 1");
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
