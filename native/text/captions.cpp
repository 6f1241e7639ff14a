#include "text/captions.h"

#include <algorithm>
#include <cctype>
#include <map>
#include <random>
#include <set>
#include <stdexcept>

#include "text/phrase_files.h"

namespace moddm {
namespace {

struct Subject {
  std::string text;
  std::string possessive;
};

struct PhraseTables {
  // label -> kind -> phrasings, labels in file order
  std::map<std::string, std::map<std::string, std::vector<std::string>>> contents, styles;
  std::vector<std::string> content_order, style_order;
  std::vector<Subject> subjects;
  std::vector<std::string> sentences;
};

void load_labelled(const std::string& file, const std::vector<std::string>& kinds,
                   std::map<std::string, std::map<std::string, std::vector<std::string>>>& table,
                   std::vector<std::string>& order) {
  for (const auto& row : read_phrase_table(file, 3)) {
    if (std::find(kinds.begin(), kinds.end(), row[1]) == kinds.end())
      throw std::runtime_error(file + ": label " + row[0] + " has unknown kind '" + row[1] + "'");
    if (!table.count(row[0])) order.push_back(row[0]);
    table[row[0]][row[1]].push_back(row[2]);
  }
  for (const auto& [label, by_kind] : table)
    for (const std::string& kind : kinds)
      if (!by_kind.count(kind))
        throw std::runtime_error(file + ": label " + label + " has no '" + kind + "' phrasing");
}

const PhraseTables& tables() {
  static const PhraseTables t = [] {
    PhraseTables t;
    load_labelled("contents.tsv", {"verb", "ing", "noun"}, t.contents, t.content_order);
    load_labelled("styles.tsv", {"adverb", "adj", "phrase"}, t.styles, t.style_order);
    for (const auto& row : read_phrase_table("templates.tsv", 2)) {
      if (row[0] == "subject") {
        if (row.size() < 3) throw std::runtime_error("templates.tsv: subject '" + row[1] + "' has no possessive");
        t.subjects.push_back({row[1], row[2]});
      } else if (row[0] == "sentence") {
        t.sentences.push_back(row[1]);
      } else {
        throw std::runtime_error("templates.tsv: unknown kind '" + row[0] + "'");
      }
    }
    if (t.subjects.empty() || t.sentences.empty())
      throw std::runtime_error("templates.tsv needs subject and sentence rows");
    return t;
  }();
  return t;
}

// FNV-1a, so that the generator's seed does not depend on the standard library's std::hash.
uint64_t fnv1a(const std::string& s, uint64_t h = 1469598103934665603ull) {
  for (unsigned char c : s) h = (h ^ c) * 1099511628211ull;
  return h;
}

void replace_all(std::string& s, const std::string& from, const std::string& to) {
  for (size_t pos = s.find(from); pos != std::string::npos; pos = s.find(from, pos + to.size()))
    s.replace(pos, from.size(), to);
}

// "{a}" becomes "an" before a vowel letter, "a" otherwise.
void resolve_articles(std::string& s) {
  for (size_t pos = s.find("{a}"); pos != std::string::npos; pos = s.find("{a}", pos)) {
    size_t next = pos + 3;
    while (next < s.size() && s[next] == ' ') ++next;
    const char c = next < s.size() ? static_cast<char>(std::tolower(static_cast<unsigned char>(s[next]))) : 'x';
    const bool vowel = c == 'a' || c == 'e' || c == 'i' || c == 'o' || c == 'u';
    s.replace(pos, 3, vowel ? "an" : "a");
  }
}

std::string tidy(const std::string& s) {
  std::string out;
  for (char c : s) {
    if (c == ' ' && (out.empty() || out.back() == ' ')) continue;
    if (c == ',' && !out.empty() && out.back() == ' ') out.pop_back();
    out += c;
  }
  while (!out.empty() && out.back() == ' ') out.pop_back();
  return out;
}

const std::map<std::string, std::vector<std::string>>& lookup(
    const std::map<std::string, std::map<std::string, std::vector<std::string>>>& table, const std::string& label,
    const char* what, const char* file) {
  const auto it = table.find(strip_dataset_prefix(label));
  if (it == table.end())
    throw std::invalid_argument(std::string("no phrasings for ") + what + " label '" + label + "': add rows to " +
                                phrase_directory() + "/" + file);
  return it->second;
}

}  // namespace

std::string strip_dataset_prefix(const std::string& label) {
  if (label.rfind("dataset-", 0) == 0) {
    const size_t underscore = label.find('_');
    if (underscore != std::string::npos) return label.substr(underscore + 1);
  }
  return label;
}

std::vector<std::string> caption_content_labels() { return tables().content_order; }
std::vector<std::string> caption_style_labels() { return tables().style_order; }

std::vector<std::string> captions_for_labels(const std::string& content, const std::string& style, uint64_t seed,
                                             int count) {
  if (count < 0) throw std::invalid_argument("caption count must be >= 0, got " + std::to_string(count));
  const PhraseTables& t = tables();
  const auto& action = lookup(t.contents, content, "content", "contents.tsv");
  const auto& manner = lookup(t.styles, style, "style", "styles.tsv");
  std::mt19937_64 rng(seed ^ fnv1a(strip_dataset_prefix(style), fnv1a(strip_dataset_prefix(content))));
  // Modulo draws: std::uniform_int_distribution's output differs between standard libraries.
  auto pick = [&rng](const std::vector<std::string>& v) -> const std::string& { return v[rng() % v.size()]; };

  std::vector<std::string> captions;
  std::set<std::string> seen;
  // Stop once many draws in a row give nothing new: the tables cannot give more distinct captions.
  constexpr int kMaxFruitlessDraws = 5000;
  for (int fruitless = 0; fruitless < kMaxFruitlessDraws && static_cast<int>(captions.size()) < count;) {
    std::string s = pick(t.sentences);
    const Subject& subject = t.subjects[rng() % t.subjects.size()];
    replace_all(s, "{subject}", subject.text);
    replace_all(s, "{verb}", pick(action.at("verb")));
    replace_all(s, "{ing}", pick(action.at("ing")));
    replace_all(s, "{noun}", pick(action.at("noun")));
    replace_all(s, "{adverb}", pick(manner.at("adverb")));
    replace_all(s, "{adj}", pick(manner.at("adj")));
    replace_all(s, "{phrase}", pick(manner.at("phrase")));
    replace_all(s, "{poss}", subject.possessive);
    resolve_articles(s);
    s = tidy(s);
    if (seen.insert(s).second) {
      captions.push_back(s);
      fruitless = 0;
    } else {
      ++fruitless;
    }
  }
  if (static_cast<int>(captions.size()) < count)
    throw std::invalid_argument("the phrase tables give only " + std::to_string(captions.size()) +
                                " distinct captions for " + content + " + " + style + ", " +
                                std::to_string(count) + " were asked for");
  return captions;
}

std::string mirror_caption(const std::string& caption) {
  static const std::map<std::string, std::string> swaps = {
      {"left", "right"},           {"right", "left"},
      {"leftward", "rightward"},   {"rightward", "leftward"},
      {"leftwards", "rightwards"}, {"rightwards", "leftwards"},
      {"lefthand", "righthand"},   {"righthand", "lefthand"},
      {"lefthanded", "righthanded"}, {"righthanded", "lefthanded"},
      {"clockwise", "counterclockwise"}, {"counterclockwise", "clockwise"},
      {"anticlockwise", "clockwise"},
  };
  // "right" as an intensifier or "correct", not a side.
  static const std::set<std::string> not_side_after = {"away", "after", "before", "now", "then", "there", "here"};

  auto is_letter = [](char c) { return std::isalpha(static_cast<unsigned char>(c)) != 0; };
  auto lower = [](std::string s) {
    for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    return s;
  };
  // Segments: words (letters with inner hyphens) and the text between them.
  struct Segment {
    std::string text;
    bool word;
  };
  std::vector<Segment> segments;
  for (size_t i = 0; i < caption.size();) {
    size_t j = i;
    if (is_letter(caption[i])) {
      while (j < caption.size() &&
             (is_letter(caption[j]) || (caption[j] == '-' && j + 1 < caption.size() && is_letter(caption[j + 1]))))
        ++j;
      segments.push_back({caption.substr(i, j - i), true});
    } else {
      while (j < caption.size() && !is_letter(caption[j])) ++j;
      segments.push_back({caption.substr(i, j - i), false});
    }
    i = j;
  }
  auto with_case_of = [](const std::string& original, std::string replacement) {
    const bool all_upper = std::all_of(original.begin(), original.end(), [](char c) {
      return !std::isalpha(static_cast<unsigned char>(c)) || std::isupper(static_cast<unsigned char>(c));
    });
    if (all_upper && original.size() > 1) {
      for (char& c : replacement) c = static_cast<char>(std::toupper(static_cast<unsigned char>(c)));
    } else if (std::isupper(static_cast<unsigned char>(original[0]))) {
      replacement[0] = static_cast<char>(std::toupper(static_cast<unsigned char>(replacement[0])));
    }
    return replacement;
  };
  auto neighbour_word = [&](size_t k, int step) -> std::string {
    for (long m = static_cast<long>(k) + step; m >= 0 && m < static_cast<long>(segments.size()); m += step)
      if (segments[m].word) return lower(segments[m].text);
    return {};
  };

  std::string out;
  for (size_t k = 0; k < segments.size(); ++k) {
    const Segment& seg = segments[k];
    if (!seg.word) {
      out += seg.text;
      continue;
    }
    const std::string low = lower(seg.text);
    if (low == "counter-clockwise" || low == "anti-clockwise") {
      out += with_case_of(seg.text, "clockwise");
      continue;
    }
    // Swap each hyphen-separated part ("left-hand" -> "right-hand").
    std::string mirrored;
    size_t start = 0;
    while (start <= seg.text.size()) {
      size_t dash = seg.text.find('-', start);
      if (dash == std::string::npos) dash = seg.text.size();
      const std::string part = seg.text.substr(start, dash - start);
      const std::string low_part = lower(part);
      auto it = swaps.find(low_part);
      const bool intensifier = low_part == "right" && seg.text.find('-') == std::string::npos &&
                               (not_side_after.count(neighbour_word(k, +1)) || neighbour_word(k, -1) == "all");
      mirrored += (it != swaps.end() && !intensifier) ? with_case_of(part, it->second) : part;
      if (dash < seg.text.size()) mirrored += '-';
      start = dash + 1;
    }
    out += mirrored;
  }
  return out;
}

}  // namespace moddm
