#include "text/wordpiece_tokenizer.h"

#include <unicode/normalizer2.h>
#include <unicode/uchar.h>
#include <unicode/unistr.h>
#include <unicode/ustring.h>
#include <unicode/utf8.h>

#include <fstream>
#include <stdexcept>

namespace moddm {
namespace {

// Hugging Face's WordPiece makes a longer word [UNK] whole (counted in code points, not bytes).
constexpr size_t kMaxWordCodePoints = 100;

bool in_category(UChar32 c, uint32_t mask) { return (U_GET_GC_MASK(c) & mask) != 0; }

// Tab, newline and carriage return are white space to BERT; other controls, format characters, private use and
// surrogates are dropped. Unassigned code points (Cn) stay, as in the reference.
bool is_control(UChar32 c) {
  return c != '\t' && c != '\n' && c != '\r' && in_category(c, U_GC_CC_MASK | U_GC_CF_MASK | U_GC_CO_MASK | U_GC_CS_MASK);
}

bool is_punctuation(UChar32 c) {
  const bool ascii = (c >= 33 && c <= 47) || (c >= 58 && c <= 64) || (c >= 91 && c <= 96) || (c >= 123 && c <= 126);
  return ascii || in_category(c, U_GC_P_MASK);
}

// The ideograph blocks of Hugging Face's BertNormalizer, which skips U+2B820..2B91F (checked against it).
bool is_cjk_ideograph(UChar32 c) {
  return (c >= 0x4E00 && c <= 0x9FFF) || (c >= 0x3400 && c <= 0x4DBF) || (c >= 0x20000 && c <= 0x2A6DF) ||
         (c >= 0x2A700 && c <= 0x2B73F) || (c >= 0x2B740 && c <= 0x2B81F) || (c >= 0x2B920 && c <= 0x2CEAF) ||
         (c >= 0xF900 && c <= 0xFAFF) || (c >= 0x2F800 && c <= 0x2FA1F);
}

std::u32string cleaned(const std::string& text) {
  std::u32string out;
  const auto* bytes = reinterpret_cast<const uint8_t*>(text.data());
  const int32_t length = static_cast<int32_t>(text.size());
  for (int32_t i = 0; i < length;) {
    UChar32 c;
    U8_NEXT(bytes, i, length, c);
    if (c < 0 || c == 0 || c == 0xFFFD || is_control(c)) continue;
    if (u_isUWhiteSpace(c)) {
      out += U' ';
    } else if (is_cjk_ideograph(c)) {
      out += U' ';
      out += static_cast<char32_t>(c);
      out += U' ';
    } else {
      out += static_cast<char32_t>(c);
    }
  }
  return out;
}

icu::UnicodeString utf16(const std::u32string& s) {
  return icu::UnicodeString::fromUTF32(reinterpret_cast<const UChar32*>(s.data()), static_cast<int32_t>(s.size()));
}

// NFD over the whole text, then the non-spacing marks dropped and each code point lower-cased on its own (full
// mappings, no context: a final capital sigma becomes σ, as the reference's per-character lower-casing does).
std::u32string stripped_lower(const std::u32string& text) {
  UErrorCode status = U_ZERO_ERROR;
  const icu::Normalizer2* nfd = icu::Normalizer2::getNFDInstance(status);
  icu::UnicodeString decomposed;
  if (U_SUCCESS(status)) decomposed = nfd->normalize(utf16(text), status);
  if (U_FAILURE(status)) throw std::runtime_error(std::string("ICU normalisation failed: ") + u_errorName(status));
  std::u32string out;
  for (int32_t i = 0; i < decomposed.length(); i = decomposed.moveIndex32(i, 1)) {
    const UChar32 c = decomposed.char32At(i);
    if (in_category(c, U_GC_MN_MASK)) continue;
    if (c < 0x80) {
      out += static_cast<char32_t>(c >= 'A' && c <= 'Z' ? c + ('a' - 'A') : c);
      continue;
    }
    UChar source[2], lower[8];
    int32_t n = 0;
    U16_APPEND_UNSAFE(source, n, c);
    status = U_ZERO_ERROR;
    const int32_t m = u_strToLower(lower, 8, source, n, "", &status);
    if (U_FAILURE(status)) throw std::runtime_error(std::string("ICU lower-casing failed: ") + u_errorName(status));
    for (int32_t j = 0; j < m;) {
      UChar32 l;
      U16_NEXT(lower, j, m, l);
      out += static_cast<char32_t>(l);
    }
  }
  return out;
}

std::string utf8(const std::u32string& s, size_t begin, size_t end) {
  std::string out;
  for (size_t i = begin; i < end; ++i) {
    uint8_t buffer[U8_MAX_LENGTH];
    int32_t n = 0;
    U8_APPEND_UNSAFE(buffer, n, static_cast<UChar32>(s[i]));
    out.append(reinterpret_cast<const char*>(buffer), n);
  }
  return out;
}

}  // namespace

std::vector<std::u32string> bert_basic_words(const std::string& text) {
  const std::u32string normalized = stripped_lower(cleaned(text));
  std::vector<std::u32string> words;
  std::u32string word;
  auto flush = [&] {
    if (!word.empty()) words.push_back(std::move(word));
    word.clear();
  };
  for (const char32_t c : normalized) {
    if (u_isUWhiteSpace(static_cast<UChar32>(c))) {
      flush();
    } else if (is_punctuation(static_cast<UChar32>(c))) {
      flush();
      words.emplace_back(1, c);
    } else {
      word += c;
    }
  }
  flush();
  return words;
}

WordPieceTokenizer WordPieceTokenizer::from_vocab_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in)
    throw std::runtime_error("cannot read the text encoder's vocabulary " + path +
                             "; install the text encoder with scripts/fetch_text_encoder.py");
  std::vector<std::string> tokens;
  for (std::string line; std::getline(in, line);) {
    if (!line.empty() && line.back() == '\r') line.pop_back();
    tokens.push_back(line);
  }
  return WordPieceTokenizer(std::move(tokens), path);
}

