// How well a model knows the words of a prompt: per vocabulary word, the number of training captions that
// contain it (stored in the model file), and for each content word of a prompt (noun, verb, adjective, adverb by
// pos_tagger) whether the model saw it in training, rarely or not at all, with a plain message for the user.
#pragma once
#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "text/vocabulary.h"
#include "text/wordnet.h"

namespace moddm {

// A word in fewer training captions than this is "rare": the model has seen it a handful of times and may not
// follow it (for the Bandai-Namco model, whose captions come in mirrored pairs, 5 recordings' captions or fewer:
// "kicks", "kick"); in none it is "unseen".
inline constexpr int64_t kRareCaptionCount = 10;

// Training captions containing each word (each caption counts a word once).
struct CaptionWordCounts {
  int64_t captions = 0;                 // training captions counted
  std::map<std::string, int64_t> words; // word -> captions containing it (words in no caption are absent)
  std::string source;                   // where the counts come from, e.g. "train diffusion" or a data directory

  bool empty() const { return captions == 0; }
  int64_t count(const std::string& word) const;
  // {"captions": n, "source": "...", "words": {"walks": 1680, ...}}
  nlohmann::json to_json() const;
  // Throws std::runtime_error for malformed counts.
  static CaptionWordCounts from_json(const nlohmann::json& j);
};

// Counts over caption texts (tokenize_caption tokens).
CaptionWordCounts count_caption_words(const std::vector<std::string>& captions);
// Counts over captions already encoded with `vocabulary` (special tokens and <unk> not counted).
CaptionWordCounts count_caption_words(const std::vector<std::vector<int64_t>>& captions, const Vocabulary& vocabulary);

struct WordCoverage {
  std::string word;      // as in the prompt
  std::string tag;       // NOUN VERB ADJ ADV ("" without WordNet)
  std::string read_as;   // the vocabulary word the model reads ("<unk>" when none)
  std::string how;       // "exact", "lemma", "synonym", "hypernym" or "unknown"
  int64_t captions = 0;  // training captions containing read_as
  std::string level;     // "common", "rare" or "unseen"
  bool action = false;   // the clause's main verb (or the noun after a light verb: "does a cartwheel")
  std::string severity;  // "warning" (the action unseen), "note" (other unseen or rare words), "" (common)
  std::string message;   // what to tell the user ("" for a common word)
};

// For a model that reads sentences (and so reads every word): how near a clause is to what it was trained on. A
// clause is outside when fewer than min_support training recordings have a caption whose sentence embedding is at
// least min_similarity near the clause's: the model then makes some other motion.
struct RepertoireReport {
  double similarity = 0;     // cosine similarity to the nearest training caption
  int64_t support = 0;       // training recordings with a caption at least min_similarity near
  double min_similarity = 0;
  int64_t min_support = 0;
  bool outside = false;
  double clip_seconds = 0;  // median length of the training clips with a caption that near (0: not recorded)
  std::vector<std::string> nearest;  // the nearest training captions of what the model knows well, nearest first
  std::string message;               // what to tell the user ("" when the clause is within the repertoire)
};

struct ClauseCoverage {
  std::string prompt;               // the clause as the model reads it
  std::vector<WordCoverage> words;  // its content words in order, and unseen prepositions ("down", "into")
  int64_t captions = 0;             // training captions the counts cover (0: the model has none, see below)
  std::optional<RepertoireReport> repertoire;  // a model that reads sentences: instead of the words
};

// The content words of `clause` with their coverage. Without caption counts (models exported before they were
// stored) the vocabulary's token counts stand in. Without WordNet (no tagger) every alphabetic word the
// vocabulary lacks is reported as unseen and none is an action.
ClauseCoverage clause_coverage(const std::string& clause, const Vocabulary& vocabulary, const CaptionWordCounts& counts,
                               const WordNetLexicon* lexicon);

// The messages of the words that have one, in order, and the repertoire's.
std::vector<std::string> coverage_messages(const ClauseCoverage& clause);

// {"prompt", "captions", "words": [{"word", "tag", "read_as", "how", "captions", "level", "action", "severity",
// "message"}]}, plus "repertoire": {"similarity", "support", "min_similarity", "min_support", "outside", "nearest",
// "severity", "message"} for a model that reads sentences.
nlohmann::json to_json(const ClauseCoverage& clause);

}  // namespace moddm
