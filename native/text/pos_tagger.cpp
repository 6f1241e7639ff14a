#include "text/pos_tagger.h"

#include <unordered_map>

#include "text/phrase_files.h"
#include "text/tokenizer.h"

namespace moddm {
namespace {

const std::unordered_map<std::string, std::string>& closed_class() {
  static const std::unordered_map<std::string, std::string> words = [] {
    std::unordered_map<std::string, std::string> w;
    for (const auto& row : read_phrase_table("closed_class.tsv", 2)) w[row[0]] = row[1];
    return w;
  }();
  return words;
}

}  // namespace

std::string closed_class_tag(const std::string& word) {
  const auto it = closed_class().find(word);
  return it == closed_class().end() ? std::string() : it->second;
}

namespace {

const char* kTagOf[4] = {"NOUN", "VERB", "ADJ", "ADV"};

struct Reading {
  double score[4] = {0, 0, 0, 0};  // noun verb adj adv
  std::string lemma[4];
  bool any() const { return score[0] + score[1] + score[2] + score[3] > 0; }
};

Reading open_class_reading(const std::string& word, const WordNetLexicon& lexicon) {
  Reading r;
  for (PartOfSpeech pos : kAllPartsOfSpeech) {
    // The most frequent base form: "arms" is a noun of its own (weapons) but mostly the plural of "arm".
    const int p = static_cast<int>(pos);
    for (const std::string& base : lexicon.base_forms(word, pos)) {
      const double score = 1.0 + lexicon.tag_count(base, pos);
      if (score > r.score[p]) {
        r.score[p] = score;
        r.lemma[p] = base;
      }
    }
  }
  return r;
}

bool ends_with(const std::string& s, const char* suffix) {
  const size_t n = std::char_traits<char>::length(suffix);
  return s.size() >= n && s.compare(s.size() - n, n, suffix) == 0;
}

}  // namespace

std::vector<TaggedWord> tag_caption(const std::string& caption, const WordNetLexicon& lexicon) {
  std::vector<std::string> words;
  for (const std::string& token : tokenize_caption(caption))
    if (is_alphabetic_token(token)) words.push_back(token);

  const auto& closed = closed_class();
  std::vector<Reading> readings(words.size());
  for (size_t i = 0; i < words.size(); ++i)
    if (!closed.count(words[i])) readings[i] = open_class_reading(words[i], lexicon);
  auto has_noun_reading = [&](size_t i) {
    return i < words.size() && !closed.count(words[i]) && readings[i].score[0] > 0;
  };
  // "to" before a word used at least a tenth as often as a verb as as a noun is the infinitive marker.
  auto likely_verb = [&](size_t i) {
    return i < words.size() && !closed.count(words[i]) && readings[i].score[1] > 0 &&
           readings[i].score[1] * 10 >= readings[i].score[0];
  };

  std::vector<TaggedWord> out;
  for (size_t i = 0; i < words.size(); ++i) {
    const std::string& w = words[i];
    const std::string prev_tag = out.empty() ? "" : out.back().tag;
    TaggedWord tw{w, w, ""};
    const auto closed_it = closed.find(w);
    if (w == "left" || w == "right") {
      // A side before a body part or "side" ("left hand"), a direction otherwise ("turns left").
      tw.tag = has_noun_reading(i + 1) ? "ADJ" : "ADV";
    } else if (w == "to") {
      tw.tag = likely_verb(i + 1) ? "PART" : "ADP";
    } else if (closed_it != closed.end()) {
      tw.tag = closed_it->second;
      if (w == "that" && !has_noun_reading(i + 1)) tw.tag = "PRON";
    } else {
      Reading r = readings[i];
      if (!r.any()) {
        // Not in WordNet: guess from the suffix, as an unknown word is mostly a noun.
        const int p = ends_with(w, "ly") ? 3 : (ends_with(w, "ing") || ends_with(w, "ed")) ? 1 : 0;
        r.score[p] = 1;
        r.lemma[p] = w;
      }
      double* s = r.score;
      if (prev_tag == "DET" || prev_tag == "ADJ" || prev_tag == "NUM" || prev_tag == "ADP") {
        s[0] *= 50;
        s[2] *= 10;
        s[1] *= 0.02;
      }
      if (prev_tag == "PART" || prev_tag == "AUX") s[1] *= 100;
      if ((prev_tag == "PRON" || prev_tag == "NOUN" || prev_tag == "CCONJ" || prev_tag == "ADV" || out.empty()) &&
          s[1] > 0 && (ends_with(w, "s") || ends_with(w, "ed") || ends_with(w, "ing")))
        s[1] *= 100;
      if (ends_with(w, "ly")) s[3] *= 20;
      int best = 0;
      for (int p = 1; p < 4; ++p)
        if (s[p] > s[best]) best = p;
      tw.tag = kTagOf[best];
      if (best <= 1) tw.lemma = r.lemma[best];
    }
    out.push_back(std::move(tw));
  }
  return out;
}

std::vector<std::string> tag_tokens(const std::string& caption, const WordNetLexicon& lexicon) {
  const std::vector<TaggedWord> tagged = tag_caption(caption, lexicon);
  std::vector<std::string> out;
  size_t next = 0;
  for (const std::string& token : tokenize_caption(caption))
    out.push_back(is_alphabetic_token(token) && next < tagged.size() ? tagged[next++].tag : std::string());
  return out;
}

std::string humanml3d_token_line(const std::string& caption, const WordNetLexicon& lexicon) {
  std::string line;
  for (const TaggedWord& tw : tag_caption(caption, lexicon)) {
    if (!line.empty()) line += ' ';
    line += tw.lemma + "/" + tw.tag;
  }
  return line;
}

std::string humanml3d_token_line(const std::string& caption) {
  return humanml3d_token_line(caption, WordNetLexicon::shared());
}

}  // namespace moddm
