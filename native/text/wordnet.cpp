#include "text/wordnet.h"

#include <algorithm>
#include <cstring>
#include <cstdlib>
#include <fstream>
#include <sstream>
#include <stdexcept>

namespace moddm {
namespace {

const char* kFileSuffix[4] = {"noun", "verb", "adj", "adv"};

int pos_index(PartOfSpeech pos) { return static_cast<int>(pos); }

std::string read_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in)
    throw std::runtime_error("WordNet database file " + path +
                             " not found: install the wordnet-base package (apt-get install wordnet-base) "
                             "or set MODDM_WORDNET_DIR to a WordNet 3.0 dict directory");
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// Calls fn(line) for each line without its newline.
template <typename Fn>
void for_each_line(const std::string& text, Fn fn) {
  size_t start = 0;
  while (start < text.size()) {
    size_t end = text.find('\n', start);
    if (end == std::string::npos) end = text.size();
    fn(text.data() + start, end - start);
    start = end + 1;
  }
}

// Splits on single spaces (WordNet's field separator).
std::vector<std::string> fields(const char* p, size_t n) {
  std::vector<std::string> out;
  size_t i = 0;
  while (i < n) {
    while (i < n && p[i] == ' ') ++i;
    size_t j = i;
    while (j < n && p[j] != ' ') ++j;
    if (j > i) out.emplace_back(p + i, j - i);
    i = j;
  }
  return out;
}

std::string key_of(const std::string& word) {
  std::string k = word;
  for (char& c : k) c = (c == ' ') ? '_' : static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return k;
}

std::string display_of(std::string word) {
  std::replace(word.begin(), word.end(), '_', ' ');
  return word;
}

// Lexicographer files whose senses describe body motion: verb.motion 38, verb.body 29, verb.contact 35;
// noun.body 08, noun.act 04. Captions describe movement, so these senses are tried first.
bool motion_sense(int lex_file, PartOfSpeech pos) {
  if (pos == PartOfSpeech::Verb) return lex_file == 38 || lex_file == 29 || lex_file == 35;
  if (pos == PartOfSpeech::Noun) return lex_file == 8 || lex_file == 4;
  return false;
}

// The narrower set WordNet back-off accepts: noun.act ("leg, stage: a section of a journey") is left out.
bool body_motion_sense(int lex_file, PartOfSpeech pos) {
  if (pos == PartOfSpeech::Verb) return lex_file == 38 || lex_file == 29 || lex_file == 35;
  if (pos == PartOfSpeech::Noun) return lex_file == 8;
  return false;
}

bool ends_with(const std::string& s, const char* suffix) {
  const size_t n = std::char_traits<char>::length(suffix);
  return s.size() >= n && s.compare(s.size() - n, n, suffix) == 0;
}

// Lexicographer files of speech, thought and feeling: noun.cognition 09, noun.communication 10, noun.feeling 12,
// noun.motive 16; verb.cognition 31, verb.communication 32, verb.emotion 37. A word whose first sense is one of
// these ("hello", "please") has no reading as a movement, so back-off leaves it alone instead of taking the
// first sense's other words ("hi", which a vocabulary may hold only as the plural "his").
bool motion_free_sense(int lex_file, PartOfSpeech pos) {
  if (pos == PartOfSpeech::Noun) return lex_file == 9 || lex_file == 10 || lex_file == 12 || lex_file == 16;
  if (pos == PartOfSpeech::Verb) return lex_file == 31 || lex_file == 32 || lex_file == 37;
  return false;
}

}  // namespace

std::string WordNetLexicon::default_directory() {
  const char* env = std::getenv("MODDM_WORDNET_DIR");
  return (env && *env) ? env : "/usr/share/wordnet";
}

const WordNetLexicon& WordNetLexicon::shared() {
  static const WordNetLexicon lexicon;
  return lexicon;
}

