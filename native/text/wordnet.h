// Read-only access to a WordNet 3.0 database (the files of Debian's wordnet-base): morphy lemmatisation,
// synonyms and hypernyms. Index and exception files are parsed at construction; synset lines of the data
// files are read on demand by their byte offset and cached.
#pragma once
#include <array>
#include <cstdint>
#include <mutex>
#include <string>
#include <unordered_map>
#include <vector>

namespace moddm {

enum class PartOfSpeech { Noun = 0, Verb = 1, Adjective = 2, Adverb = 3 };
constexpr std::array<PartOfSpeech, 4> kAllPartsOfSpeech = {PartOfSpeech::Noun, PartOfSpeech::Verb,
                                                           PartOfSpeech::Adjective, PartOfSpeech::Adverb};

class WordNetLexicon {
 public:
  // $MODDM_WORDNET_DIR when set, else /usr/share/wordnet.
  static std::string default_directory();

  // Throws std::runtime_error naming the missing file and telling to install wordnet-base.
  explicit WordNetLexicon(const std::string& directory = default_directory());

  // Process-wide lexicon at default_directory(), loaded on first use.
  static const WordNetLexicon& shared();

  const std::string& directory() const { return directory_; }

  // True when `lemma` (lower case, spaces or underscores between words) has a sense with this part of speech.
  bool contains(const std::string& lemma, PartOfSpeech pos) const;

  // WordNet's morphy: the base forms of `word` found in the index, exception lists first ("ran" -> "run",
  // "feet" -> "foot"), then the word itself, then the detachment rules ("walking" -> "walk").
  std::vector<std::string> base_forms(const std::string& word, PartOfSpeech pos) const;
  // The first base form, or "" when the word has none with this part of speech.
  std::string morphy(const std::string& word, PartOfSpeech pos) const;

  // Number of times senses of `lemma` with this part of speech were tagged in the semantic concordance
  // (cntlist.rev); 0 for an unknown lemma.
  int tag_count(const std::string& lemma, PartOfSpeech pos) const;

  // Words sharing a synset with `lemma`, senses in order of relevance to body motion first (motion, body and
  // contact verbs; body-part and act nouns), then by WordNet's frequency order; the lemma itself excluded,
  // multi-word entries with spaces ("ramble on").
  std::vector<std::string> synonyms(const std::string& lemma, PartOfSpeech pos) const;
  // The same words grouped by sense, one list per synset (a synset holding only the lemma gives an empty list).
  std::vector<std::vector<std::string>> synonym_sets(const std::string& lemma, PartOfSpeech pos) const;

  // Words of the synsets `depth` hypernym links above the senses of `lemma` (depth 1: direct hypernyms),
  // ordered like synonyms(). Nouns and verbs only: adjectives and adverbs have no hypernyms in WordNet.
  std::vector<std::string> hypernyms(const std::string& lemma, PartOfSpeech pos, int depth = 1) const;
  // The same words grouped by hypernym synset, in the order of the senses they were reached from.
  std::vector<std::vector<std::string>> hypernym_sets(const std::string& lemma, PartOfSpeech pos, int depth = 1) const;

  // The sets a word may be read through when a vocabulary lacks it (Vocabulary::encode), stricter than the two
  // above so that a word is never read as an unrelated one: only its senses about the body in motion (verb.motion,
  // verb.body, verb.contact; noun.body) when it has any (only those seen in WordNet's sense-tagged corpus when one
  // of them was: "sit" is never the rare "seat, sit: show to a seat", a kind of "put"), else only its first (most
  // frequent) sense, so "leg" is a limb and never the "leg, stage" of a journey; none when that first sense is
  // about speech, thought or feeling ("hello" is a greeting, not a movement). depth 0: the other words of those
  // synsets; depth d >= 1: the words of the synsets d hypernym links above them, without the roots of WordNet's
  // hierarchies (the verbs "move", "travel", "act", the noun "entity"), which are too general to stand for the
  // word ("jump" is not "move").
  std::vector<std::vector<std::string>> backoff_sets(const std::string& lemma, PartOfSpeech pos, int depth) const;

 private:
  struct IndexEntry {
    std::vector<uint32_t> offsets;  // synsets in WordNet's sense order (most frequent first)
    int tagged = 0;                  // the first `tagged` senses were seen in the semantic concordance
  };
  struct Synset {
    int lex_file = 0;
    std::vector<std::string> words;
    std::vector<uint32_t> hypernyms;  // same part of speech
  };

  const IndexEntry* find(const std::string& lemma, PartOfSpeech pos) const;
  std::vector<uint32_t> ranked_senses(const std::string& lemma, PartOfSpeech pos) const;
  // The synsets `depth` hypernym levels above `level` (distinct, in order of first appearance).
  std::vector<uint32_t> climb_hypernyms(std::vector<uint32_t> level, PartOfSpeech pos, int depth) const;
  std::vector<uint32_t> backoff_senses(const std::string& lemma, PartOfSpeech pos) const;
  const Synset& synset(uint32_t offset, PartOfSpeech pos) const;

  std::string directory_;
  std::array<std::unordered_map<std::string, IndexEntry>, 4> index_;
  std::array<std::unordered_map<std::string, std::vector<std::string>>, 4> exceptions_;
  std::array<std::unordered_map<std::string, int>, 4> tag_counts_;
  mutable std::mutex cache_mutex_;
  mutable std::array<std::unordered_map<uint32_t, Synset>, 4> synsets_;
};

}  // namespace moddm
