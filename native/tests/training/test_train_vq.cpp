#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "motion/npy.h"
#include "training/window_sampler.h"
#include "training/train_vq.h"

namespace fs = std::filesystem;
using namespace moddm;

namespace {

const std::string kFixtures = MODDM_FIXTURES;

// A tiny dataset in HumanML3D layout, cut from the fixture clip (170 x 263): 6 overlapping clips,
// 4 for training and 2 for validation.
fs::path make_tiny_dataset(const std::string& name) {
  fs::path dir = fs::temp_directory_path() / ("moddm_test_vq_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir / "new_joint_vecs");
  fs::create_directories(dir / "texts");
  NpyArray clip = read_npy(kFixtures + "/012314_new_joint_vecs.npy");
  const std::vector<std::pair<int, int>> ranges{{0, 120}, {20, 150}, {40, 170}, {0, 90}, {60, 170}, {10, 110}};
  std::ofstream train(dir / "train.txt"), val(dir / "val.txt");
  for (size_t i = 0; i < ranges.size(); ++i) {
    auto [a, b] = ranges[i];
    NpyArray part;
    part.shape = {b - a, kFeatureDim};
    part.data.assign(clip.data.begin() + a * kFeatureDim, clip.data.begin() + b * kFeatureDim);
    std::string id = "clip" + std::to_string(i);
    write_npy((dir / "new_joint_vecs" / (id + ".npy")).string(), part);
    std::ofstream(dir / "texts" / (id + ".txt"))
        << "a person walks forward#a/DET person/NOUN walk/VERB forward/ADV#0.0#0.0\n"
        << "then turns#then/ADV turn/VERB#1.5#3.0\n";
    (i < 4 ? train : val) << id << "\n";
  }
  fs::copy_file(kFixtures + "/Mean.npy", dir / "Mean.npy");
  fs::copy_file(kFixtures + "/Std.npy", dir / "Std.npy");
  return dir;
}

std::string load_error(const fs::path& dir, const std::string& split = "train") {
  try {
    MotionDataset::load(dir.string(), split);
  } catch (const std::runtime_error& e) {
    return e.what();
  }
  return "";
}

TrainVqOptions tiny_options(const fs::path& data, const fs::path& model) {
  TrainVqOptions o;
  o.data_dir = data.string();
  o.model_dir = model.string();
  o.config.width = 32;
  o.config.code_dim = 16;
  o.config.codebook_size = 32;
  o.batch = 16;
  o.window = 32;
  o.lr = 2e-3;
  o.warmup = 10;
  o.threads = 1;
  o.val_every = 0;
  o.checkpoint_every = 0;
  return o;
}

// Asks the run to stop, as Ctrl-C does, once it reports `step`.
void stop_at(TrainVqOptions& o, std::atomic<bool>& stop, int64_t step) {
  o.stop = &stop;
  o.progress = [&stop, step](int64_t done, int64_t, const std::string&) {
    if (done == step) stop = true;
    return true;
  };
}

// A decoder-only fine-tune of the tokenizer a test trained into data/base.
TrainVqOptions decoder_fine_tune(const fs::path& data, const std::string& name, int64_t iterations) {
  TrainVqOptions o = tiny_options(data, data / name);
  o.iterations = iterations;
  o.init_from = (data / "base").string();
  o.freeze_encoder = true;
  return o;
}

}  // namespace

TEST(MotionDataset, LoadsSplitWithCaptionsAndStats) {
  fs::path dir = make_tiny_dataset("load");
  MotionDataset ds = MotionDataset::load(dir.string(), "train");
  ASSERT_EQ(ds.size(), 4u);
  EXPECT_EQ(ds.total_frames(), 120 + 130 + 130 + 90);
  EXPECT_EQ(ds.clip(1).id, "clip1");
  EXPECT_EQ(ds.clip(1).offset, 120);
  ASSERT_EQ(ds.clip(0).captions.size(), 2u);
  EXPECT_EQ(ds.clip(0).captions[0].text, "a person walks forward");
  EXPECT_TRUE(ds.clip(0).captions[0].whole_clip());
  EXPECT_DOUBLE_EQ(ds.clip(0).captions[1].start_s, 1.5);
  EXPECT_DOUBLE_EQ(ds.clip(0).captions[1].end_s, 3.0);
  NpyArray fixture = read_npy(kFixtures + "/012314_new_joint_vecs.npy");
  Features f = ds.clip_features(1);
  EXPECT_FLOAT_EQ(static_cast<float>(f(0, 5)), static_cast<float>(fixture.data[20 * kFeatureDim + 5]));
  EXPECT_EQ(ds.mean().size(0), kFeatureDim);
  fs::remove_all(dir);
}

TEST(MotionDataset, RefusesBadInputWithClearMessages) {
  fs::path dir = make_tiny_dataset("bad");
  EXPECT_NE(load_error(dir, "nosuch").find("missing split file"), std::string::npos);
  std::ofstream(dir / "empty.txt") << "\n";
  EXPECT_NE(load_error(dir, "empty").find("lists no clips"), std::string::npos);
  std::ofstream(dir / "ghost.txt") << "clip_missing\n";
  EXPECT_NE(load_error(dir, "ghost").find("has no feature file"), std::string::npos);

  NpyArray wrong;
  wrong.shape = {10, 100};
  wrong.data.assign(1000, 0.0);
  write_npy((dir / "new_joint_vecs" / "wrong.npy").string(), wrong);
  std::ofstream(dir / "texts" / "wrong.txt") << "x#x#0#0\n";
  std::ofstream(dir / "wrongsplit.txt") << "wrong\n";
  EXPECT_NE(load_error(dir, "wrongsplit").find("expected shape"), std::string::npos);

  NpyArray nan;
  nan.shape = {10, kFeatureDim};
  nan.data.assign(10 * kFeatureDim, 0.0);
  nan.data[3 * kFeatureDim + 7] = std::nan("");
  write_npy((dir / "new_joint_vecs" / "nan.npy").string(), nan);
  std::ofstream(dir / "texts" / "nan.txt") << "x#x#0#0\n";
  std::ofstream(dir / "nansplit.txt") << "nan\n";
  EXPECT_NE(load_error(dir, "nansplit").find("non-finite value at row 3, column 7"), std::string::npos);

  std::ofstream(dir / "texts" / "clip0.txt") << "only two#fields\n";
  EXPECT_NE(load_error(dir).find("expected 4 '#'-separated fields"), std::string::npos);
  fs::remove(dir / "Std.npy");
  EXPECT_NE(load_error(dir).find("Std.npy"), std::string::npos);
  fs::remove_all(dir);
}

TEST(WindowSampler, DrawsNormalisedWindowsRepeatably) {
  fs::path dir = make_tiny_dataset("sampler");
  MotionDataset ds = MotionDataset::load(dir.string(), "train");
  WindowSampler a(ds, 100, 5), b(ds, 100, 5);
  EXPECT_EQ(a.eligible_clips(), 3);  // the 90-frame clip is too short
  torch::Tensor x = a.sample(8);
  EXPECT_EQ(x.sizes(), (std::vector<int64_t>{8, 100, kFeatureDim}));
  EXPECT_TRUE(torch::equal(x, b.sample(8)));
  std::string state = a.state();
  torch::Tensor next = a.sample(4);
  b.set_state(state);
  EXPECT_TRUE(torch::equal(next, b.sample(4)));
  EXPECT_THROW(WindowSampler(ds, 500, 1), std::runtime_error);
  EXPECT_EQ(a.skipped_clips(), 1);
  EXPECT_DOUBLE_EQ(a.skipped_frame_fraction(), 90.0 / static_cast<double>(ds.total_frames()));
  fs::remove_all(dir);
}

TEST(WindowSampler, ClipsShorterThanTheWindowTrainInTheirOwnShortBatches) {
  fs::path dir = make_tiny_dataset("short_sampler");
  MotionDataset ds = MotionDataset::load(dir.string(), "train");
  WindowSampler sampler(ds, 100, 5, 80);
  EXPECT_EQ(sampler.eligible_clips(), 3);
  EXPECT_EQ(sampler.short_clips(), 1);  // the 90-frame clip
  EXPECT_EQ(sampler.skipped_clips(), 0);
  const double expected = 90.0 / static_cast<double>(ds.total_frames());
  EXPECT_DOUBLE_EQ(sampler.short_batch_fraction(), expected);

  const torch::Tensor short_clip = ds.normalise(ds.clip_tensor(3));  // clip3, 90 frames
  int draws = 2000, short_batches = 0;
  for (int i = 0; i < draws; ++i) {
    torch::Tensor x = sampler.sample(2);
    ASSERT_TRUE(x.size(1) == 100 || x.size(1) == 80);
    if (x.size(1) == 80) {
      ++short_batches;
      // Every short window is a slice of the short clip.
      bool found = false;
      for (int64_t start = 0; start + 80 <= short_clip.size(0) && !found; ++start)
        found = torch::allclose(x[0], short_clip.narrow(0, start, 80));
      ASSERT_TRUE(found);
    }
  }
  EXPECT_NEAR(static_cast<double>(short_batches) / draws, expected, 0.03);
  EXPECT_THROW(WindowSampler(ds, 100, 5, 120), std::invalid_argument);
  fs::remove_all(dir);
}

TEST(WindowSampler, StartsTheAskedShareOfWindowsAtAClipsFirstFrame) {
  fs::path dir = make_tiny_dataset("clip_starts");
  MotionDataset ds = MotionDataset::load(dir.string(), "train");
  std::vector<torch::Tensor> firsts;
  for (size_t i = 0; i < ds.size(); ++i)
    if (ds.clip(i).length >= 100) firsts.push_back(ds.normalise(ds.clip_tensor(i)).narrow(0, 0, 100));
  const auto clip_start_share = [&](double fraction) {
    WindowSampler sampler(ds, 100, 7, 0, fraction);
    int at_start = 0, windows = 0;
    for (int i = 0; i < 500; ++i) {
      const torch::Tensor x = sampler.sample(4);
      for (int64_t b = 0; b < x.size(0); ++b, ++windows)
        for (const auto& first : firsts)
          if (torch::equal(x[b], first)) {
            ++at_start;
            break;
          }
    }
    return static_cast<double>(at_start) / windows;
  };
  const double uniform = clip_start_share(0.0);
  EXPECT_LT(uniform, 0.1);
  EXPECT_NEAR(clip_start_share(0.25), 0.25 + 0.75 * uniform, 0.04);
  EXPECT_THROW(WindowSampler(ds, 100, 7, 0, 1.5), std::invalid_argument);
  fs::remove_all(dir);
}

TEST(TrainVq, ValidationBreaksTheErrorDownByClipAndBySource) {
  fs::path data = make_tiny_dataset("per_source");
  // val holds clip4 and clip5: one from each of two sources.
  std::ofstream(data / "labels.tsv") << "id\tsource\tcontent\tstyle\tdataset\nclip4\tm4\t\t\tfirst\nclip5\tm5\t\t\tsecond\n";
  MotionDatasetOptions vo;
  vo.captions = false;
  MotionDataset val = MotionDataset::load(data.string(), "val", vo);
  torch::manual_seed(3);
  VqVae model(tiny_options(data, data / "model").config);
  const VqValidation v = validate_vq(model, val);
  ASSERT_EQ(v.per_clip.size(), 2u);
  EXPECT_EQ(v.per_clip[0].id, "clip4");
  EXPECT_EQ(v.per_clip[1].source, "second");
  double weighted = 0;
  int64_t frames = 0;
  for (const auto& c : v.per_clip) {
    EXPECT_EQ(c.frames % 4, 0);
    EXPECT_GT(c.root_aligned_mpjpe_mm, 0.0);
    weighted += c.root_aligned_mpjpe_mm * c.frames;
    frames += c.frames;
  }
  EXPECT_EQ(frames, v.frames);
  EXPECT_NEAR(weighted / frames, v.root_aligned_mpjpe_mm, 1e-6);
  const auto by_source = v.root_aligned_mpjpe_mm_by_source();
  ASSERT_EQ(by_source.size(), 2u);
  EXPECT_DOUBLE_EQ(by_source.at("first"), v.per_clip[0].root_aligned_mpjpe_mm);
  EXPECT_DOUBLE_EQ(by_source.at("second"), v.per_clip[1].root_aligned_mpjpe_mm);
  EXPECT_EQ(v.to_json()["root_aligned_mpjpe_mm_by_source"].size(), 2u);
  fs::remove_all(data);
}

TEST(TrainVq, ShortRunLowersReconstructionLossAndSavesModel) {
  fs::path data = make_tiny_dataset("train"), model = data / "model";
  TrainVqOptions o = tiny_options(data, model);
  o.iterations = 120;
  o.val_every = 60;
  MotionDatasetOptions vo;
  vo.captions = false;
  MotionDataset val = MotionDataset::load(data.string(), "val", vo);
  torch::manual_seed(o.seed);
  VqVae untrained(o.config);
  untrained->train();
  untrained->forward(WindowSampler(val, 32, 1).sample(16), val.mean(), val.std());  // initialise the codebook as training does
  const double before = validate_vq(untrained, val).reconstruction;
  TrainVqResult r = train_vq(o);
  EXPECT_EQ(r.step, 120);
  EXPECT_FALSE(r.interrupted);
  // Stated factor: 120 steps take the validation reconstruction loss down at least 2x.
  EXPECT_LT(r.best.reconstruction * 2.0, before) << "before " << before << " after " << r.best.reconstruction;
  EXPECT_GT(r.best.usage, 0.0);
  EXPECT_TRUE(std::isfinite(r.best.mpjpe_mm));
  MotionTokenizer tok = MotionTokenizer::load(model.string());
  EXPECT_EQ(tok.manifest()["training"]["iterations"], r.best_step);
  EXPECT_TRUE(fs::exists(model / kVqTrainLog));
  EXPECT_TRUE(fs::exists(model / kVqCheckpoint));
  fs::remove_all(data);
}

TEST(TrainVq, DecoderFineTuneKeepsTheTokensAndSurvivesResume) {
  fs::path data = make_tiny_dataset("finetune");
  TrainVqOptions base = tiny_options(data, data / "base");
  base.iterations = 20;
  train_vq(base);

  TrainVqOptions tune = decoder_fine_tune(data, "tuned", 10);
  tune.config.root_path_loss_weight = 5.0;
  tune.config.width = 8;  // the architecture comes from --init-from
  std::atomic<bool> stop{false};
  stop_at(tune, stop, 4);
  EXPECT_TRUE(train_vq(tune).interrupted);
  stop = false;
  tune.progress = nullptr;
  tune.resume = true;
  tune.freeze_encoder = false;  // the checkpoint remembers
  EXPECT_EQ(train_vq(tune).step, 10);

  MotionTokenizer a = MotionTokenizer::load((data / "base").string()), b = MotionTokenizer::load((data / "tuned").string());
  EXPECT_EQ(b.config().width, 32);
  EXPECT_EQ(b.config().root_path_loss_weight, 5.0);
  EXPECT_TRUE(b.manifest()["training"]["freeze_encoder"].get<bool>());
  MotionDataset val = MotionDataset::load(data.string(), "val", {false, 4});
  torch::Tensor raw = val.clip_tensor(0).narrow(0, 0, 64).unsqueeze(0);
  // The searched encoding consults the decoder, so only the nearest codes stay as they were.
  torch::Tensor tokens = a.encode_batch(raw, TokenSearch::nearest());
  EXPECT_TRUE(torch::equal(b.encode_batch(raw, TokenSearch::nearest()), tokens));
  EXPECT_FALSE(torch::equal(b.decode_batch(tokens), a.decode_batch(tokens))) << "the decoder must have trained";

  TrainVqOptions fresh = tiny_options(data, data / "fresh");
  fresh.freeze_encoder = true;
  EXPECT_THROW(train_vq(fresh), std::invalid_argument);
  fs::remove_all(data);
}

TEST(TrainVq, ResumeContinuesExactlyAndStopSavesCheckpoint) {
  fs::path data = make_tiny_dataset("resume");
  TrainVqOptions straight = tiny_options(data, data / "straight");
  straight.iterations = 12;
  train_vq(straight);

  TrainVqOptions split = tiny_options(data, data / "split");
  split.iterations = 12;
  std::atomic<bool> stop{false};
  stop_at(split, stop, 5);
  TrainVqResult first = train_vq(split);
  EXPECT_TRUE(first.interrupted);
  EXPECT_EQ(first.step, 5);
  {
    // The stop's validation saved the model as the best so far; the checkpoint must say so, or the resumed run
    // replaces that model with any later, worse one.
    torch::serialize::InputArchive archive;
    archive.load_from((data / "split" / kVqCheckpoint).string());
    torch::Tensor best_step;
    archive.read("best_step", best_step);
    EXPECT_EQ(best_step.item<int64_t>(), 5);
  }
  stop = false;
  std::vector<std::pair<int64_t, int64_t>> reports;  // a resumed run counts the steps of the whole run
  split.progress = [&](int64_t done, int64_t total, const std::string&) {
    reports.emplace_back(done, total);
    return true;
  };
  split.resume = true;
  TrainVqResult second = train_vq(split);
  EXPECT_EQ(second.step, 12);
  ASSERT_FALSE(reports.empty());
  EXPECT_EQ(reports.front(), std::make_pair(int64_t{6}, int64_t{12}));
  EXPECT_EQ(reports.back(), std::make_pair(int64_t{12}, int64_t{12}));

  torch::serialize::InputArchive aa, ba, am, bm;
  aa.load_from((data / "straight" / kVqCheckpoint).string());
  ba.load_from((data / "split" / kVqCheckpoint).string());
  aa.read("model", am);
  ba.read("model", bm);
  for (const std::string& key : am.keys()) {
    torch::Tensor x, y;
    am.read(key, x);
    bm.read(key, y);
    EXPECT_TRUE(torch::equal(x, y)) << key << " differs after stop + resume";
  }
  fs::remove_all(data);
}

namespace {

// Mean absolute difference between two tokenizers' decodings of the same token sequences.
double decoding_gap(const MotionTokenizer& a, const MotionTokenizer& b, const torch::Tensor& tokens) {
  return (a.decode_batch(tokens) - b.decode_batch(tokens)).abs().mean().item<double>();
}

}  // namespace

TEST(TrainVq, DistillationKeepsTheTeachersDecodingOfOtherTokenSequences) {
  fs::path data = make_tiny_dataset("distill");
  TrainVqOptions base = tiny_options(data, data / "base");
  base.iterations = 20;
  train_vq(base);
  const auto tune = [&](const std::string& name, double max_error_mm) {
    TrainVqOptions o = decoder_fine_tune(data, name, 40);
    o.lr = 5e-3;
    if (max_error_mm > 0) o.distillation = {(data / "base").string(), 4.0, 0.5, max_error_mm};
    train_vq(o);
    return MotionTokenizer::load((data / name).string());
  };
  MotionTokenizer teacher = MotionTokenizer::load((data / "base").string());
  MotionTokenizer plain = tune("plain", 0), distilled = tune("distilled", 1e9), untrusted = tune("untrusted", 1e-6);
  torch::manual_seed(7);
  torch::Tensor other = torch::randint(teacher.codebook_size(), {8, 16}, torch::kLong);
  // Stated factor: the distilled decoder stays at least twice as close to the teacher on sequences no window had.
  const double kept = decoding_gap(distilled, teacher, other), drifted = decoding_gap(plain, teacher, other);
  EXPECT_LT(2 * kept, drifted) << "distilled " << kept << ", reconstruction only " << drifted;
  // A window the teacher reconstructs worse than the limit is not distilled: the run is the plain one.
  EXPECT_EQ(decoding_gap(untrusted, plain, other), 0.0);
  EXPECT_EQ(distilled.manifest()["training"]["distillation"]["teacher"], (data / "base").string());

  TrainVqOptions other_teacher = tiny_options(data, data / "other_teacher");
  other_teacher.iterations = 20;
  other_teacher.seed = 99;
  train_vq(other_teacher);
  TrainVqOptions wrong = decoder_fine_tune(data, "wrong", 2);
  wrong.distillation.teacher = (data / "other_teacher").string();
  try {
    train_vq(wrong);
    ADD_FAILURE() << "a teacher with other codes must be refused";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("is not the tokenizer this run starts from"), std::string::npos) << e.what();
  }
  wrong.freeze_encoder = false;
  wrong.distillation.teacher = (data / "base").string();
  EXPECT_THROW(train_vq(wrong), std::invalid_argument);
  fs::remove_all(data);
}