WordNetLexicon::WordNetLexicon(const std::string& directory) : directory_(directory) {
  for (PartOfSpeech pos : kAllPartsOfSpeech) {
    const int p = pos_index(pos);
    const std::string text = read_file(directory_ + "/index." + kFileSuffix[p]);
    auto& index = index_[p];
    index.reserve(p == 0 ? 120000 : 25000);
    // lemma pos synset_cnt p_cnt [ptr_symbol...] sense_cnt tagsense_cnt synset_offset... (license lines start
    // with spaces).
    for_each_line(text, [&](const char* line, size_t n) {
      if (n == 0 || line[0] == ' ') return;
      // Fields are read in place: allocating a string per field made loading twice as slow.
      const char* p = line;
      const char* end = line + n;
      auto next_field = [&](const char*& start) -> size_t {
        while (p < end && *p == ' ') ++p;
        start = p;
        while (p < end && *p != ' ') ++p;
        return static_cast<size_t>(p - start);
      };
      const char* f;
      const size_t lemma_len = next_field(f);
      std::string lemma(f, lemma_len);
      next_field(f);  // pos
      next_field(f);
      const int synset_cnt = std::atoi(f);
      next_field(f);
      const int p_cnt = std::atoi(f);
      for (int k = 0; k < p_cnt + 2; ++k) next_field(f);  // pointer symbols, sense_cnt, tagsense_cnt
      const int tagged = std::atoi(f);
      if (synset_cnt <= 0 || p >= end) return;
      IndexEntry entry;
      entry.tagged = tagged;
      entry.offsets.reserve(synset_cnt);
      for (int k = 0; k < synset_cnt; ++k) {
        if (next_field(f) == 0) return;
        entry.offsets.push_back(static_cast<uint32_t>(std::strtoul(f, nullptr, 10)));
      }
      index.emplace(std::move(lemma), std::move(entry));
    });
    const std::string exc = read_file(directory_ + "/" + kFileSuffix[p] + ".exc");
    for_each_line(exc, [&](const char* line, size_t n) {
      std::vector<std::string> f = fields(line, n);
      if (f.size() < 2) return;
      auto& bases = exceptions_[p][f[0]];
      bases.insert(bases.end(), f.begin() + 1, f.end());
    });
  }
  // lemma%ss_type:lex_filenum:lex_id:head_word:head_id sense_number tag_cnt; ss_type 5 (satellite) is an adjective.
  const std::string counts = read_file(directory_ + "/cntlist.rev");
  for_each_line(counts, [&](const char* line, size_t n) {
    const char* pct = static_cast<const char*>(std::memchr(line, '%', n));
    if (!pct || pct + 1 >= line + n) return;
    const char* last_space = line + n;
    while (last_space > pct && *(last_space - 1) != ' ') --last_space;
    if (last_space == pct) return;
    int ss = pct[1] - '0';
    if (ss < 1 || ss > 5) return;
    const int p = ss == 5 ? 2 : ss - 1;
    tag_counts_[p][std::string(line, pct - line)] += std::atoi(last_space);
  });
}

const WordNetLexicon::IndexEntry* WordNetLexicon::find(const std::string& lemma, PartOfSpeech pos) const {
  const auto& index = index_[pos_index(pos)];
  const auto it = index.find(key_of(lemma));
  return it == index.end() ? nullptr : &it->second;
}

bool WordNetLexicon::contains(const std::string& lemma, PartOfSpeech pos) const {
  return find(lemma, pos) != nullptr;
}

int WordNetLexicon::tag_count(const std::string& lemma, PartOfSpeech pos) const {
  const auto& counts = tag_counts_[pos_index(pos)];
  const auto it = counts.find(key_of(lemma));
  return it == counts.end() ? 0 : it->second;
}

