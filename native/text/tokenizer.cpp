#include "text/tokenizer.h"

#include <cctype>
#include <cstring>

namespace moddm {
namespace {

bool is_ascii_letter(char c) { return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z'); }
bool is_digit(char c) { return c >= '0' && c <= '9'; }

// Folds typographic punctuation to ASCII and lower-cases ASCII and Latin-1 letters, keeping other UTF-8 intact.
std::string normalise(const std::string& in) {
  struct Fold {
    const char* utf8;
    const char* ascii;
  };
  static const Fold folds[] = {
      {"\xE2\x80\x98", "'"},  {"\xE2\x80\x99", "'"},  {"\xE2\x80\x9B", "'"},  {"\xC2\xB4", "'"},
      {"\xE2\x80\x9C", "\""}, {"\xE2\x80\x9D", "\""}, {"\xE2\x80\x9E", "\""}, {"\xC2\xAB", "\""},
      {"\xC2\xBB", "\""},     {"\xE2\x80\x90", "-"},  {"\xE2\x80\x91", "-"},  {"\xE2\x80\x92", " - "},
      {"\xE2\x80\x93", " - "}, {"\xE2\x80\x94", " - "}, {"\xE2\x80\x95", " - "}, {"\xE2\x88\x92", "-"},
      {"\xE2\x80\xA6", "..."}, {"\xC2\xA0", " "},      {"\xE2\x80\x8B", ""},
  };
  std::string out;
  out.reserve(in.size());
  for (size_t i = 0; i < in.size();) {
    const unsigned char c = static_cast<unsigned char>(in[i]);
    if (c < 0x80) {
      out += static_cast<char>(std::tolower(c));
      ++i;
      continue;
    }
    bool folded = false;
    for (const Fold& f : folds) {
      const size_t n = std::strlen(f.utf8);
      if (in.compare(i, n, f.utf8) == 0) {
        out += f.ascii;
        i += n;
        folded = true;
        break;
      }
    }
    if (folded) continue;
    // Latin-1 capitals U+00C0..U+00DE (except U+00D7) are C3 80..C3 9E; lower case is +0x20 on the 2nd byte.
    if (c == 0xC3 && i + 1 < in.size()) {
      const unsigned char d = static_cast<unsigned char>(in[i + 1]);
      out += static_cast<char>(c);
      out += static_cast<char>((d >= 0x80 && d <= 0x9E && d != 0x97) ? d + 0x20 : d);
      i += 2;
      continue;
    }
    out += static_cast<char>(c);
    ++i;
  }
  return out;
}

bool is_word_byte(char c) { return is_ascii_letter(c) || (static_cast<unsigned char>(c) >= 0x80); }

// Splits a word that may carry a clitic: "person's" -> "person" "'s", "don't" -> "do" "n't".
void push_word(std::string word, std::vector<std::string>& out) {
  static const char* suffixes[] = {"'s", "'re", "'ve", "'ll", "'d", "'m"};
  if (word.size() > 3 && word.compare(word.size() - 3, 3, "n't") == 0) {
    out.push_back(word.substr(0, word.size() - 3));
    out.push_back("n't");
    return;
  }
  for (const char* s : suffixes) {
    const size_t n = std::strlen(s);
    if (word.size() > n && word.compare(word.size() - n, n, s) == 0) {
      out.push_back(word.substr(0, word.size() - n));
      out.push_back(s);
      return;
    }
  }
  out.push_back(std::move(word));
}

}  // namespace

std::vector<std::string> tokenize_caption(const std::string& caption) {
  const std::string s = normalise(caption);
  std::vector<std::string> tokens;
  size_t i = 0;
  const size_t n = s.size();
  while (i < n) {
    const char c = s[i];
    if (std::isspace(static_cast<unsigned char>(c))) {
      ++i;
    } else if (is_digit(c)) {
      // Digits with inner '.' or ',' followed by a digit form one number.
      size_t j = i;
      while (j < n && (is_digit(s[j]) || ((s[j] == '.' || s[j] == ',') && j + 1 < n && is_digit(s[j + 1])))) ++j;
      tokens.push_back(s.substr(i, j - i));
      i = j;
    } else if (is_word_byte(c)) {
      std::string word;
      size_t j = i;
      while (j < n) {
        if (is_word_byte(s[j])) {
          word += s[j++];
        } else if (s[j] == '-' && j + 1 < n && is_word_byte(s[j + 1])) {
          ++j;  // inner hyphen dropped, as HumanML3D's text processing does
        } else if (s[j] == '\'' && j + 1 < n && is_word_byte(s[j + 1])) {
          word += s[j++];
        } else {
          break;
        }
      }
      push_word(std::move(word), tokens);
      i = j;
    } else if (c == '\'' && i + 1 < n && is_word_byte(s[i + 1])) {
      // A clitic after a space or a quote opening a word: keep "'s" whole, otherwise the quote alone.
      size_t j = i + 1;
      while (j < n && is_word_byte(s[j])) ++j;
      const std::string rest = s.substr(i, j - i);
      if (rest == "'s" || rest == "'re" || rest == "'ve" || rest == "'ll" || rest == "'d" || rest == "'m") {
        tokens.push_back(rest);
        i = j;
      } else {
        tokens.push_back("'");
        ++i;
      }
    } else if (c == '.' && i + 2 < n && s[i + 1] == '.' && s[i + 2] == '.') {
      tokens.push_back("...");
      i += 3;
    } else {
      tokens.push_back(std::string(1, c));
      ++i;
    }
  }
  return tokens;
}

bool is_alphabetic_token(const std::string& token) {
  if (token.empty()) return false;
  for (char c : token)
    if (!is_ascii_letter(c)) return false;
  return true;
}

bool is_numeric_token(const std::string& token) {
  if (token.empty() || !is_digit(token.front()) || !is_digit(token.back())) return false;
  for (char c : token)
    if (!is_digit(c) && c != '.' && c != ',') return false;
  return true;
}

}  // namespace moddm
