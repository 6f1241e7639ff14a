// The BERT word-piece tokenizer: its rules on a small vocabulary, and ids identical to Hugging Face `tokenizers`
// with the encoder's vocabulary on every caption of both corpora and on wordpiece_hard_strings.json. The reference
// runs at test time (scripts/wordpiece_reference.py, with the pinned wheel scripts/fetch_text_encoder.py caches);
// without it the ids are checked against digests in wordpiece_reference_digests.json, which
//   MODDM_UPDATE_WORDPIECE_FIXTURE=1 build/native/tests/text_tests --gtest_filter='WordPieceReference.*'
// rewrites from the live reference.
#include "text/wordpiece_tokenizer.h"

#include <gtest/gtest.h>
#include <sys/wait.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>

#include "../motion/cmu_test_data.h"
#include "../motion/input_files.h"
#include "text/captions.h"
#include "text_encoder_dir.h"

namespace fs = std::filesystem;
using moddm::WordPieceTokenizer;
using moddm::testing::error_of;
using moddm::testing::scratch;
using moddm::testing::write;
using Pieces = std::vector<std::string>;

namespace {

WordPieceTokenizer small_tokenizer() {
  return WordPieceTokenizer({"[PAD]", "[UNK]", "[CLS]", "[SEP]", "[MASK]", "want", "##want", "##ed", "wa", "un",
                             "runn", "##ing", ",", "low", "lowest", "\xD0\xB6", "##\xD0\xB6"},
                            "test vocabulary");
}

std::string repeat(const std::string& s, int n) {
  std::string out;
  for (int i = 0; i < n; ++i) out += s;
  return out;
}

}  // namespace

TEST(WordPieceTokenizer, SplitsWordsGreedilyLongestFirst) {
  const auto t = small_tokenizer();
  EXPECT_EQ(t.tokenize("UNwant\xC3\xA9" "d,running"), (Pieces{"un", "##want", "##ed", ",", "runn", "##ing"}));
  EXPECT_EQ(t.tokenize("lowest low"), (Pieces{"lowest", "low"}));
  // A word with a piece the vocabulary lacks is [UNK] as a whole.
  EXPECT_EQ(t.tokenize("wantx want"), (Pieces{"[UNK]", "want"}));
}

TEST(WordPieceTokenizer, CleansLowerCasesStripsAccentsAndSplitsPunctuation) {
  EXPECT_EQ(moddm::bert_basic_words(" \tHeLLo!how  \n Are yoU?  "),
            (std::vector<std::u32string>{U"hello", U"!", U"how", U"are", U"you", U"?"}));
  EXPECT_EQ(moddm::bert_basic_words("H\xC3\xA9llo \xC3\x85ngstr\xC3\xB6m"),
            (std::vector<std::u32string>{U"hello", U"angstrom"}));
  EXPECT_TRUE(moddm::bert_basic_words("\xC2\xAD").empty());  // soft hyphen (Cf)
  EXPECT_TRUE(moddm::bert_basic_words(std::string("\0\x01\x7f", 3)).empty());
  // CJK ideographs are words of their own; kana is not spaced.
  EXPECT_EQ(moddm::bert_basic_words("a\xE4\xB8\xAD" "b\xE3\x81\x82"),
            (std::vector<std::u32string>{U"a", U"\u4e2d", U"b\u3042"}));
  // Unicode punctuation (P*) splits, as ASCII's does; "$" is ASCII punctuation although a symbol (Sc).
  EXPECT_EQ(moddm::bert_basic_words("\xC2\xBFqu\xC3\xA9?$5"),
            (std::vector<std::u32string>{U"\u00bf", U"que", U"?", U"$", U"5"}));
  EXPECT_EQ(small_tokenizer().tokenize("wa\xFFnt"), (Pieces{"want"}));  // invalid UTF-8 dropped
}