std::vector<std::string> WordNetLexicon::base_forms(const std::string& word, PartOfSpeech pos) const {
  // Detachment rules of WordNet's morph.c.
  static const std::vector<std::pair<const char*, const char*>> rules[4] = {
      {{"s", ""}, {"ses", "s"}, {"xes", "x"}, {"zes", "z"}, {"ches", "ch"}, {"shes", "sh"}, {"men", "man"},
       {"ies", "y"}},
      {{"s", ""}, {"ies", "y"}, {"es", "e"}, {"es", ""}, {"ed", "e"}, {"ed", ""}, {"ing", "e"}, {"ing", ""}},
      {{"er", ""}, {"est", ""}, {"er", "e"}, {"est", "e"}},
      {},
  };
  const std::string w = key_of(word);
  std::vector<std::string> out;
  auto add = [&](const std::string& base) {
    if (contains(base, pos) && std::find(out.begin(), out.end(), base) == out.end()) out.push_back(base);
  };
  const int p = pos_index(pos);
  const auto exc = exceptions_[p].find(w);
  if (exc != exceptions_[p].end())
    for (const std::string& base : exc->second) add(base);
  add(w);
  // Nouns ending in "ss" ("dress") are not plurals.
  if (!(pos == PartOfSpeech::Noun && ends_with(w, "ss")))
    for (const auto& [suffix, ending] : rules[p])
      if (ends_with(w, suffix) && w.size() > std::char_traits<char>::length(suffix))
        add(w.substr(0, w.size() - std::char_traits<char>::length(suffix)) + ending);
  for (std::string& base : out) base = display_of(base);
  return out;
}

std::string WordNetLexicon::morphy(const std::string& word, PartOfSpeech pos) const {
  const std::vector<std::string> forms = base_forms(word, pos);
  return forms.empty() ? std::string() : forms.front();
}

const WordNetLexicon::Synset& WordNetLexicon::synset(uint32_t offset, PartOfSpeech pos) const {
  const int p = pos_index(pos);
  auto& cache = synsets_[p];
  const auto it = cache.find(offset);
  if (it != cache.end()) return it->second;
  const std::string path = directory_ + "/data." + kFileSuffix[p];
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error("WordNet data file " + path + " cannot be opened: reinstall wordnet-base");
  in.seekg(offset);
  std::string line;
  std::getline(in, line);
  // synset_offset lex_filenum ss_type w_cnt(hex) [word lex_id(hex)]... p_cnt [ptr offset pos source/target]...
  const std::vector<std::string> f = fields(line.data(), line.size());
  if (f.size() < 4 || std::strtoul(f[0].c_str(), nullptr, 10) != offset)
    throw std::runtime_error("WordNet file " + path + " has no synset at byte offset " + std::to_string(offset) +
                             ": the index and data files do not match; reinstall wordnet-base");
  Synset s;
  s.lex_file = std::atoi(f[1].c_str());
  const size_t w_cnt = std::strtoul(f[3].c_str(), nullptr, 16);
  size_t i = 4;
  for (size_t k = 0; k < w_cnt && i + 1 < f.size(); ++k, i += 2) {
    std::string w = f[i];
    const size_t paren = w.find('(');  // adjective position markers: "galore(ip)"
    if (paren != std::string::npos) w.erase(paren);
    s.words.push_back(display_of(key_of(w)));
  }
  if (i < f.size()) {
    const size_t p_cnt = std::strtoul(f[i].c_str(), nullptr, 10);
    ++i;
    for (size_t k = 0; k < p_cnt && i + 3 < f.size(); ++k, i += 4) {
      const std::string& symbol = f[i];
      if ((symbol == "@" || symbol == "@i") && f[i + 2].size() == 1 && f[i + 2][0] == f[2][0])
        s.hypernyms.push_back(static_cast<uint32_t>(std::strtoul(f[i + 1].c_str(), nullptr, 10)));
    }
  }
  return cache.emplace(offset, std::move(s)).first->second;
}

std::vector<uint32_t> WordNetLexicon::ranked_senses(const std::string& lemma, PartOfSpeech pos) const {
  const IndexEntry* entry = find(lemma, pos);
  if (!entry) return {};
  std::vector<uint32_t> motion, other;
  for (uint32_t offset : entry->offsets)
    (motion_sense(synset(offset, pos).lex_file, pos) ? motion : other).push_back(offset);
  motion.insert(motion.end(), other.begin(), other.end());
  return motion;
}

