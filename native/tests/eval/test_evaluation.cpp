#include <gtest/gtest.h>

#include <filesystem>

#include "eval/evaluation.h"
#include "eval/evaluator.h"
#include "training/train_evaluator.h"
#include "motion/skeleton.h"
#include "synthetic_dataset.h"

namespace moddm {
namespace {

class Evaluation : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    data_ = new std::string(testing::write_synthetic_dataset("evaluation"));
    EvaluatorTrainOptions o;
    o.data_dir = *data_;
    o.out_dir = *data_ + "/evaluator";
    o.iterations = 20;
    o.batch = 12;
    o.config.word_dim = 8;
    o.config.text_hidden = 12;
    o.config.motion_width = 16;
    o.config.motion_hidden = 12;
    o.config.embed_dim = 8;
    train_evaluator(o);
    // A tokenizer with an initialised codebook, for the recon row.
    VqConfig c;
    c.width = 16;
    c.code_dim = 8;
    c.codebook_size = 16;
    c.root_path_loss_weight = c.global_joint_loss_weight = 0;  // the forward pass below has no normalisation
    torch::manual_seed(7);
    VqVae vq(c);
    vq->train();
    vq->forward(torch::randn({2, 16, kFeatureDim}));
    vq->eval();
    save_vqvae(*data_ + "/vq", vq, torch::zeros({kFeatureDim}), torch::ones({kFeatureDim}), {});
  }
  static void TearDownTestSuite() {
    std::filesystem::remove_all(*data_);
    delete data_;
  }
  static EvalOptions options() {
    EvalOptions o;
    o.data_dir = *data_;
    o.evaluator_dir = *data_ + "/evaluator";
    o.texts = 12;
    o.pool = 4;
    o.repeats = 5;
    o.rows = {"real", "recon", "moddm"};
    return o;
  }
  static std::string* data_;
};
std::string* Evaluation::data_ = nullptr;

TEST_F(Evaluation, RealRowIsScoredAndRowsWithoutAModelAreSkippedWithReasons) {
  EvalReport r = run_evaluation(options());
  ASSERT_EQ(r.rows.size(), 3u);
  const MetricRow& real = r.rows[0];
  EXPECT_TRUE(real.skipped.empty());
  EXPECT_EQ(real.motions, 12);
  EXPECT_GE(real.top1.mean, 0.0);
  EXPECT_LE(real.top1.mean, real.top2.mean);
  EXPECT_LE(real.top2.mean, real.top3.mean);
  EXPECT_LE(real.top3.mean, 1.0);
  EXPECT_GE(real.fid.mean, 0.0);
  EXPECT_GT(real.diversity.mean, 0.0);
  EXPECT_GE(real.action_accuracy, 0.0);
  // The per-action hits add up to the action accuracy over every labelled text.
  int64_t hits = 0, count = 0;
  for (const auto& [action, hc] : real.action_hits) {
    EXPECT_LE(hc.first, hc.second) << action;
    hits += hc.first;
    count += hc.second;
  }
  EXPECT_EQ(count, real.motions);
  EXPECT_DOUBLE_EQ(real.action_accuracy, double(hits) / double(count));
  EXPECT_EQ(r.rows[1].skipped, "no --model given");
  EXPECT_EQ(r.rows[2].skipped, "no --model given");
  std::string md = r.to_markdown();
  EXPECT_NE(md.find("Real motion (test)"), std::string::npos);
  EXPECT_NE(md.find("skipped: no --model given"), std::string::npos);
  EXPECT_NE(md.find("recognised as their text's action"), std::string::npos);
  nlohmann::json j = r.to_json();
  EXPECT_EQ(j["rows"][0]["key"], "real");
  EXPECT_TRUE(j["rows"][0].contains("fid"));
  EXPECT_TRUE(j["rows"][1].contains("skipped"));
}

// A sweep chooses the guidance scale, so it must not see the test split that then reports the chosen setting.
TEST_F(Evaluation, GuidanceSweepRunsOnTheValidationSplitOnly) {
  EvalOptions o = options();
  o.guidance_sweep = {2.0};
  try {
    run_evaluation(o);
    ADD_FAILURE() << "a sweep on the test split must be refused";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("--split val"), std::string::npos) << e.what();
  }
  o.split = "val";
  EvalReport val = run_evaluation(o);
  ASSERT_EQ(val.sweep.size(), 1u);
  EXPECT_FALSE(val.sweep[0].skipped.empty());
  EXPECT_EQ(val.settings["split"], "val");
  EXPECT_EQ(val.rows[0].name, "Real motion (val)");
  o.split = "test";
  o.guidance_sweep.clear();
  EvalReport test = run_evaluation(o);
  EXPECT_EQ(test.rows[0].name, "Real motion (test)");
  EXPECT_NE(val.rows[0].diversity.mean, test.rows[0].diversity.mean) << "other clips";
  o.split = "train";
  EXPECT_THROW(run_evaluation(o), std::invalid_argument);
}

// The recon row encodes as asked: nearest codes (--search 1, how docs/RESULTS.md measured it) or the token search.
TEST_F(Evaluation, ReconRowEncodesWithTheTokenSearchAsked) {
  EvalOptions o = options();
  o.rows = {"recon"};
  o.model_dir = *data_ + "/vq";
  EvalReport searched = run_evaluation(o);
  o.recon_search = TokenSearch::nearest();
  EvalReport nearest = run_evaluation(o);
  ASSERT_TRUE(searched.rows[0].skipped.empty()) << searched.rows[0].skipped;
  EXPECT_EQ(nearest.rows[0].name, "VQ-VAE reconstruction, nearest-code encoding");
  EXPECT_EQ(searched.rows[0].name, "VQ-VAE reconstruction, token search (16 codes, lookahead 8)");
  EXPECT_EQ(nearest.settings["recon_search"]["candidates"], 1);
  EXPECT_NE(nearest.rows[0].fid.mean, searched.rows[0].fid.mean);
  o.recon_search.candidates = 0;
  EXPECT_THROW(run_evaluation(o), std::invalid_argument);
}

TEST_F(Evaluation, SameSeedGivesSameNumbers) {
  EvalOptions o = options();
  o.rows = {"real"};
  EvalReport a = run_evaluation(o), b = run_evaluation(o);
  EXPECT_EQ(a.rows[0].top1.mean, b.rows[0].top1.mean);
  EXPECT_EQ(a.rows[0].fid.mean, b.rows[0].fid.mean);
  EXPECT_EQ(a.rows[0].diversity.mean, b.rows[0].diversity.mean);
}

TEST_F(Evaluation, BadSettingsAreRejected) {
  EvalOptions o = options();
  o.texts = 2;  // fewer than one pool
  EXPECT_THROW(run_evaluation(o), std::invalid_argument);
  o = options();
  o.texts = 1000;  // more than the test split has
  EXPECT_THROW(run_evaluation(o), std::invalid_argument);
  o = options();
  o.rows = {"bogus"};
  EXPECT_THROW(run_evaluation(o), std::invalid_argument);
}

}  // namespace
}  // namespace moddm
