// Sampling the sources of a merged prepared set with weights (`--source-weights`), and a fine-tune that keeps
// its model's normalisation.
#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <unistd.h>

#include "../motion/input_files.h"
#include "motion/npy.h"
#include "models/vqvae.h"
#include "training/window_sampler.h"
#include "training/train_diffusion.h"
#include "training/train_vq.h"

namespace fs = std::filesystem;
using namespace moddm;
using moddm::testing::error_of;

namespace {

// Two sources cut from the fixture clip (170 x 263): "big" has four long clips and one short one (670 rows, 50
// of them short), "small" one long clip of 100 rows and one short clip of 50; labels.tsv names each clip's source.
fs::path make_two_source_dataset(const std::string& name, bool dataset_column = true) {
  const fs::path dir = fs::temp_directory_path() / ("moddm_test_sources_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir / "new_joint_vecs");
  fs::create_directories(dir / "texts");
  const NpyArray clip = read_npy(std::string(MODDM_FIXTURES) + "/012314_new_joint_vecs.npy");
  struct Part {
    std::string id, source;
    int begin, end;
  };
  const std::vector<Part> parts{{"b0", "big", 0, 170},  {"b1", "big", 0, 160},  {"b2", "big", 10, 170},
                                {"b3", "big", 20, 150}, {"b4", "big", 0, 50},   {"01_01", "small", 30, 130},
                                {"M01_01", "small", 40, 90}};
  std::ofstream train(dir / "train.txt"), labels(dir / "labels.tsv");
  labels << "id\tsource\tcontent\tstyle\tfirst_frame\tlast_frame" << (dataset_column ? "\tdataset" : "") << "\n";
  for (const auto& p : parts) {
    NpyArray part;
    part.shape = {p.end - p.begin, kFeatureDim};
    part.data.assign(clip.data.begin() + p.begin * kFeatureDim, clip.data.begin() + p.end * kFeatureDim);
    write_npy((dir / "new_joint_vecs" / (p.id + ".npy")).string(), part);
    std::ofstream(dir / "texts" / (p.id + ".txt"))
        << (p.source == "big" ? "a person walks forward#a/DET person/NOUN walk/VERB forward/ADV#0.0#0.0\n"
                              : "a person hops#a/DET person/NOUN hop/VERB#0.0#0.0\n");
    train << p.id << "\n";
    labels << p.id << "\tmotion/" << p.id << "\t\t\t0\t" << p.end - p.begin << (dataset_column ? "\t" + p.source : "")
           << "\n";
  }
  train.close();
  labels.close();
  std::ofstream(dir / "val.txt") << "b0\n01_01\n";
  fs::copy_file(std::string(MODDM_FIXTURES) + "/Mean.npy", dir / "Mean.npy");
  fs::copy_file(std::string(MODDM_FIXTURES) + "/Std.npy", dir / "Std.npy");
  return dir;
}

MotionDatasetOptions no_captions() {
  MotionDatasetOptions o;
  o.captions = false;
  return o;
}

// Share of the sampled windows from each source, over many batches.
std::map<std::string, double> measured_shares(const MotionDataset& ds, WindowSampler& sampler, int batches) {
  std::map<std::string, double> share;
  int64_t windows = 0;
  for (int b = 0; b < batches; ++b) {
    sampler.sample(32);
    for (size_t clip : sampler.last_clips()) share[ds.clip(clip).source] += 1, ++windows;
  }
  for (auto& [name, s] : share) s /= static_cast<double>(windows);
  return share;
}

}  // namespace

TEST(SourceWeights, ParsesNamesAndWeightsAndRefusesBadOnes) {
  const SourceWeights w = parse_source_weights("bandai=0.6, cmu=0.4");
  ASSERT_EQ(w.size(), 2u);
  EXPECT_DOUBLE_EQ(w.at("bandai"), 0.6);
  EXPECT_DOUBLE_EQ(w.at("cmu"), 0.4);
  EXPECT_TRUE(parse_source_weights("").empty());
  for (const char* bad : {"bandai", "bandai=", "=0.5", "bandai=x", "bandai=-1", "bandai=nan", "a=1,a=2", "a=0,b=0",
                          "bandai=0.5cmu"})
    EXPECT_THROW(parse_source_weights(bad), std::invalid_argument) << bad;
}

TEST(SourceWeights, ClipsKnowTheirSourceFromLabelsTsv) {
  const fs::path dir = make_two_source_dataset("labels");
  const MotionDataset ds = MotionDataset::load(dir.string(), "train", no_captions());
  EXPECT_EQ(ds.sources(), (std::vector<std::string>{"big", "small"}));
  EXPECT_EQ(ds.clip(0).source, "big");
  EXPECT_EQ(ds.clip(5).source, "small");
  const auto resolved = resolve_source_weights(ds, parse_source_weights("big=3,small=1"));
  EXPECT_DOUBLE_EQ(resolved.at("big"), 0.75);
  EXPECT_DOUBLE_EQ(resolved.at("small"), 0.25);
  // An unknown name, a source left out: errors that list the sources.
  for (const char* bad : {"big=1,small=1,cmu=1", "big=1"}) {
    try {
      resolve_source_weights(ds, parse_source_weights(bad));
      ADD_FAILURE() << bad << " was accepted";
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find("big, small"), std::string::npos) << e.what();
    }
  }
  fs::remove_all(dir);
  // A set prepared before the dataset column: no sources, and weights are refused plainly.
  const fs::path old = make_two_source_dataset("old", false);
  const MotionDataset old_ds = MotionDataset::load(old.string(), "train", no_captions());
  EXPECT_EQ(old_ds.sources(), (std::vector<std::string>{""}));
  try {
    resolve_source_weights(old_ds, parse_source_weights("big=1"));
    ADD_FAILURE() << "accepted weights for a set without sources";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("dataset"), std::string::npos) << e.what();
  }
  fs::remove_all(old);
}