std::vector<std::vector<std::string>> WordNetLexicon::synonym_sets(const std::string& lemma,
                                                                  PartOfSpeech pos) const {
  std::lock_guard<std::mutex> lock(cache_mutex_);
  const std::string self = display_of(key_of(lemma));
  std::vector<std::vector<std::string>> out;
  for (uint32_t offset : ranked_senses(lemma, pos)) {
    std::vector<std::string> words;
    for (const std::string& w : synset(offset, pos).words)
      if (w != self) words.push_back(w);
    out.push_back(std::move(words));
  }
  return out;
}

std::vector<uint32_t> WordNetLexicon::climb_hypernyms(std::vector<uint32_t> level, PartOfSpeech pos, int depth) const {
  for (int d = 0; d < depth && !level.empty(); ++d) {
    std::vector<uint32_t> next;
    for (uint32_t offset : level)
      for (uint32_t h : synset(offset, pos).hypernyms)
        if (std::find(next.begin(), next.end(), h) == next.end()) next.push_back(h);
    level = std::move(next);
  }
  return level;
}

std::vector<std::vector<std::string>> WordNetLexicon::hypernym_sets(const std::string& lemma, PartOfSpeech pos,
                                                                   int depth) const {
  if (depth < 1) return {};
  std::lock_guard<std::mutex> lock(cache_mutex_);
  const std::vector<uint32_t> level = climb_hypernyms(ranked_senses(lemma, pos), pos, depth);
  std::vector<std::vector<std::string>> out;
  for (uint32_t offset : level) out.push_back(synset(offset, pos).words);
  return out;
}

std::vector<uint32_t> WordNetLexicon::backoff_senses(const std::string& lemma, PartOfSpeech pos) const {
  const IndexEntry* entry = find(lemma, pos);
  if (!entry || entry->offsets.empty()) return {};
  std::vector<uint32_t> motion, tagged_motion;
  for (size_t k = 0; k < entry->offsets.size(); ++k)
    if (body_motion_sense(synset(entry->offsets[k], pos).lex_file, pos)) {
      motion.push_back(entry->offsets[k]);
      if (int(k) < entry->tagged) tagged_motion.push_back(entry->offsets[k]);
    }
  if (!tagged_motion.empty()) return tagged_motion;
  if (motion.empty() && !motion_free_sense(synset(entry->offsets.front(), pos).lex_file, pos))
    motion.push_back(entry->offsets.front());
  return motion;
}

std::vector<std::vector<std::string>> WordNetLexicon::backoff_sets(const std::string& lemma, PartOfSpeech pos,
                                                                  int depth) const {
  if (depth < 0) return {};
  std::lock_guard<std::mutex> lock(cache_mutex_);
  const std::string self = display_of(key_of(lemma));
  const std::vector<uint32_t> level = climb_hypernyms(backoff_senses(lemma, pos), pos, depth);
  std::vector<std::vector<std::string>> out;
  for (uint32_t offset : level) {
    const Synset& s = synset(offset, pos);
    if (depth > 0 && s.hypernyms.empty()) continue;  // a root: "move", "travel", "entity"
    std::vector<std::string> words;
    for (const std::string& w : s.words)
      if (w != self) words.push_back(w);
    out.push_back(std::move(words));
  }
  return out;
}

namespace {
std::vector<std::string> flatten_unique(const std::vector<std::vector<std::string>>& sets) {
  std::vector<std::string> out;
  for (const auto& set : sets)
    for (const std::string& w : set)
      if (std::find(out.begin(), out.end(), w) == out.end()) out.push_back(w);
  return out;
}
}  // namespace

std::vector<std::string> WordNetLexicon::synonyms(const std::string& lemma, PartOfSpeech pos) const {
  return flatten_unique(synonym_sets(lemma, pos));
}

std::vector<std::string> WordNetLexicon::hypernyms(const std::string& lemma, PartOfSpeech pos, int depth) const {
  return flatten_unique(hypernym_sets(lemma, pos, depth));
}

}  // namespace moddm