TEST(WordPieceTokenizer, CountsTheWordLimitInCodePoints) {
  const auto t = small_tokenizer();
  // "ж" is two bytes: 100 of them are 200 bytes but 100 code points, still split into pieces.
  const Pieces pieces = t.tokenize(repeat("\xD0\xB6", 100));
  ASSERT_EQ(pieces.size(), 100u);
  EXPECT_EQ(pieces[0], "\xD0\xB6");
  EXPECT_EQ(pieces[99], "##\xD0\xB6");
  EXPECT_EQ(t.tokenize(repeat("\xD0\xB6", 101)), (Pieces{"[UNK]"}));
}

TEST(WordPieceTokenizer, ReadsSpecialTokensAndAddsClsSepWithTruncation) {
  const auto t = small_tokenizer();
  EXPECT_EQ(t.tokenize("a[MASK]want"), (Pieces{"[UNK]", "[MASK]", "want"}));
  EXPECT_EQ(t.encode("want want want", 256), (std::vector<int64_t>{2, 5, 5, 5, 3}));
  EXPECT_EQ(t.encode("want want want", 4), (std::vector<int64_t>{2, 5, 5, 3}));
  EXPECT_EQ(t.encode("want", 2), (std::vector<int64_t>{2, 3}));
  EXPECT_EQ(t.encode("", 8), (std::vector<int64_t>{2, 3}));
  EXPECT_NE(error_of([&] { t.encode("want", 1); }).find("at least 2"), std::string::npos);
}

TEST(WordPieceTokenizer, RefusesBadVocabulariesSayingWhatToDo) {
  EXPECT_NE(error_of([] { WordPieceTokenizer::from_vocab_file("/nonexistent/vocab.txt"); })
                .find("scripts/fetch_text_encoder.py"),
            std::string::npos);
  EXPECT_NE(error_of([] { WordPieceTokenizer({"[UNK]", "[CLS]", "[SEP]", "a", "a"}, "v"); }).find("'a' twice"),
            std::string::npos);
  EXPECT_NE(error_of([] { WordPieceTokenizer({"[UNK]", "[CLS]", "", "[SEP]"}, "v"); }).find("empty line 3"),
            std::string::npos);
  EXPECT_NE(error_of([] { WordPieceTokenizer({"[PAD]", "[CLS]", "[SEP]", "a"}, "v"); }).find("no [UNK]"), std::string::npos);
  const std::string crlf = write(scratch("vocab-crlf.txt"), "[PAD]\r\n[UNK]\r\n[CLS]\r\n[SEP]\r\nwant\r\n");
  EXPECT_EQ(WordPieceTokenizer::from_vocab_file(crlf).tokenize("WANT"), (Pieces{"want"}));
}

namespace {

using TextSets = std::map<std::string, std::vector<std::string>>;
using IdSets = std::map<std::string, std::vector<std::vector<int64_t>>>;

// The strings compared with the reference: the hard strings, the CMU × HumanML3D captions, and for the
// Bandai-Namco sets three captions of every content × style label pair with their mirrored forms.
TextSets reference_texts() {
  TextSets sets;
  std::ifstream hard(fs::path(MODDM_SOURCE_DIR) / "native/tests/text/wordpiece_hard_strings.json");
  sets["hard"] = nlohmann::json::parse(hard).get<std::vector<std::string>>();
  for (const auto& row : moddm::test::cmu_table("captions.tsv")) sets["cmu"].push_back(row.at("caption"));
  for (const std::string& content : moddm::caption_content_labels())
    for (const std::string& style : moddm::caption_style_labels())
      for (const std::string& caption : moddm::captions_for_labels(content, style, 0, 3)) {
        sets["bandai"].push_back(caption);
        sets["bandai"].push_back(moddm::mirror_caption(caption));
      }
  return sets;
}

// Runs scripts/wordpiece_reference.py; false when `tokenizers` is not installed.
bool live_reference(const TextSets& sets, const std::string& tokenizer_json, IdSets& ids) {
  const std::string in = write(scratch("wordpiece-in.json"), nlohmann::json(sets).dump());
  const fs::path out = scratch("wordpiece-out.json");
  const std::string command = std::string("'") + MODDM_PYTHON + "' '" + MODDM_SOURCE_DIR +
                              "/scripts/wordpiece_reference.py' '" + tokenizer_json + "' '" + in + "' '" +
                              out.string() + "'";
  const int status = std::system(command.c_str());
  fs::remove(in);
  if (WIFEXITED(status) && WEXITSTATUS(status) == 77) return false;
  EXPECT_EQ(status, 0) << command;
  if (status == 0) ids = nlohmann::json::parse(std::ifstream(out)).get<IdSets>();
  fs::remove(out);
  return status == 0;
}

// FNV-1a over "id id ...\n" of every text in order.
std::string digest(const std::vector<std::vector<int64_t>>& ids) {
  uint64_t h = 1469598103934665603ull;
  for (const auto& row : ids) {
    std::string line;
    for (const int64_t id : row) line += std::to_string(id) + " ";
    line += "\n";
    for (const unsigned char c : line) h = (h ^ c) * 1099511628211ull;
  }
  char hex[17];
  std::snprintf(hex, sizeof hex, "%016llx", static_cast<unsigned long long>(h));
  return hex;
}

}  // namespace

