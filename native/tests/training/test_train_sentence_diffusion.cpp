// A diffusion model that reads captions through the pretrained sentence encoder (models/text_encoder, installed by
// scripts/fetch_text_encoder.py): it trains on the encoder's features, resumes, writes a model that names its
// encoder, generates from sentences it never saw, and refuses an encoder other than the one it was trained with.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>

#include "../motion/input_files.h"
#include "models/model_file.h"
#include "models/motion_generator.h"
#include "tiny_setup.h"
#include "training/train_diffusion.h"

namespace fs = std::filesystem;

namespace moddm {
namespace {

using moddm::testing::error_of;

const fs::path kEncoder = fs::path(MODDM_SOURCE_DIR) / "models" / "text_encoder";

TrainDiffusionOptions sentence_options(const TinySetup& s, int64_t iterations) {
  TrainDiffusionOptions o = s.options(iterations);
  o.text_encoder = kEncoder.string();
  return o;
}

// Trains `o` for its 40 steps (validations at 20 and 40), expects the validation loss to fall and a reloaded model
// to generate the same tokens as the one just written; the model's manifest.
nlohmann::json train_and_reload(const TrainDiffusionOptions& o) {
  train_diffusion(o);
  const fs::path model = o.model_dir;
  const std::vector<double> val = validation_losses(model / kDiffusionTrainLog);
  EXPECT_EQ(val.size(), 2u);
  if (val.size() == 2) EXPECT_LT(val.back(), val.front());
  GenerationRequest req;
  req.prompt = "a person walks to the left";
  req.seconds = 2.4;
  req.sampling.steps = 10;
  req.sampling.seed = 2;
  EXPECT_TRUE(torch::equal(MotionGenerator::load(model.string())->generate(req).tokens,
                           MotionGenerator::load(model.string())->generate(req).tokens))
      << "a reloaded model generates the same tokens";
  nlohmann::json manifest;
  std::ifstream(model / kDiffusionManifest) >> manifest;
  return manifest;
}

class TrainSentenceDiffusion : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_TRUE(fs::exists(kEncoder / SentenceEncoder::kManifest))
        << kEncoder << " is missing: scripts/test.sh installs it (python3 scripts/fetch_text_encoder.py)";
  }
};

TEST_F(TrainSentenceDiffusion, TrainsResumesAndGeneratesFromUnseenSentences) {
  TinySetup s;
  auto o = sentence_options(s, 60);
  o.stop_after = 40;
  TrainDiffusionResult first = train_diffusion(o);
  EXPECT_EQ(first.step, 40);
  o.stop_after = 0;
  o.resume = true;
  o.text_encoder.clear();  // the checkpoint names its encoder; the shipped one is found
  TrainDiffusionResult r = train_diffusion(o);
  EXPECT_EQ(r.step, 60);
  const std::vector<double> val = validation_losses(s.model / kDiffusionTrainLog);
  ASSERT_EQ(val.size(), 3u) << "validations at steps 20, 40 and 60, none repeated by the resume";
  EXPECT_LT(val.back(), 0.8 * val.front());

  std::ifstream in(s.model / kDiffusionManifest);
  const nlohmann::json manifest = nlohmann::json::parse(in);
  const nlohmann::json& condition = manifest["config"]["sentence_condition"];
  EXPECT_EQ(condition["encoder"]["model"], "sentence-transformers/all-MiniLM-L6-v2");
  EXPECT_EQ(condition["encoder"]["width"], 384);
  EXPECT_EQ(condition["encoder"]["safetensors_sha256"].get<std::string>().size(), 64u);
  EXPECT_FALSE(manifest["config"].contains("text_encoder"));
  EXPECT_EQ(manifest["training"]["train_captions"], 20);

  auto generator = MotionGenerator::load(s.model.string());
  GenerationRequest req;
  req.prompt = "somebody hops into the air";  // no word of it is in the training captions
  req.seconds = 2.4;
  req.count = 2;
  req.sampling.steps = 10;
  req.sampling.seed = 4;
  GenerationResult out = generator->generate(req);
  EXPECT_EQ(out.tokens.sizes(), (std::vector<int64_t>{2, 12}));
  EXPECT_TRUE(out.word_mappings.empty()) << "no word is rewritten: the encoder reads every word";
  EXPECT_TRUE(torch::equal(out.tokens, generator->generate(req).tokens)) << "deterministic for a seed";
  req.prompt = "";
  EXPECT_EQ(generator->generate(req).tokens.size(1), 12) << "unconditional";
  req.prompt = "walks slowly, then plays the guitar";
  req.seconds = 6.0;
  const GenerationResult chained = generator->generate(req);
  ASSERT_EQ(chained.segments.size(), 2u);
  // What it knows, per clause: ten training recordings of each caption, none of a guitar.
  ASSERT_EQ(chained.coverage.size(), 2u);
  ASSERT_TRUE(chained.coverage[0].repertoire && chained.coverage[1].repertoire);
  EXPECT_FALSE(chained.coverage[0].repertoire->outside) << chained.coverage[0].repertoire->message;
  EXPECT_EQ(chained.coverage[0].repertoire->support, 10);
  const RepertoireReport& guitar = *chained.coverage[1].repertoire;
  EXPECT_TRUE(guitar.outside);
  EXPECT_LT(guitar.similarity, Repertoire::kDefaultMinSimilarity);
  EXPECT_NE(guitar.message.find("is outside what this model knows"), std::string::npos) << guitar.message;
  EXPECT_FALSE(guitar.nearest.empty());
  EXPECT_EQ(coverage_messages(chained.coverage[1]), std::vector<std::string>{guitar.message});
  EXPECT_TRUE(generator->coverage("a person jumps up").front().repertoire.has_value());
  EXPECT_TRUE(generator->encode_prompt("a person jumps up").ids.empty()) << "no vocabulary to read words with";
}