TEST(SourceWeights, SampledWindowsFollowTheWeights) {
  const fs::path dir = make_two_source_dataset("shares");
  const MotionDataset ds = MotionDataset::load(dir.string(), "train", no_captions());
  // Without weights, as before the option: short batches by their frames (100 of 820 rows), windows uniform over
  // the valid starts of their pool (64-row windows: 368 starts in big's long clips, 37 in small's; 40-row windows:
  // 11 in each short clip).
  WindowSampler plain(ds, 64, 3, 40);
  const auto by_frames = measured_shares(ds, plain, 1500);
  EXPECT_NEAR(by_frames.at("small"), (1 - 100.0 / 820) * 37 / 405 + 100.0 / 820 * 11 / 22, 0.015);
  for (const double small : {0.4, 0.1, 0.7}) {
    WindowSampler weighted(ds, 64, 3, 40, 0.25,
                           parse_source_weights("big=" + std::to_string(1 - small) + ",small=" + std::to_string(small)));
    const auto shares = measured_shares(ds, weighted, 1500);
    EXPECT_NEAR(shares.at("small"), small, 0.02) << "asked " << small;
    EXPECT_NEAR(shares.at("big"), 1 - small, 0.02) << "asked " << small;
    // Short batches take the weighted share of the short clips' frames: 50/670 of big's, 50/150 of small's.
    EXPECT_NEAR(weighted.short_batch_fraction(), (1 - small) * 50.0 / 670.0 + small * 50.0 / 150.0, 1e-9);
  }
  // A source weighted 0 is never drawn.
  WindowSampler only_big(ds, 64, 3, 40, 0, parse_source_weights("big=1,small=0"));
  EXPECT_EQ(measured_shares(ds, only_big, 200).count("small"), 0u);
  // The generator state still resumes exactly.
  WindowSampler a(ds, 64, 9, 40, 0.25, parse_source_weights("big=0.5,small=0.5"));
  a.sample(8);
  const std::string state = a.state();
  const torch::Tensor next = a.sample(8);
  WindowSampler b(ds, 64, 1, 40, 0.25, parse_source_weights("big=0.5,small=0.5"));
  b.set_state(state);
  EXPECT_TRUE(torch::equal(next, b.sample(8)));
  fs::remove_all(dir);
}

TEST(SourceWeights, ItemWeightsGiveEachSourceItsShare) {
  const std::vector<double> w = source_item_weights({"a", "a", "a", "b"}, {{"a", 0.5}, {"b", 0.5}});
  ASSERT_EQ(w.size(), 4u);
  EXPECT_DOUBLE_EQ(w[0], 0.5 / 3);
  EXPECT_DOUBLE_EQ(w[3], 0.5);
  EXPECT_THROW(source_item_weights({"a"}, {{"a", 0.5}, {"b", 0.5}}), std::runtime_error);
}