TEST(WordPieceReference, IdsIdenticalToHuggingFaceOnCorporaAndHardStrings) {
  MODDM_REQUIRE_TEXT_ENCODER();
  MODDM_REQUIRE_CMU();
  const std::string dir = moddm::test::text_encoder_dir();
  const auto tokenizer = WordPieceTokenizer::from_vocab_file(dir + "/vocab.txt");
  const TextSets sets = reference_texts();
  IdSets native;
  for (const auto& [name, texts] : sets)
    for (const std::string& text : texts) native[name].push_back(tokenizer.encode(text, 1 << 20));

  IdSets reference;
  const bool live = live_reference(sets, dir + "/tokenizer.json", reference);
  if (live) {
    for (const auto& [name, texts] : sets) {
      ASSERT_EQ(reference[name].size(), texts.size());
      size_t agree = 0;
      for (size_t i = 0; i < texts.size(); ++i) {
        if (native[name][i] == reference[name][i]) {
          ++agree;
          continue;
        }
        std::string pieces;
        for (const int64_t id : reference[name][i]) pieces += " " + tokenizer.token(id);
        ADD_FAILURE() << name << " " << i << ": " << nlohmann::json(texts[i]).dump() << " reference:" << pieces
                      << "\n  native: " << nlohmann::json(tokenizer.tokenize(texts[i])).dump();
      }
      std::printf("%s: %zu of %zu texts tokenised as the reference does\n", name.c_str(), agree, texts.size());
    }
  }

  const fs::path fixture = fs::path(MODDM_SOURCE_DIR) / "native/tests/text/wordpiece_reference_digests.json";
  const char* update = std::getenv("MODDM_UPDATE_WORDPIECE_FIXTURE");
  if (live && update && std::string(update) == "1") {
    nlohmann::json digests;
    for (const auto& [name, ids] : reference) digests[name] = {{"texts", ids.size()}, {"digest", digest(ids)}};
    std::ofstream(fixture) << digests.dump(2) << "\n";
    return;
  }
  ASSERT_TRUE(fs::exists(fixture)) << fixture << " is missing; write it (see the top of this file)";
  const nlohmann::json digests = nlohmann::json::parse(std::ifstream(fixture));
  for (const auto& [name, ids] : native) {
    ASSERT_TRUE(digests.contains(name)) << fixture << " lacks the set " << name;
    EXPECT_EQ(digests[name]["texts"].get<size_t>(), ids.size())
        << name << ": the set changed since " << fixture << " was written; rewrite it (see the top of this file)";
    EXPECT_EQ(digests[name]["digest"].get<std::string>(), digest(ids))
        << name << ": the native ids differ from the reference's recorded in " << fixture
        << (live ? " although they match the live reference: rewrite the fixture (see the top of this file)"
                 : "; install tokenizers (scripts/fetch_text_encoder.py) to see which texts differ");
  }
}