// Trainable layers over the encoder's features: trained with the rest, written with the model and read back; a
// manifest that drops them no longer matches its weights, and asking for them without an encoder is refused.
TEST_F(TrainSentenceDiffusion, LayersOverTheEncoderFeaturesTrainAndTravelWithTheModel) {
  TinySetup s;
  auto o = sentence_options(s, 40);
  o.sentence_layers = 1;
  nlohmann::json manifest = train_and_reload(o);
  EXPECT_EQ(manifest["config"]["sentence_condition"]["layers"], 1);

  manifest["config"]["sentence_condition"]["layers"] = 0;
  std::ofstream(s.model / kDiffusionManifest) << manifest.dump();
  const std::string error = error_of([&] { MotionGenerator::load(s.model.string()); });
  EXPECT_NE(error.find("holds unexpected tensor 'sentence_condition."), std::string::npos) << error;

  TrainDiffusionOptions plain = s.options(5);
  plain.sentence_layers = 1;
  EXPECT_NE(error_of([&] { train_diffusion(plain); }).find("--sentence-layers goes with --text-encoder"),
            std::string::npos);
}

// A lexicon holds the word pieces of at least --min-word-count distinct training captions, learns offsets for them
// with the rest of the model and travels with it; it needs the encoder whose pieces it names.
TEST_F(TrainSentenceDiffusion, LexiconLearnsOffsetsForTheTrainingCaptionsPieces) {
  const auto encoder = SentenceEncoder::load(kEncoder.string());
  const std::vector<int64_t> shared = caption_lexicon(
      *encoder, {"a person walks", "a person runs", "a person walks", "a person walks"}, 2);
  std::vector<int64_t> expected = encoder->token_ids("a person");
  expected = {expected.begin() + 1, expected.end() - 1};
  std::sort(expected.begin(), expected.end());
  EXPECT_EQ(shared, expected) << "'walks' is in one distinct caption, however often it repeats";

  TinySetup s;
  auto o = sentence_options(s, 40);
  o.sentence_lexicon = true;
  o.word_dropout = 0.2;
  nlohmann::json manifest = train_and_reload(o);
  const nlohmann::json& lexicon = manifest["config"]["sentence_condition"]["lexicon"];
  EXPECT_DOUBLE_EQ(lexicon["dropout"].get<double>(), 0.2);
  const std::vector<int64_t> pieces = lexicon["pieces"].get<std::vector<int64_t>>();
  auto holds = [&](const std::string& word) {
    return std::binary_search(pieces.begin(), pieces.end(), encoder->token_ids(word).at(1));
  };
  EXPECT_TRUE(holds("walks") && holds("jumps") && holds("person")) << "the training captions' pieces";
  EXPECT_FALSE(holds("left")) << "no training caption says left";
  Vocabulary vocabulary;
  nlohmann::json read_manifest;
  const MotionDiffusion trained = load_diffusion(s.model.string(), vocabulary, read_manifest);
  const torch::Tensor offsets = model_file::module_tensors(*trained).at("sentence_condition.lexicon.weight");
  EXPECT_EQ(offsets.size(0), int64_t(pieces.size()) + 1);
  EXPECT_GT(offsets.abs().sum().item<double>(), 0.0) << "offsets learnt from zero";
  EXPECT_EQ(offsets[0].abs().sum().item<double>(), 0.0) << "the row of pieces outside the lexicon stays zero";

  nlohmann::json& stored = manifest["config"]["sentence_condition"]["lexicon"]["pieces"];
  stored[stored.size() - 1] = encoder->config().vocab_size;  // as many pieces, the last beyond the vocabulary
  std::ofstream(s.model / kDiffusionManifest) << manifest.dump();
  const std::string error = error_of([&] { MotionGenerator::load(s.model.string()); });
  EXPECT_NE(error.find("its lexicon names word piece 30522"), std::string::npos) << error;

  TrainDiffusionOptions plain = s.options(5);
  plain.sentence_lexicon = true;
  EXPECT_NE(error_of([&] { train_diffusion(plain); }).find("--sentence-lexicon goes with --text-encoder"),
            std::string::npos);
}