// Sequences "generated" elsewhere (here: random codes) are distilled whole, beside windows the teacher does not
// reconstruct within the limit: the decoder keeps the teacher's reading of them. Codes the tokenizer lacks and
// sequences shorter than a window are refused.
TEST(TrainVq, DistillationOfGeneratedSequencesKeepsTheTeachersReadingOfThem) {
  fs::path data = make_tiny_dataset("distill_generated");
  TrainVqOptions base = tiny_options(data, data / "base");
  base.iterations = 20;
  train_vq(base);
  MotionTokenizer teacher = MotionTokenizer::load((data / "base").string());
  torch::manual_seed(11);
  const torch::Tensor generated = torch::randint(teacher.codebook_size(), {6, 12}, torch::kLong);
  const auto write_sequences = [&](const std::string& name, const torch::Tensor& rows) {
    std::ofstream out(data / name);
    for (int64_t r = 0; r < rows.size(0); ++r) {
      for (int64_t t = 0; t < rows.size(1); ++t) out << rows[r][t].item<int64_t>() << ' ';
      out << "\n\n";  // blank lines are skipped
    }
    return (data / name).string();
  };
  const std::string sequences = write_sequences("generated.txt", generated);
  const auto tune = [&](const std::string& name, const std::string& generated_file) {
    TrainVqOptions o = decoder_fine_tune(data, name, 40);
    o.lr = 5e-3;
    o.distillation = {(data / "base").string(), 4.0, 0.5, 1e-6, generated_file};  // no training window trusted
    train_vq(o);
    return MotionTokenizer::load((data / name).string());
  };
  MotionTokenizer plain = tune("plain", ""), kept = tune("kept", sequences);
  const double kept_gap = decoding_gap(kept, teacher, generated), drifted = decoding_gap(plain, teacher, generated);
  EXPECT_LT(2 * kept_gap, drifted) << "distilled " << kept_gap << ", reconstruction only " << drifted;
  EXPECT_EQ(kept.manifest()["training"]["distillation"]["generated"], sequences);

  const auto refusal = [&](const std::string& file) {
    try {
      tune("refused", file);
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("not refused");
  };
  const std::string bad_code = refusal(write_sequences("bad.txt", generated + teacher.codebook_size()));
  EXPECT_NE(bad_code.find("is not one of the"), std::string::npos) << bad_code;
  const std::string too_short = refusal(write_sequences("short.txt", generated.narrow(1, 0, 3)));
  EXPECT_NE(too_short.find("has no sequence of the 8 tokens"), std::string::npos) << too_short;
  std::ofstream(data / "words.txt") << "1 2 three\n";
  EXPECT_THROW(tune("refused", (data / "words.txt").string()), std::runtime_error);
  fs::remove_all(data);
}
