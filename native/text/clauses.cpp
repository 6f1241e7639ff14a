#include "text/clauses.h"

#include "text/pos_tagger.h"
#include "text/tokenizer.h"

namespace moddm {
namespace {

// Tokens of a connective starting at tokens[i] ("after that" is two), 0 when none starts there.
size_t connective_length(const std::vector<std::string>& tokens, size_t i) {
  const std::string& w = tokens[i];
  if (w == ";" || w == "then" || w == "afterwards" || w == "afterward" || w == "before") return 1;
  if (w == "after" && i + 1 < tokens.size() && tokens[i + 1] == "that") return 2;
  return 0;
}

bool is_filler(const std::string& w) { return w == "," || w == "." || w == "and" || w == "!"; }

std::string join(const std::vector<std::string>& tokens) {
  std::string out;
  for (const std::string& t : tokens) {
    if (t.empty()) continue;
    if (!out.empty()) out += ' ';
    out += t;
  }
  return out;
}

// The words in front of the clause's first verb, "" when it starts with a verb or has none.
std::string subject_of(const std::string& clause, const WordNetLexicon& lexicon) {
  std::vector<std::string> words;
  for (const TaggedWord& w : tag_caption(clause, lexicon)) {
    if (w.tag == "VERB" || w.tag == "AUX") return join(words);
    words.push_back(w.word);
  }
  return "";
}

// A clause has its own subject when it opens with a determiner or a pronoun ("the man", "she", "someone"); one
// that opens with its verb ("waves", which the tagger may also read as a noun) has none.
bool has_own_subject(const std::string& clause, const WordNetLexicon& lexicon) {
  const auto tagged = tag_caption(clause, lexicon);
  return !tagged.empty() && (tagged.front().tag == "DET" || tagged.front().tag == "PRON");
}

}  // namespace

std::vector<std::string> split_clauses(const std::string& prompt, const WordNetLexicon* lexicon) {
  const std::vector<std::string> tokens = tokenize_caption(prompt);
  std::vector<std::vector<std::string>> parts(1);
  for (size_t i = 0; i < tokens.size();) {
    if (const size_t n = connective_length(tokens, i)) {
      auto& current = parts.back();
      while (!current.empty() && is_filler(current.back())) current.pop_back();
      if (!current.empty()) parts.emplace_back();
      i += n;
      continue;
    }
    if (!(parts.back().empty() && is_filler(tokens[i]))) parts.back().push_back(tokens[i]);
    ++i;
  }
  while (parts.size() > 1 && parts.back().empty()) parts.pop_back();
  std::vector<std::string> clauses;
  for (auto& part : parts) {
    while (!part.empty() && is_filler(part.back())) part.pop_back();
    clauses.push_back(join(part));
  }
  if (lexicon && clauses.size() > 1) {
    const std::string subject = subject_of(clauses.front(), *lexicon);
    if (!subject.empty())
      for (size_t k = 1; k < clauses.size(); ++k)
        if (!clauses[k].empty() && !has_own_subject(clauses[k], *lexicon)) clauses[k] = subject + " " + clauses[k];
  }
  return clauses;
}

}  // namespace moddm
