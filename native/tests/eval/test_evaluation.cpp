#include <gtest/gtest.h>

#include <filesystem>

#include "eval/evaluation.h"
#include "eval/evaluator.h"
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
    o.guidance_sweep = {2.0};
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
  ASSERT_EQ(r.sweep.size(), 1u);
  EXPECT_FALSE(r.sweep[0].skipped.empty());
  std::string md = r.to_markdown();
  EXPECT_NE(md.find("Real motion (test)"), std::string::npos);
  EXPECT_NE(md.find("skipped: no --model given"), std::string::npos);
  EXPECT_NE(md.find("recognised as their text's action"), std::string::npos);
  nlohmann::json j = r.to_json();
  EXPECT_EQ(j["rows"][0]["key"], "real");
  EXPECT_TRUE(j["rows"][0].contains("fid"));
  EXPECT_TRUE(j["rows"][1].contains("skipped"));
}

TEST_F(Evaluation, SameSeedGivesSameNumbers) {
  EvalOptions o = options();
  o.rows = {"real"};
  o.guidance_sweep.clear();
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