// Item weights (caption balance) share a source's weight among its items; the source's total stays its own.
TEST(SourceWeights, ItemWeightsShareTheirSourcesWeight) {
  const std::vector<double> w =
      source_item_weights({"a", "a", "a", "b"}, {{"a", 0.6}, {"b", 0.4}}, {1.0, 1.0, 2.0, 5.0});
  ASSERT_EQ(w.size(), 4u);
  EXPECT_DOUBLE_EQ(w[0], 0.6 / 4);
  EXPECT_DOUBLE_EQ(w[2], 0.6 / 2);
  EXPECT_DOUBLE_EQ(w[3], 0.4);
  EXPECT_THROW(source_item_weights({"a", "b"}, {{"a", 0.5}, {"b", 0.5}}, {1.0, 0.0}), std::runtime_error)
      << "a source whose items all weigh 0 has nothing to draw";
  EXPECT_THROW(source_item_weights({"a", "b"}, {{"a", 0.5}, {"b", 0.5}}, {1.0}), std::invalid_argument);
}

// Rare labels are raised towards the median label; common ones and unlabelled items keep weight 1.
TEST(SourceWeights, RareLabelWeightsRaiseRareLabelsOnly) {
  const std::vector<std::string> labels = {"run", "run", "run", "run", "walk", "walk", "walk", "walk", "bow", "", ""};
  const std::vector<double> w = rare_label_weights(labels, 0.5);
  ASSERT_EQ(w.size(), labels.size());
  for (size_t i = 0; i < 8; ++i) EXPECT_DOUBLE_EQ(w[i], 1.0) << labels[i];
  EXPECT_DOUBLE_EQ(w[8], std::sqrt(4.0)) << "one bow against a median label of 4 items";
  EXPECT_DOUBLE_EQ(w[9], 1.0);
  EXPECT_DOUBLE_EQ(w[10], 1.0);
  EXPECT_DOUBLE_EQ(rare_label_weights(labels, 1.0)[8], 4.0);
  EXPECT_EQ(rare_label_weights(labels, 0.0), std::vector<double>(labels.size(), 1.0));
  EXPECT_EQ(rare_label_weights({"", ""}, 1.0), std::vector<double>(2, 1.0));
  EXPECT_THROW(rare_label_weights(labels, -1.0), std::invalid_argument);
  EXPECT_THROW(rare_label_weights(labels, std::nan("")), std::invalid_argument);
}

TEST(SourceWeights, SetNormalisationReplacesMeanAndStd) {
  const fs::path dir = make_two_source_dataset("norm");
  MotionDataset ds = MotionDataset::load(dir.string(), "train", no_captions());
  const torch::Tensor raw = ds.clip_tensor(0).narrow(0, 0, 4);
  ds.set_normalisation(torch::zeros({kFeatureDim}), torch::full({kFeatureDim}, 2.0));
  EXPECT_TRUE(torch::allclose(ds.normalise(raw), raw / 2));
  EXPECT_THROW(ds.set_normalisation(torch::zeros({3}), torch::ones({3})), std::invalid_argument);
  fs::remove_all(dir);
}

namespace {

TrainVqOptions tiny_vq(const fs::path& data, const fs::path& model) {
  TrainVqOptions base;
  base.data_dir = data.string();
  base.model_dir = model.string();
  base.config.width = 32;
  base.config.code_dim = 16;
  base.config.codebook_size = 32;
  base.batch = 8;
  base.window = 32;
  base.short_window = 0;
  base.iterations = 6;
  base.warmup = 2;
  base.threads = 1;
  base.val_every = 0;
  base.checkpoint_every = 0;
  return base;
}

TrainDiffusionOptions tiny_diffusion(const fs::path& data) {
  TrainDiffusionOptions o;
  o.data_dir = data.string();
  o.model_dir = (data / "model").string();
  o.iterations = 2;
  o.batch = 4;
  o.val_every = 0;
  o.checkpoint_every = 0;
  o.config.denoiser.width = 32;
  o.config.denoiser.layers = 1;
  o.config.denoiser.heads = 2;
  o.config.denoiser.steps = 10;
  o.config.text.width = 32;
  o.config.text.layers = 1;
  o.config.text.heads = 2;
  return o;
}

}  // namespace