// Six walks worded differently and one jump: balanced by meaning, the jump is drawn more often than any walk. A
// model with its own vocabulary has no sentence embeddings to compare, and training it so is refused.
TEST_F(TrainSentenceDiffusion, CaptionBalanceDrawsARareKindOfMotionMoreOften) {
  const std::vector<std::string> texts = {
      "a person walks forward",       "someone walks forwards slowly", "a man walks ahead",
      "the person walks straight on", "a person is walking forward",   "a woman walks forward at a steady pace",
      "a person jumps up in the air"};
  const auto encoder = SentenceEncoder::load(kEncoder.string());
  const CaptionFeatureTable table = CaptionFeatureTable::encode(*encoder, texts, 64);
  std::vector<TokenSegment> segments;
  for (const std::string& text : texts) {
    TokenSegment s;
    s.caption_row = table.find(text);
    segments.push_back(s);
  }
  EXPECT_EQ(caption_rarity_weights(segments, table, 0.0), std::vector<double>(texts.size(), 1.0));
  const std::vector<double> w = caption_rarity_weights(segments, table, 1.0);
  ASSERT_EQ(w.size(), texts.size());
  EXPECT_DOUBLE_EQ(w.back(), 1.0) << "no other caption means a jump";
  for (size_t i = 0; i + 1 < w.size(); ++i) {
    EXPECT_LT(w[i], 0.5) << texts[i] << ": several walks are near it";
    EXPECT_GE(w[i], 1.0 / 6) << texts[i] << ": at most the six walks are near it";
  }
  const std::vector<double> half = caption_rarity_weights(segments, table, 0.5);
  for (size_t i = 0; i < w.size(); ++i) EXPECT_NEAR(half[i], std::sqrt(w[i]), 1e-12);
  segments.front().caption_row = -1;
  EXPECT_THROW(caption_rarity_weights(segments, table, 0.5), std::invalid_argument);

  TinySetup s;
  TrainDiffusionOptions o = s.options(10);
  o.caption_balance = 0.5;
  EXPECT_NE(error_of([&] { train_diffusion(o); }).find("--caption-balance needs a model that reads sentences"),
            std::string::npos);
}

TEST(Repertoire, RecordingOfAClipDropsMirrorSpanAndWindow) {
  EXPECT_EQ(recording_of_clip("Mdataset-1_walk_normal_001_w2"), "dataset-1_walk_normal_001");
  EXPECT_EQ(recording_of_clip("dataset-2_run_active_029"), "dataset-2_run_active_029");
  EXPECT_EQ(recording_of_clip("01_01_s0_w1"), "01_01");
  EXPECT_EQ(recording_of_clip("M01_01_s1"), "01_01");
  EXPECT_EQ(recording_of_clip("M"), "M");
}