WordPieceTokenizer::WordPieceTokenizer(std::vector<std::string> tokens, const std::string& source)
    : tokens_(std::move(tokens)) {
  const std::string fix = "; install the text encoder again with scripts/fetch_text_encoder.py";
  if (tokens_.empty()) throw std::runtime_error("the vocabulary " + source + " is empty" + fix);
  for (size_t id = 0; id < tokens_.size(); ++id) {
    if (tokens_[id].empty())
      throw std::runtime_error("the vocabulary " + source + " has an empty line " + std::to_string(id + 1) + fix);
    if (!ids_.emplace(tokens_[id], static_cast<int64_t>(id)).second)
      throw std::runtime_error("the vocabulary " + source + " lists '" + tokens_[id] + "' twice (line " +
                               std::to_string(id + 1) + ")" + fix);
  }
  pad_ = special_id("[PAD]", source);
  unknown_ = special_id("[UNK]", source);
  cls_ = special_id("[CLS]", source);
  sep_ = special_id("[SEP]", source);
  for (const char* token : {"[PAD]", "[UNK]", "[CLS]", "[SEP]", "[MASK]"})
    if (const auto it = ids_.find(token); it != ids_.end()) specials_.emplace_back(it->first, it->second);
}

int64_t WordPieceTokenizer::special_id(const std::string& token, const std::string& source) const {
  const auto it = ids_.find(token);
  if (it == ids_.end())
    throw std::runtime_error("the vocabulary " + source + " has no " + token +
                             " token: it is not a BERT word-piece vocabulary; install the text encoder again with "
                             "scripts/fetch_text_encoder.py");
  return it->second;
}

const std::string& WordPieceTokenizer::token(int64_t id) const {
  if (id < 0 || id >= size())
    throw std::out_of_range("word piece id " + std::to_string(id) + " outside [0, " + std::to_string(size()) + ")");
  return tokens_[id];
}

void WordPieceTokenizer::word_pieces(const std::u32string& word, std::vector<int64_t>& out) const {
  if (word.size() > kMaxWordCodePoints) {
    out.push_back(unknown_);
    return;
  }
  const size_t first = out.size();
  for (size_t start = 0; start < word.size();) {
    // Longest match first, cut at code points.
    size_t end = word.size();
    int64_t id = -1;
    for (; end > start; --end) {
      const auto it = ids_.find((start > 0 ? "##" : "") + utf8(word, start, end));
      if (it != ids_.end()) {
        id = it->second;
        break;
      }
    }
    if (id < 0) {
      out.resize(first);
      out.push_back(unknown_);
      return;
    }
    out.push_back(id);
    start = end;
  }
}

void WordPieceTokenizer::append_pieces(const std::string& text, std::vector<int64_t>& out) const {
  // Special tokens written in the text are those tokens (matched before any normalisation, as the reference's
  // added tokens are), the text between them is tokenised.
  for (size_t begin = 0;;) {
    size_t found = std::string::npos;
    const std::pair<std::string, int64_t>* special = nullptr;
    for (const auto& candidate : specials_) {
      const size_t at = text.find(candidate.first, begin);
      if (at < found) {  // no special token is a prefix of another: the first match is the only one there
        found = at;
        special = &candidate;
      }
    }
    for (const std::u32string& word : bert_basic_words(text.substr(begin, found - begin))) word_pieces(word, out);
    if (!special) return;
    out.push_back(special->second);
    begin = found + special->first.size();
  }
}

std::vector<std::string> WordPieceTokenizer::tokenize(const std::string& text) const {
  std::vector<int64_t> ids;
  append_pieces(text, ids);
  std::vector<std::string> pieces;
  for (const int64_t id : ids) pieces.push_back(tokens_[id]);
  return pieces;
}

std::vector<int64_t> WordPieceTokenizer::encode(const std::string& text, int64_t max_tokens) const {
  if (max_tokens < 2) throw std::invalid_argument("max_tokens must be at least 2 ([CLS] and [SEP]), got " +
                                                  std::to_string(max_tokens));
  std::vector<int64_t> ids{cls_};
  append_pieces(text, ids);
  if (static_cast<int64_t>(ids.size()) > max_tokens - 1) ids.resize(max_tokens - 1);
  ids.push_back(sep_);
  return ids;
}

}  // namespace moddm