TEST(SourceWeights, TrainDiffusionDrawsCaptionsBySourceAndRefusesUnknownNames) {
  const fs::path data = make_two_source_dataset("diffusion");
  train_vq(tiny_vq(data, data / "model"));
  TrainDiffusionOptions o = tiny_diffusion(data);
  o.source_weights = parse_source_weights("big=0.5,cmu=0.5");
  EXPECT_THROW(train_diffusion(o), std::invalid_argument);
  EXPECT_FALSE(fs::exists(data / "model" / "tokens_train.json")) << "refused before tokenizing";
  o.source_weights = parse_source_weights("big=0.3,small=0.7");
  std::vector<std::string> lines;
  o.log = [&lines](const std::string& line) { lines.push_back(line); };
  EXPECT_EQ(train_diffusion(o).step, 2);
  EXPECT_TRUE(std::any_of(lines.begin(), lines.end(), [](const std::string& l) {
    return l.find("source weights of the training captions: big 0.3 small 0.7") != std::string::npos;
  }));
  fs::remove_all(data);
}

// Action balance reads labels.tsv's content column: a set without actions is refused with what to do, and with
// them only the action rarer than the median one is raised.
TEST(SourceWeights, ActionBalanceRaisesTheRareActionAndNeedsLabels) {
  const fs::path data = make_two_source_dataset("actions");
  train_vq(tiny_vq(data, data / "model"));
  TrainDiffusionOptions o = tiny_diffusion(data);
  o.action_balance = 0.5;
  EXPECT_NE(error_of([&] { train_diffusion(o); }).find("--action-balance needs action labels"), std::string::npos);
  {
    std::ofstream labels(data / "labels.tsv");
    labels << "id\tsource\tcontent\tstyle\tfirst_frame\tlast_frame\tdataset\n";
    for (const char* id : {"b0", "b1", "b2", "b3", "b4"}) labels << id << "\tm\twalk\tnormal\t0\t10\tbig\n";
    labels << "01_01\tm\thop\t\t0\t10\tsmall\n";  // M01_01 falls back to this row
  }
  std::vector<std::string> lines;
  o.log = [&lines](const std::string& line) { lines.push_back(line); };
  EXPECT_EQ(train_diffusion(o).step, 2);
  EXPECT_TRUE(std::any_of(lines.begin(), lines.end(), [](const std::string& l) {
    return l.find("actions balanced (exponent 0.5), drawn more often: hop 1.58x") != std::string::npos;
  })) << "2 hop captions against a median action of 5: sqrt(5 / 2)";
  fs::remove_all(data);
}

TEST(SourceWeights, FineTuneKeepsTheModelsNormalisationThroughResume) {
  const fs::path data = make_two_source_dataset("finetune");
  TrainVqOptions base = tiny_vq(data, data / "base");
  train_vq(base);
  // The set's normalisation changes (as merging in a second source changes it).
  NpyArray stdev = read_npy((data / "Std.npy").string());
  for (auto& v : stdev.data) v *= 1.5;
  write_npy((data / "Std.npy").string(), stdev);

  TrainVqOptions tune = base;
  tune.model_dir = (data / "tuned").string();
  tune.init_from = base.model_dir;
  tune.iterations = 6;
  tune.source_weights = parse_source_weights("big=0.5,small=0.5");
  std::vector<std::string> lines;
  tune.log = [&lines](const std::string& line) { lines.push_back(line); };
  std::atomic<bool> stop{false};
  tune.stop = &stop;
  tune.progress = [&stop](int64_t done, int64_t, const std::string&) {
    if (done == 3) stop = true;
    return true;
  };
  EXPECT_TRUE(train_vq(tune).interrupted);
  EXPECT_TRUE(std::any_of(lines.begin(), lines.end(), [](const std::string& l) {
    return l.find("keeps the model's") != std::string::npos;
  }));
  // Resumed without --init-from: the checkpoint still holds the model's normalisation.
  stop = false;
  tune.progress = nullptr;
  tune.init_from.clear();
  tune.resume = true;
  EXPECT_EQ(train_vq(tune).step, 6);
  const MotionTokenizer a = MotionTokenizer::load(base.model_dir), b = MotionTokenizer::load(tune.model_dir);
  EXPECT_TRUE(torch::allclose(a.mean(), b.mean()));
  EXPECT_TRUE(torch::allclose(a.std(), b.std()));
  const MotionDataset changed = MotionDataset::load(data.string(), "train", no_captions());
  EXPECT_FALSE(torch::allclose(b.std(), changed.std()));
  EXPECT_EQ(b.manifest()["training"]["source_weights"]["small"].get<double>(), 0.5);
  fs::remove_all(data);
}