// The training walks last 2.4 to 3.2 s (median 2.8 s): asked for, 6 s of walking is sampled in pieces no longer
// than that, each continuing the last; 2.8 s, a clause outside the repertoire, a request without pieces and a
// repertoire of format version 1 (no clip lengths) keep one window.
TEST_F(TrainSentenceDiffusion, ALongClauseIsSampledInPiecesNoLongerThanItsTrainingClips) {
  TinySetup s;
  train_diffusion(sentence_options(s, 20));
  auto generator = MotionGenerator::load(s.model.string());
  const RepertoireReport walk = *generator->clause_coverage("a person walks slowly").repertoire;
  EXPECT_DOUBLE_EQ(walk.clip_seconds, 2.8);
  GenerationRequest req;
  req.prompt = "a person walks slowly";
  req.seconds = 6.0;
  req.sampling.steps = 5;
  EXPECT_EQ(generator->plan_segments(req)[0].piece_tokens, 0) << "pieces are asked for";
  req.pieces = true;
  std::vector<PlannedSegment> plan = generator->plan_segments(req);
  ASSERT_EQ(plan.size(), 1u);
  EXPECT_EQ(plan[0].piece_tokens, 14);
  const std::vector<TimelineWindow> windows = generator->plan_windows(req);
  ASSERT_EQ(windows.size(), 3u) << "30 tokens in pieces of at most 14";
  for (const TimelineWindow& w : windows) EXPECT_LE(w.end_new - w.first_new, 14);
  const GenerationResult pieces = generator->generate(req);
  EXPECT_EQ(pieces.segments[0].piece_tokens, 14);
  EXPECT_EQ(pieces.tokens.size(1), 30);

  req.seconds = 2.8;
  EXPECT_EQ(generator->plan_segments(req)[0].piece_tokens, 0) << "no longer than the training walks";
  req.seconds = 6.0;
  req.prompt = "plays the guitar";
  EXPECT_EQ(generator->plan_segments(req)[0].piece_tokens, 0) << "nothing near it says how long it lasts";
  req.prompt = "a person walks slowly";
  req.pieces = false;
  EXPECT_EQ(generator->plan_segments(req)[0].piece_tokens, 0);
  EXPECT_EQ(generator->plan_windows(req).size(), 1u);
  EXPECT_FALSE(torch::equal(generator->generate(req).tokens, pieces.tokens));

  std::ifstream in(s.model / Repertoire::kManifest);
  nlohmann::json repertoire = nlohmann::json::parse(in);
  repertoire["caption_seconds"] = nlohmann::json::array();
  model_file::write_manifest(s.model.string(), Repertoire::kManifest, repertoire);
  const std::string no_lengths = error_of([&] { MotionGenerator::load(s.model.string()); });
  EXPECT_NE(no_lengths.find("lengths"), std::string::npos) << no_lengths;
  repertoire.erase("caption_seconds");
  model_file::write_manifest(s.model.string(), Repertoire::kManifest, repertoire);
  const std::string missing = error_of([&] { MotionGenerator::load(s.model.string()); });
  EXPECT_NE(missing.find("caption_seconds"), std::string::npos) << missing;
  EXPECT_NE(missing.find("moddm model repertoire"), std::string::npos) << missing;
  repertoire["format_version"] = 1;
  model_file::write_manifest(s.model.string(), Repertoire::kManifest, repertoire);
  auto version_1 = MotionGenerator::load(s.model.string());
  EXPECT_EQ(version_1->clause_coverage("a person walks slowly").repertoire->clip_seconds, 0.0);
  req.pieces = true;
  EXPECT_EQ(version_1->plan_windows(req).size(), 1u);
  EXPECT_FALSE(version_1->clause_coverage("a person walks slowly").repertoire->outside);
  req.lengths_from_text = true;
  const std::string unrecorded = error_of([&] { version_1->plan_segments(req); });
  EXPECT_NE(unrecorded.find("moddm model repertoire"), std::string::npos) << unrecorded;
  const fs::path exported = s.root / "exported";
  Repertoire::load(s.model.string()).save(exported.string());  // as `moddm model export` copies it
  std::ifstream exported_in(exported / Repertoire::kManifest);
  EXPECT_EQ(nlohmann::json::parse(exported_in)["format_version"], 1) << "written back without lengths it never had";
  EXPECT_FALSE(Repertoire::load(exported.string()).records_seconds());
}

