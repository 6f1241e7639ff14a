// The sentence encoder's network and directory on a tiny random BERT: padding and batching change nothing, the
// embeddings have unit length, a written directory loads back, and what is missing or wrong is named with what
// to do. Its accuracy against the released all-MiniLM-L6-v2 weights is tests/test_sentence_encoder.py's.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <filesystem>
#include <fstream>

#include "../motion/input_files.h"
#include "models/model_file.h"
#include "models/sentence_encoder.h"

namespace fs = std::filesystem;
using namespace moddm;
using moddm::testing::error_of;
using moddm::testing::scratch;

namespace {

const std::vector<std::string> kVocabulary = {"[PAD]", "[UNK]", "[CLS]", "[SEP]", "a", "person", "walks", "runs"};

SentenceEncoderConfig tiny_config() {
  SentenceEncoderConfig c;
  c.vocab_size = static_cast<int64_t>(kVocabulary.size());
  c.width = 8;
  c.layers = 2;
  c.heads = 2;
  c.intermediate = 16;
  c.max_positions = 16;
  c.max_tokens = 6;
  return c;
}

// A model directory holding a random tiny encoder; returns its network for comparison.
BertEncoder write_tiny_directory(const fs::path& dir) {
  torch::manual_seed(3);
  BertEncoder network(tiny_config());
  model_file::write_manifest(dir.string(), SentenceEncoder::kManifest,
                             {{"format", SentenceEncoder::kFormat},
                              {"format_version", SentenceEncoder::kFormatVersion},
                              {"config", tiny_config().to_json()}});
  model_file::save_tensors((dir / "sentence_encoder.pt").string(), model_file::module_tensors(*network));
  std::ofstream vocab(dir / "vocab.txt");
  for (const std::string& token : kVocabulary) vocab << token << "\n";
  return network;
}

}  // namespace

TEST(SentenceEncoder, PaddingAndBatchingChangeNothing) {
  torch::manual_seed(0);
  BertEncoder network(tiny_config());
  network->eval();
  torch::NoGradGuard no_grad;
  const auto ids = torch::tensor({2, 4, 5, 6, 3, 2, 7, 3, 0, 0}, torch::kInt64).view({2, 5});
  const auto valid = ids.ne(0);
  const SentenceFeatures batch = network->forward(ids, valid);
  const SentenceFeatures first = network->forward(ids.narrow(0, 0, 1), valid.narrow(0, 0, 1));
  const SentenceFeatures second = network->forward(ids.slice(1, 0, 3).narrow(0, 1, 1), valid.slice(1, 0, 3).narrow(0, 1, 1));
  EXPECT_TRUE(torch::allclose(batch.sentences[0], first.sentences[0], 1e-5, 1e-6));
  EXPECT_TRUE(torch::allclose(batch.sentences[1], second.sentences[0], 1e-5, 1e-6));
  EXPECT_TRUE(torch::allclose(batch.tokens[1].narrow(0, 0, 3), second.tokens[0], 1e-5, 1e-6));
  EXPECT_TRUE(torch::allclose(batch.sentences.norm(2, 1), torch::ones({2}), 1e-5, 1e-6));
}

TEST(SentenceEncoder, LoadsAWrittenDirectoryAndEncodesAsItsNetwork) {
  const fs::path dir = scratch("written/").parent_path();
  BertEncoder network = write_tiny_directory(dir);
  const auto encoder = SentenceEncoder::load(dir.string());
  // "walks" is a word piece; "persons" is not: [UNK]. max_tokens 6 keeps [CLS] + 4 pieces + [SEP].
  EXPECT_EQ(encoder->token_ids("A person walks"), (std::vector<int64_t>{2, 4, 5, 6, 3}));
  EXPECT_EQ(encoder->token_ids("persons runs runs runs runs"), (std::vector<int64_t>{2, 1, 7, 7, 7, 3}));
  const SentenceFeatures got = encoder->encode({"a person walks", "runs"});
  network->eval();
  torch::NoGradGuard no_grad;
  const SentenceFeatures want = network->forward(torch::tensor({2, 4, 5, 6, 3}, torch::kInt64).view({1, 5}),
                                                 torch::ones({1, 5}, torch::kBool));
  EXPECT_TRUE(torch::allclose(got.sentences[0], want.sentences[0], 1e-5, 1e-6));
  EXPECT_EQ(got.tokens.sizes(), (std::vector<int64_t>{2, 5, 8}));
  EXPECT_EQ(got.valid[1].sum().item<int64_t>(), 3);
  EXPECT_EQ(encoder->encode({}).sentences.sizes(), (std::vector<int64_t>{0, 8}));
}

TEST(SentenceEncoder, SaysWhatIsMissingOrWrongAndWhatToDo) {
  const fs::path dir = scratch("damaged/").parent_path();
  const std::string path = dir.string();
  EXPECT_NE(error_of([&] { SentenceEncoder::load(path); }).find("scripts/fetch_text_encoder.py"), std::string::npos);
  write_tiny_directory(dir);
  fs::remove(dir / "sentence_encoder.pt");
  const std::string missing = error_of([&] { SentenceEncoder::load(path); });
  EXPECT_NE(missing.find("missing weight file"), std::string::npos) << missing;
  EXPECT_NE(missing.find("fetch_text_encoder.py"), std::string::npos) << missing;
  write_tiny_directory(dir);
  std::ofstream(dir / "vocab.txt") << "[PAD]\n[UNK]\n[CLS]\n[SEP]\n";
  EXPECT_NE(error_of([&] { SentenceEncoder::load(path); }).find("holds 4 word pieces, the encoder's config 8"),
            std::string::npos);
  write_tiny_directory(dir);
  model_file::write_manifest(path, SentenceEncoder::kManifest,
                             {{"format", SentenceEncoder::kFormat},
                              {"format_version", SentenceEncoder::kFormatVersion},
                              {"config", {{"width", 8}}}});
  EXPECT_NE(error_of([&] { SentenceEncoder::load(path); }).find("\"vocab_size\" is missing"), std::string::npos);
}

TEST(SentenceEncoderConfig, RefusesFieldsOutOfRange) {
  SentenceEncoderConfig c = tiny_config();
  c.heads = 3;
  EXPECT_NE(error_of([&] { c.validate(); }).find("not a multiple of heads"), std::string::npos);
  c = tiny_config();
  c.max_tokens = 17;
  EXPECT_NE(error_of([&] { c.validate(); }).find("max_tokens must be in [2, max_positions = 16]"), std::string::npos);
  c = tiny_config();
  c.width = 1 << 20;
  EXPECT_NE(error_of([&] { c.validate(); }).find("width is 1048576, more than the limit"), std::string::npos);
  EXPECT_NO_THROW(SentenceEncoderConfig().validate());  // all-MiniLM-L6-v2
  EXPECT_EQ(SentenceEncoderConfig().network_values(), 22565376);  // its parameters but the unused pooler's
}
