// The uncased BERT tokenizer of pretrained sentence encoders (all-MiniLM-L6-v2 and bert-base-uncased): BERT's
// basic tokenisation, then greedy longest-match WordPiece over the encoder's vocab.txt. It reproduces Hugging Face
// `tokenizers` (BertNormalizer with lowercase, BertPreTokenizer, WordPiece, [CLS] ... [SEP]) id for id; the
// Unicode tables (categories, NFD, lower-casing, white space) are ICU's.
#pragma once
#include <cstdint>
#include <string>
#include <unordered_map>
#include <utility>
#include <vector>

namespace moddm {

class WordPieceTokenizer {
 public:
  // Reads a vocabulary with one token per line, the id being the line number (0-based). Throws std::runtime_error
  // naming the file and the problem (missing, empty line, duplicate token, no [UNK]/[CLS]/[SEP]) and what to do.
  static WordPieceTokenizer from_vocab_file(const std::string& path);
  // The same from tokens in id order; `source` names them in error messages.
  WordPieceTokenizer(std::vector<std::string> tokens, const std::string& source);

  // Word pieces of `text`, without [CLS]/[SEP]. Bytes that are not valid UTF-8 are dropped as U+FFFD is; the
  // special tokens written literally ("[MASK]") are read as those tokens, as the reference reads them.
  std::vector<std::string> tokenize(const std::string& text) const;
  // [CLS] ids... [SEP], the pieces cut so that at most `max_tokens` (>= 2) ids remain.
  std::vector<int64_t> encode(const std::string& text, int64_t max_tokens) const;

  int64_t size() const { return static_cast<int64_t>(tokens_.size()); }
  // Throws std::out_of_range for an id outside [0, size()).
  const std::string& token(int64_t id) const;
  int64_t pad_id() const { return pad_; }

 private:
  int64_t special_id(const std::string& token, const std::string& source) const;
  // Append the ids of every word of `text`, of one basic-tokenised word.
  void append_pieces(const std::string& text, std::vector<int64_t>& out) const;
  void word_pieces(const std::u32string& word, std::vector<int64_t>& out) const;

  std::vector<std::string> tokens_;
  std::unordered_map<std::string, int64_t> ids_;
  int64_t pad_ = 0, unknown_ = 0, cls_ = 0, sep_ = 0;
  std::vector<std::pair<std::string, int64_t>> specials_;  // [PAD], [UNK], [CLS], [SEP], [MASK] where present
};

// BERT's basic tokenisation: cleaned text (NUL, U+FFFD and control characters dropped, white space made a space),
// CJK ideographs spaced, accents stripped (NFD, marks Mn dropped), lower-cased, split at white space and around
// every punctuation character. The words WordPiece then splits, as code points.
std::vector<std::u32string> bert_basic_words(const std::string& text);

}  // namespace moddm