// Lengths from the text: each clause lasts as long as the training clips near it (walks and jumps 2.8 s, 14
// tokens), a clause outside the repertoire keeps its share of the request's seconds, and a model with its own
// vocabulary, which records no clip lengths, says what to give instead.
TEST_F(TrainSentenceDiffusion, LengthsFromTheTextAreThoseOfTheTrainingClipsNearEachClause) {
  TinySetup s;
  train_diffusion(sentence_options(s, 20));
  auto generator = MotionGenerator::load(s.model.string());
  GenerationRequest req;
  req.prompt = "a person walks slowly, then a person jumps up and then plays the guitar";
  req.seconds = 15.0;  // 75 tokens: 25 per clause
  req.sampling.steps = 5;
  const auto tokens_of = [](const std::vector<PlannedSegment>& plan) {
    std::vector<int64_t> out;
    for (const PlannedSegment& segment : plan) out.push_back(segment.tokens);
    return out;
  };
  EXPECT_EQ(tokens_of(generator->plan_segments(req)), (std::vector<int64_t>{25, 25, 25}));
  req.lengths_from_text = true;
  EXPECT_EQ(tokens_of(generator->plan_segments(req)), (std::vector<int64_t>{14, 14, 25}));
  const GenerationResult result = generator->generate(req);
  EXPECT_EQ(result.tokens.size(1), 53);
  EXPECT_EQ(tokens_of(result.segments), (std::vector<int64_t>{14, 14, 25}));
  req.segments = {{"a person walks slowly", 4.0}};
  EXPECT_EQ(tokens_of(generator->plan_segments(req)), (std::vector<int64_t>{20})) << "segments keep their lengths";

  const fs::path own_vocabulary = s.tokenizer_copy("own_vocabulary");
  auto o = s.options(5);
  o.model_dir = own_vocabulary.string();
  train_diffusion(o);
  req.segments.clear();
  const std::string refused = error_of([&] { MotionGenerator::load(own_vocabulary.string())->plan_segments(req); });
  EXPECT_NE(refused.find("reads sentences"), std::string::npos) << refused;
  EXPECT_NE(refused.find("in seconds instead"), std::string::npos) << refused;
}

TEST_F(TrainSentenceDiffusion, RefusesAnotherEncoderThanItsOwn) {
  TinySetup s;
  train_diffusion(sentence_options(s, 20));
  std::ifstream in(s.model / kDiffusionManifest);
  nlohmann::json manifest = nlohmann::json::parse(in);
  const std::string condition_hash = manifest["config"]["sentence_condition"]["encoder"]["safetensors_sha256"];
  manifest["config"]["sentence_condition"]["encoder"]["safetensors_sha256"] = std::string(64, '0');
  model_file::write_manifest(s.model.string(), kDiffusionManifest, manifest);
  const std::string error = error_of([&] { MotionGenerator::load(s.model.string()); });
  fs::remove(s.model / Repertoire::kManifest);
  manifest["config"]["sentence_condition"]["encoder"]["safetensors_sha256"] = condition_hash;
  model_file::write_manifest(s.model.string(), kDiffusionManifest, manifest);
  const std::string no_repertoire = error_of([&] { MotionGenerator::load(s.model.string()); });
  EXPECT_NE(no_repertoire.find("moddm model repertoire --model"), std::string::npos) << no_repertoire;
  EXPECT_NE(error.find("was trained with the sentence encoder sentence-transformers/all-MiniLM-L6-v2"), std::string::npos)
      << error;
  EXPECT_NE(error.find("fetch_text_encoder.py"), std::string::npos) << error;

  setenv("MODDM_TEXT_ENCODER", (s.root / "nowhere").c_str(), 1);
  const std::string missing = error_of([&] { MotionGenerator::load(s.model.string()); });
  unsetenv("MODDM_TEXT_ENCODER");
  EXPECT_NE(missing.find("MODDM_TEXT_ENCODER="), std::string::npos) << missing;
  EXPECT_NE(missing.find("fetch_text_encoder.py"), std::string::npos) << missing;
}

}  // namespace
}  // namespace moddm
