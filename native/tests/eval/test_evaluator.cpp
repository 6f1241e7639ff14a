#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "eval/evaluator.h"
#include "training/train_evaluator.h"
#include "synthetic_dataset.h"
#include "dataset/motion_dataset.h"

namespace moddm {
namespace {

EvaluatorTrainOptions tiny_options(const std::string& data, const std::string& out) {
  EvaluatorTrainOptions o;
  o.data_dir = data;
  o.out_dir = out;
  o.iterations = 40;
  o.batch = 12;
  o.learning_rate = 3e-3;
  o.seed = 7;
  o.config.word_dim = 16;
  o.config.text_hidden = 24;
  o.config.motion_width = 32;
  o.config.motion_hidden = 24;
  o.config.embed_dim = 16;
  return o;
}

TEST(Evaluator, TinyTrainingRunLowersItsLossAndRoundTrips) {
  std::string data = testing::write_synthetic_dataset("train");
  std::string out = data + "/evaluator";
  EvaluatorTrainSummary s = train_evaluator(tiny_options(data, out));
  EXPECT_LT(s.final_loss, 0.8 * s.first_loss) << "first " << s.first_loss << " final " << s.final_loss;

  Evaluator ev = Evaluator::load(out);
  EXPECT_EQ(ev.config().actions, (std::vector<std::string>{"jump", "walk", "wave"}));
  EXPECT_EQ(ev.config().styles, (std::vector<std::string>{"happy", "tired"}));
  EXPECT_EQ(ev.manifest()["format"], kEvaluatorFormat);
  // Dims 0:4 and 259:263 use a fifth of the dataset std.
  MotionDataset train = MotionDataset::load(data, "train");
  const torch::Tensor& stored = ev.std();
  EXPECT_NEAR(stored[0].item<double>(), train.std()[0].item<double>() / 5, 1e-6);
  EXPECT_NEAR(stored[100].item<double>(), train.std()[100].item<double>(), 1e-6);

  MotionDataset test = MotionDataset::load(data, "test");
  std::vector<Features> motions;
  std::vector<std::string> captions;
  for (size_t i = 0; i < test.size(); ++i) {
    motions.push_back(test.clip_features(i));
    captions.push_back(test.clip(i).captions[0].text);
  }
  auto a = ev.analyse_motions(motions, 5);
  Eigen::MatrixXd t = ev.embed_texts(captions, 5);
  ASSERT_EQ(a.embeddings.rows(), static_cast<int64_t>(test.size()));
  ASSERT_EQ(t.cols(), 16);
  EXPECT_NEAR(a.embeddings.row(0).norm(), 1.0, 1e-5);
  EXPECT_NEAR(t.row(0).norm(), 1.0, 1e-5);
  // Batching does not change the result.
  auto b = ev.analyse_motions(motions, 64);
  EXPECT_LT((a.embeddings - b.embeddings).cwiseAbs().maxCoeff(), 1e-5);
  EXPECT_EQ(a.action, b.action);
  // Unknown words map to the unknown index instead of failing.
  EXPECT_EQ(ev.encode_words("zzzqx")[0], Vocabulary::kUnknownId);
  EXPECT_THROW(ev.analyse_motions({Features::Zero(3, kFeatureDim)}), std::invalid_argument);
  std::filesystem::remove_all(data);
}

TEST(Evaluator, MissingLabelsAndWrongManifestAreReported) {
  std::string data = testing::write_synthetic_dataset("labels");
  std::filesystem::remove(data + "/labels.tsv");
  EXPECT_THROW(train_evaluator(tiny_options(data, data + "/out")), std::runtime_error);
  EXPECT_THROW(Evaluator::load(data), std::runtime_error);
  std::filesystem::remove_all(data);
}

TEST(Evaluator, MirroredClipsFallBackToTheirSourceLabels) {
  std::string data = testing::write_synthetic_dataset("mirror", 1);
  {
    std::ofstream out(data + "/labels.tsv");
    out << "id\tsource\tcontent\tstyle\tfirst_frame\tlast_frame\n000000\ts\twalk\thappy\t0\t10\n";
  }
  auto labels = read_clip_labels(data);
  const ClipLabels* mirrored = find_clip_labels(labels, "M000000");
  ASSERT_NE(mirrored, nullptr);
  EXPECT_EQ(mirrored->action, "walk");
  EXPECT_EQ(mirrored->style, "happy");
  EXPECT_EQ(find_clip_labels(labels, "M000001"), nullptr);
  std::filesystem::remove_all(data);
}

}  // namespace
}  // namespace moddm
