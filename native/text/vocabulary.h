// Word vocabulary of the text encoder, built from training captions and stored inside model files as JSON.
// Encoding maps words the vocabulary lacks onto words it has through WordNet (lemma, synonym, hypernym), and
// reports every such word, so that a user sees how the model read a caption.
#pragma once
#include <cstdint>
#include <string>
#include <unordered_map>
#include <vector>

#include <nlohmann/json.hpp>

#include "text/wordnet.h"

namespace moddm {

struct WordMapping {
  std::string word;       // as tokenized
  std::string mapped_to;  // vocabulary word used instead ("<unk>" when none)
  std::string how;        // "lemma", "synonym", "hypernym" or "unknown" ("exact" from read_word for a known word)
};

struct Encoded {
  std::vector<int64_t> ids;           // one per token of tokenize_caption() (less dropped punctuation), no <sos>/<eos>
  std::vector<WordMapping> mappings;  // every token not in the vocabulary as written, in caption order
};

class Vocabulary {
 public:
  static constexpr const char* kPad = "<pad>";
  static constexpr const char* kUnknown = "<unk>";
  static constexpr const char* kStart = "<sos>";
  static constexpr const char* kEnd = "<eos>";
  static constexpr int64_t kPadId = 0, kUnknownId = 1, kStartId = 2, kEndId = 3;

  // Only the special tokens.
  Vocabulary();

  // Tokens of the captions seen at least `min_count` times, most frequent first (ties alphabetical), after
  // the four special tokens.
  static Vocabulary build(const std::vector<std::string>& captions, int min_count = 1);
  // This vocabulary with the words of `captions` it lacks (seen at least min_count times) appended in build()'s
  // order: every existing word keeps its id, so a model trained on it can be fine-tuned on new captions.
  Vocabulary extended(const std::vector<std::string>& captions, int min_count = 1) const;

  int64_t size() const { return static_cast<int64_t>(words_.size()); }
  int min_count() const { return min_count_; }
  bool contains(const std::string& word) const { return ids_.count(word) != 0; }
  // -1 for a word not in the vocabulary.
  int64_t id(const std::string& word) const;
  // Throws std::out_of_range for an id outside [0, size()).
  const std::string& word(int64_t id) const;
  // Training-caption count of a word (0 for special tokens and absent words).
  int64_t count(const std::string& word) const;

  // Search order for a token not in the vocabulary: its WordNet lemmas (inflections and irregular forms of the
  // same word, any part of speech), then, in the part of speech the caption gives the word (pos_tagger; none for
  // closed-class words such as "down" or "up"), synonyms and hypernyms up to two levels up through
  // WordNetLexicon::backoff_sets (body-motion senses, else the first sense; no hierarchy roots), the most
  // frequent vocabulary word of the first set holding one; never a function word ("his") and never for an
  // interjection ("hello"); else <unk>: an unrelated word would be worse.
  // Without a lexicon every such token is unknown. drop_unknown_punctuation leaves out tokens of punctuation
  // only that the vocabulary lacks ("." in "a person walks forward."), which would otherwise read as <unk>.
  Encoded encode(const std::string& caption, const WordNetLexicon* lexicon, bool drop_unknown_punctuation = false) const;

  // How one token is read with the tag the caption gives it ("NOUN", "VERB", "ADJ", "ADV", a closed-class tag, or
  // "" for unknown: every part of speech): {token, token, "exact"} when the vocabulary has it, else as encode().
  WordMapping read_word(const std::string& token, const std::string& tag, const WordNetLexicon* lexicon) const;

  // {"format": "moddm-vocabulary", "version": 1, "min_count": n, "words": [...], "counts": [...]}.
  nlohmann::json to_json() const;
  // Throws std::runtime_error saying what is wrong with a malformed vocabulary.
  static Vocabulary from_json(const nlohmann::json& j);

 private:
  void add(const std::string& word, int64_t count);
  // The vocabulary word for `token` via WordNet, or an empty mapping.
  WordMapping map_with_wordnet(const std::string& token, const std::string& tag, const WordNetLexicon& lexicon) const;
  // Most frequent vocabulary word among `lemmas` and their inflections, other than `token`; "" for none.
  std::string most_frequent(const std::vector<std::string>& lemmas, const std::string& token,
                            const WordNetLexicon& lexicon) const;

  std::vector<std::string> words_;
  std::vector<int64_t> counts_;
  std::unordered_map<std::string, int64_t> ids_;
  int min_count_ = 1;
};

}  // namespace moddm
