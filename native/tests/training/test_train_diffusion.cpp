#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <random>
#include <sstream>

#include "models/model_file.h"
#include "models/motion_generator.h"
#include "motion/npy.h"
#include "tiny_setup.h"
#include "training/train_diffusion.h"

namespace fs = std::filesystem;

namespace moddm {
namespace {

TEST(TrainDiffusion, ShortRunLowersTheLossAndWritesAModel) {
  TinySetup s;
  TrainDiffusionResult r = train_diffusion(s.options(120));
  EXPECT_EQ(r.step, 120);
  auto val = validation_losses(s.model / kDiffusionTrainLog);
  ASSERT_GE(val.size(), 3u);
  EXPECT_LT(val.back(), 0.8 * val.front());
  ASSERT_TRUE(fs::exists(s.model / kDiffusionManifest));
  ASSERT_TRUE(fs::exists(s.model / "tokens_train.json"));

  auto generator = MotionGenerator::load(s.model.string());
  EXPECT_TRUE(generator->vocabulary().contains("jumps"));
  // The training captions' word counts travel with the model, for the coverage report.
  EXPECT_GT(generator->word_counts().captions, 0);
  EXPECT_GT(generator->word_counts().count("jumps"), 0);
  EXPECT_LE(generator->word_counts().count("jumps"), generator->word_counts().captions);
  EXPECT_EQ(generator->word_counts().source, "moddm train diffusion");
  GenerationRequest req;
  req.prompt = "a person jumps up";
  req.seconds = 2.4;
  req.count = 2;
  req.sampling.steps = 10;
  auto out = generator->generate(req);
  EXPECT_EQ(out.features.sizes(), (std::vector<int64_t>{2, 48, kFeatureDim}));
  EXPECT_EQ(out.tokens.size(1), 12);
  // Longer than one window: sampled in windows, each continuing the tokens before it.
  req.seconds = 30;
  auto longer = generator->generate(req);
  EXPECT_EQ(longer.features.sizes(), (std::vector<int64_t>{2, 600, kFeatureDim}));
  EXPECT_GT(generator->plan_windows(req).size(), 1u);
  // Continuing given tokens keeps them and appends the new ones.
  req.seconds = 2.0;
  req.before = std::vector<int64_t>(out.tokens[0].data_ptr<int64_t>(), out.tokens[0].data_ptr<int64_t>() + 12);
  auto continued = generator->generate(req);
  ASSERT_EQ(continued.tokens.size(1), 22);
  EXPECT_TRUE(torch::equal(continued.tokens.narrow(1, 0, 12), out.tokens.narrow(0, 0, 1).expand({2, 12})));
  EXPECT_EQ(continued.new_begin(), 48);
  EXPECT_EQ(continued.new_end(), 88);
  for (double bad : {1000.0, 0.0, -1.0}) {
    req.seconds = bad;
    EXPECT_THROW(generator->generate(req), std::invalid_argument) << bad;
  }
  req.before = {generator->tokenizer().codebook_size()};
  req.seconds = 2.4;
  EXPECT_THROW(generator->generate(req), std::invalid_argument);
}

TEST(TrainDiffusion, WordDropoutReplacesAShareOfWordsByUnknown) {
  std::vector<std::vector<int64_t>> ids(100, std::vector<int64_t>(100, 7));
  std::mt19937_64 rng(3), untouched(3);
  auto copy = ids;
  drop_words(copy, 0.0, rng);
  EXPECT_EQ(copy, ids);
  EXPECT_EQ(rng, untouched);  // no draw at 0, so runs without dropout sample as before
  drop_words(copy, 0.1, rng);
  int64_t dropped = 0;
  for (const auto& row : copy)
    for (int64_t id : row) {
      EXPECT_TRUE(id == 7 || id == Vocabulary::kUnknownId);
      dropped += id == Vocabulary::kUnknownId;
    }
  EXPECT_GT(dropped, 850);  // 10 % of 10,000, with a wide margin
  EXPECT_LT(dropped, 1150);
}

TEST(TrainDiffusion, ResumeContinuesFromTheCheckpoint) {
  TinySetup s;
  auto o = s.options(20);
  train_diffusion(o);
  o.iterations = 40;
  o.resume = true;
  TrainDiffusionResult r = train_diffusion(o);
  EXPECT_EQ(r.step, 40);
  auto val = validation_losses(s.model / kDiffusionTrainLog);
  EXPECT_EQ(val.size(), 2u);  // one row per validation, none duplicated by the resume
}

TEST(TrainDiffusion, InitFromStartsFromTheTrainedModelsWeightsAndVocabulary) {
  TinySetup s;
  train_diffusion(s.options(20));
  Vocabulary base_vocabulary;
  nlohmann::json manifest;
  MotionDiffusion base = load_diffusion(s.model.string(), base_vocabulary, manifest);

  const fs::path tuned = s.tokenizer_copy("tuned");
  auto o = s.options(1);
  o.model_dir = tuned.string();
  o.init_from = s.model.string();
  o.config.denoiser.width = 64;  // the architecture comes from --init-from
  o.min_word_count = 100;        // and so does the vocabulary
  o.lr = 1e-12;                  // one step that cannot move the weights measurably
  train_diffusion(o);
  Vocabulary vocabulary;
  MotionDiffusion after = load_diffusion(tuned.string(), vocabulary, manifest);
  EXPECT_EQ(after->config().denoiser.width, 32);
  EXPECT_EQ(vocabulary.to_json(), base_vocabulary.to_json());
  EXPECT_EQ(manifest["training"]["init_from"], fs::absolute(s.model).string());
  const auto base_tensors = model_file::module_tensors(*base);
  for (const auto& [name, t] : model_file::module_tensors(*after))
    EXPECT_TRUE(torch::allclose(t, base_tensors.at(name), 1e-5, 1e-6)) << name;

  VqConfig other;
  other.width = 16;
  other.code_dim = 8;
  other.codebook_size = 32;
  other.res_depth = 1;
  VqVae vq(other);
  vq->quantizer()->initialise(torch::randn({64, 8}));
  save_vqvae(tuned.string(), vq, torch::zeros({kFeatureDim}), torch::ones({kFeatureDim}), {{"note", "test"}});
  fs::remove(tuned / kDiffusionCheckpoint);
  try {
    train_diffusion(o);
    ADD_FAILURE() << "a diffusion model of 16 codes was fine-tuned on a 32-code VQ-VAE";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("--init-from"), std::string::npos) << e.what();
  }
}

TEST(TrainDiffusion, StopAfterEndsEarlyAndTheResumeMatchesAStraightRun) {
  TinySetup s;
  const fs::path straight = s.tokenizer_copy("straight");
  auto o = s.options(30);
  o.stop_after = 10;
  EXPECT_EQ(train_diffusion(o).step, 10);
  o.stop_after = 0;
  o.resume = true;
  EXPECT_EQ(train_diffusion(o).step, 30);
  auto whole = s.options(30);
  whole.model_dir = straight.string();
  train_diffusion(whole);
  Vocabulary v1, v2;
  nlohmann::json m1, m2;
  const auto a = model_file::module_tensors(*load_diffusion(s.model.string(), v1, m1));
  const auto b = model_file::module_tensors(*load_diffusion(straight.string(), v2, m2));
  for (const auto& [name, t] : a) EXPECT_TRUE(torch::equal(t, b.at(name))) << name;
}

// The tensors a checkpoint holds under `key` ("model": the trained weights, "average": their moving average).
model_file::TensorMap checkpoint_tensors(const fs::path& model_dir, const std::string& key) {
  torch::serialize::InputArchive archive;
  archive.load_from((model_dir / kDiffusionCheckpoint).string());
  return model_file::read_archive_tensors(archive, key);
}

TEST(TrainDiffusion, AWeightAverageIsWhatIsSavedAndItResumesExactly) {
  TinySetup s;
  auto o = s.options(30);
  o.weight_average = 0.9;
  o.keep_last = true;  // the model saved is the last step's average
  train_diffusion(o);
  Vocabulary vocabulary;
  nlohmann::json manifest;
  const auto saved = model_file::module_tensors(*load_diffusion(s.model.string(), vocabulary, manifest));
  EXPECT_EQ(manifest["training"]["weight_average"]["decay"], 0.9);
  EXPECT_EQ(manifest["training"]["weight_average"]["updates"], 30);
  const auto averages = checkpoint_tensors(s.model, "average"), trained = checkpoint_tensors(s.model, "model");
  bool differs = false;
  for (const auto& [name, t] : saved) {
    EXPECT_TRUE(torch::equal(t, averages.at(name))) << name;
    differs = differs || !torch::equal(t, trained.at(name));
  }
  EXPECT_TRUE(differs) << "the saved model is the trained weights, not their average";

  // Stopped at step 10 and resumed, the average goes on as in the straight run.
  const fs::path resumed = s.tokenizer_copy("resumed");
  auto r = o;
  r.model_dir = resumed.string();
  r.stop_after = 10;
  train_diffusion(r);
  r.stop_after = 0;
  r.resume = true;
  train_diffusion(r);
  const auto again = model_file::module_tensors(*load_diffusion(resumed.string(), vocabulary, manifest));
  for (const auto& [name, t] : saved) EXPECT_TRUE(torch::equal(t, again.at(name))) << name;

  // Averaging changes what is saved, never what is trained.
  const fs::path plain = s.tokenizer_copy("plain");
  auto p = s.options(30);
  p.model_dir = plain.string();
  p.keep_last = true;
  train_diffusion(p);
  for (const auto& [name, t] : checkpoint_tensors(plain, "model")) EXPECT_TRUE(torch::equal(t, trained.at(name))) << name;
}

TEST(TrainDiffusion, InitFromGrowsTheVocabularyByTheNewCaptionsWords) {
  TinySetup s;
  train_diffusion(s.options(20));
  Vocabulary base_vocabulary;
  nlohmann::json manifest;
  const auto base = model_file::module_tensors(*load_diffusion(s.model.string(), base_vocabulary, manifest));
  // New captions with a word the first model never saw.
  for (int i = 0; i < 20; i += 2)
    std::ofstream((s.data / "texts" / ("clip" + std::to_string(i) + ".txt")).string())
        << "a person hops slowly#a/DET person/NOUN hop/VERB slowly/ADV#0.0#0.0\n";
  const fs::path tuned = s.tokenizer_copy("tuned");
  auto o = s.options(1);
  o.model_dir = tuned.string();
  o.init_from = s.model.string();
  o.lr = 1e-12;
  train_diffusion(o);
  Vocabulary vocabulary;
  const auto after = model_file::module_tensors(*load_diffusion(tuned.string(), vocabulary, manifest));
  ASSERT_EQ(vocabulary.size(), base_vocabulary.size() + 1);
  EXPECT_EQ(vocabulary.word(base_vocabulary.size()), "hops");
  for (int64_t id = 0; id < base_vocabulary.size(); ++id) EXPECT_EQ(vocabulary.word(id), base_vocabulary.word(id));
  for (const auto& [name, t] : after) {
    const torch::Tensor& before = base.at(name);
    // The word embedding keeps the first model's rows and gains one.
    const torch::Tensor kept = t.size(0) == before.size(0) ? t : t.narrow(0, 0, before.size(0));
    EXPECT_TRUE(torch::allclose(kept, before, 1e-5, 1e-6)) << name;
  }
  EXPECT_EQ(after.at("text_encoder.words.weight").size(0), vocabulary.size());
}

// By default the model written is the step of lowest validation loss; with keep_last, the last validated step.
TEST(TrainDiffusion, KeepLastWritesTheLastValidatedStep) {
  for (const bool keep_last : {false, true}) {
    TinySetup s;
    TrainDiffusionOptions o = s.options(60);
    o.lr = 0.05;  // high enough that validation does not fall at every step
    o.keep_last = keep_last;
    const TrainDiffusionResult r = train_diffusion(o);
    std::ifstream in(s.model / kDiffusionManifest);
    const nlohmann::json training = nlohmann::json::parse(in)["training"];
    EXPECT_EQ(training["step"], keep_last ? 60 : r.best_step) << keep_last;
    EXPECT_EQ(training["best_step"], r.best_step);
    EXPECT_EQ(training["kept"], keep_last ? "last validated step" : "best validated step");
  }
}

TEST(TrainDiffusion, RejectsAModelDirectoryWithoutVqVae) {
  TinySetup s;
  auto o = s.options(10);
  o.model_dir = (s.root / "empty").string();
  EXPECT_THROW(train_diffusion(o), std::runtime_error);
  o = s.options(10);
  o.data_dir = (s.root / "missing").string();
  EXPECT_THROW(train_diffusion(o), std::runtime_error);
}

}  // namespace
}  // namespace moddm
