#include "text/coverage.h"

#include <set>
#include <stdexcept>

#include "text/pos_tagger.h"
#include "text/tokenizer.h"

namespace moddm {
namespace {

// Verbs that carry no motion of their own: the action is their object ("does a cartwheel", "takes a few steps").
bool light_verb(const std::string& lemma) {
  static const std::set<std::string> words = {"do", "does", "did", "doing", "perform", "make", "take", "give",
                                              "have", "has", "get", "try", "start", "begin", "keep", "be", "is",
                                              "are", "was", "execute", "carry", "attempt"};
  return words.count(lemma) != 0;
}

// Nouns that name the one who moves, not the motion ("a person", "the woman").
bool subject_noun(const std::string& lemma) {
  static const std::set<std::string> words = {"person", "man", "woman", "someone", "somebody", "figure", "human",
                                              "people", "guy", "boy", "girl", "child", "lady", "character",
                                              "individual", "dancer", "actor", "performer", "player"};
  return words.count(lemma) != 0;
}

bool content_tag(const std::string& tag) { return tag == "NOUN" || tag == "VERB" || tag == "ADJ" || tag == "ADV"; }

std::string with_thousands(int64_t n) {
  std::string s = std::to_string(n);
  for (int i = int(s.size()) - 3; i > 0; i -= 3) s.insert(size_t(i), ",");
  return s;
}

std::string message_for(const WordCoverage& w, int64_t total) {
  if (w.level == "common") return "";
  const std::string name = "'" + w.word + "'" + (w.read_as != w.word && w.how != "unknown" && w.how != "lemma"
                                                     ? " (read as '" + w.read_as + "')"
                                                     : "");
  if (w.level == "unseen") {
    if (!w.action) return name + " never appears in this model's training captions; the model cannot follow it";
    if (w.tag == "NOUN") return name + " never appears in this model's training captions; the result will not be a " + w.word;
    return name + " never appears in this model's training captions; the model cannot make this motion and will "
                  "generate something else";
  }
  const std::string seen = name + " appears in only " + std::to_string(w.captions) +
                           (total > 0 ? " of this model's " + with_thousands(total) : std::string(" of this model's")) +
                           " training captions";
  return seen + (w.action ? "; the result may not show it" : "; the model may not follow it");
}

}  // namespace

int64_t CaptionWordCounts::count(const std::string& word) const {
  const auto it = words.find(word);
  return it == words.end() ? 0 : it->second;
}

nlohmann::json CaptionWordCounts::to_json() const {
  return {{"captions", captions}, {"source", source}, {"words", words}};
}

CaptionWordCounts CaptionWordCounts::from_json(const nlohmann::json& j) {
  const auto fail = [](const std::string& what) {
    throw std::runtime_error("invalid \"word_counts\" in model file: " + what +
                             "; add them again with `moddm model export --word-counts-from DATA`");
  };
  if (!j.is_object()) fail("not an object");
  if (!j.contains("captions") || !j["captions"].is_number_integer() || j["captions"].get<int64_t>() < 0)
    fail("\"captions\" is not a count");
  if (!j.contains("words") || !j["words"].is_object()) fail("\"words\" is not an object");
  CaptionWordCounts c;
  c.captions = j["captions"].get<int64_t>();
  c.source = j.value("source", "");
  for (const auto& [word, n] : j["words"].items()) {
    if (!n.is_number_integer() || n.get<int64_t>() < 0) fail("the count of '" + word + "' is not a count");
    if (n.get<int64_t>() > c.captions) fail("'" + word + "' is in more captions than were counted");
    c.words[word] = n.get<int64_t>();
  }
  return c;
}

CaptionWordCounts count_caption_words(const std::vector<std::string>& captions) {
  CaptionWordCounts c;
  for (const std::string& caption : captions) {
    const std::vector<std::string> tokens = tokenize_caption(caption);
    for (const std::string& w : std::set<std::string>(tokens.begin(), tokens.end())) ++c.words[w];
    ++c.captions;
  }
  return c;
}

CaptionWordCounts count_caption_words(const std::vector<std::vector<int64_t>>& captions, const Vocabulary& vocabulary) {
  CaptionWordCounts c;
  for (const auto& ids : captions) {
    for (int64_t id : std::set<int64_t>(ids.begin(), ids.end()))
      if (id > Vocabulary::kEndId) ++c.words[vocabulary.word(id)];
    ++c.captions;
  }
  return c;
}

ClauseCoverage clause_coverage(const std::string& clause, const Vocabulary& vocabulary, const CaptionWordCounts& counts,
                               const WordNetLexicon* lexicon) {
  ClauseCoverage out;
  out.prompt = clause;
  out.captions = counts.captions;
  const std::vector<std::string> tokens = tokenize_caption(clause);
  std::vector<TaggedWord> tagged;
  if (lexicon) {
    try {
      tagged = tag_caption(clause, *lexicon);
    } catch (const std::exception&) {
      tagged.clear();  // no phrase tables: as without WordNet
    }
  }
  if (tagged.empty())
    for (const std::string& t : tokens)
      if (is_alphabetic_token(t)) tagged.push_back({t, t, ""});

  // The action: the first verb that is not a light verb, else the first noun after a light verb, else the first
  // noun that does not name the mover.
  int action = -1, light = -1;
  for (size_t i = 0; i < tagged.size() && action < 0; ++i)
    if (tagged[i].tag == "VERB" && !light_verb(tagged[i].lemma) && !light_verb(tagged[i].word)) action = int(i);
  for (size_t i = 0; i < tagged.size() && action < 0 && light < 0; ++i)
    if ((tagged[i].tag == "VERB" || tagged[i].tag == "AUX") && (light_verb(tagged[i].lemma) || light_verb(tagged[i].word)))
      light = int(i);
  for (size_t i = light < 0 ? 0 : size_t(light) + 1; i < tagged.size() && action < 0; ++i)
    if (tagged[i].tag == "NOUN" && (light >= 0 || !subject_noun(tagged[i].lemma))) action = int(i);

  const bool have_counts = !counts.empty();
  for (size_t i = 0; i < tagged.size(); ++i) {
    const TaggedWord& t = tagged[i];
    const bool content = t.tag.empty() || content_tag(t.tag);
    // Closed-class words say nothing, except an unseen preposition or particle: a direction ("down", "into").
    if (!content && (vocabulary.contains(t.word) || t.tag != "ADP")) continue;
    WordCoverage w;
    w.word = t.word;
    w.tag = t.tag;
    const WordMapping m = vocabulary.read_word(t.word, t.tag, lexicon);
    w.read_as = m.mapped_to;
    w.how = m.how;
    w.captions = m.how == "unknown" ? 0 : have_counts ? counts.count(m.mapped_to) : vocabulary.count(m.mapped_to);
    w.level = w.captions == 0 ? "unseen" : w.captions < kRareCaptionCount ? "rare" : "common";
    if (!content && w.level != "unseen") continue;  // closed-class words only when the model never saw them
    w.action = int(i) == action;
    w.severity = w.level == "common" ? "" : (w.action && w.level == "unseen") ? "warning" : "note";
    w.message = message_for(w, counts.captions);
    out.words.push_back(std::move(w));
  }
  return out;
}

std::vector<std::string> coverage_messages(const ClauseCoverage& clause) {
  std::vector<std::string> out;
  for (const WordCoverage& w : clause.words)
    if (!w.message.empty()) out.push_back(w.message);
  if (clause.repertoire && !clause.repertoire->message.empty()) out.push_back(clause.repertoire->message);
  return out;
}

nlohmann::json to_json(const ClauseCoverage& clause) {
  nlohmann::json words = nlohmann::json::array();
  for (const WordCoverage& w : clause.words)
    words.push_back({{"word", w.word}, {"tag", w.tag}, {"read_as", w.read_as}, {"how", w.how}, {"captions", w.captions},
                     {"level", w.level}, {"action", w.action}, {"severity", w.severity}, {"message", w.message}});
  nlohmann::json j = {{"prompt", clause.prompt}, {"captions", clause.captions}, {"words", words}};
  if (const auto& r = clause.repertoire)
    j["repertoire"] = {{"similarity", r->similarity},       {"support", r->support},
                       {"min_similarity", r->min_similarity}, {"min_support", r->min_support},
                       {"outside", r->outside},             {"nearest", r->nearest},
                       {"clip_seconds", r->clip_seconds},
                       {"severity", r->outside ? "warning" : ""}, {"message", r->message}};
  return j;
}

}  // namespace moddm
