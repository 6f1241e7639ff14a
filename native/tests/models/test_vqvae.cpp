#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <limits>

#include "models/model_file.h"
#include "models/quantizer.h"
#include "models/vqvae.h"
#include "motion/feature_codec.h"
#include "motion/npy.h"

namespace fs = std::filesystem;
using namespace moddm;

namespace {

VqConfig tiny_config() {
  VqConfig c;
  c.width = 16;
  c.code_dim = 8;
  c.codebook_size = 16;
  // The metre losses' own tests give the normalisation they need.
  c.root_path_loss_weight = 0;
  c.global_joint_loss_weight = 0;
  return c;
}

fs::path temp_dir(const std::string& name) {
  fs::path p = fs::temp_directory_path() / ("moddm_test_vqvae_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(p);
  fs::create_directories(p);
  return p;
}

// A trained-looking model: codebook initialised from one forward pass in training mode.
VqVae initialised_model(const VqConfig& config) {
  torch::manual_seed(7);
  VqVae model(config);
  model->train();
  model->forward(torch::randn({2, 16, kFeatureDim}));
  model->eval();
  return model;
}

torch::Tensor stats(double value) { return torch::full({kFeatureDim}, value); }

std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const std::runtime_error& e) {
    return e.what();
  }
  return "";
}

}  // namespace

TEST(Quantizer, PicksNearestCodeLikeBruteForce) {
  torch::manual_seed(1);
  Quantizer q(32, 6);
  q->initialise(torch::randn({64, 6}));
  torch::Tensor x = torch::randn({200, 6});
  torch::Tensor idx = q->nearest(x);
  for (int64_t i = 0; i < x.size(0); ++i) {
    torch::Tensor d = (q->codebook() - x[i]).pow(2).sum(1);
    EXPECT_EQ(idx[i].item<int64_t>(), d.argmin().item<int64_t>()) << "row " << i;
  }
}

TEST(Quantizer, NearestKListsTheClosestCodesInOrderLikeBruteForce) {
  torch::manual_seed(2);
  Quantizer q(32, 6);
  q->initialise(torch::randn({64, 6}));
  torch::Tensor x = torch::randn({50, 6});
  torch::Tensor k = q->nearest_k(x, 5);
  ASSERT_EQ(k.sizes(), (std::vector<int64_t>{50, 5}));
  EXPECT_TRUE(torch::equal(k.select(1, 0), q->nearest(x)));
  for (int64_t i = 0; i < x.size(0); ++i) {
    torch::Tensor order = std::get<1>((q->codebook() - x[i]).pow(2).sum(1).sort());
    EXPECT_TRUE(torch::equal(k[i], order.narrow(0, 0, 5))) << "row " << i;
  }
  EXPECT_THROW(q->nearest_k(x, 0), std::invalid_argument);
  EXPECT_THROW(q->nearest_k(x, 33), std::invalid_argument);
}

TEST(Quantizer, InitialisesCodebookFromFirstBatch) {
  torch::manual_seed(2);
  Quantizer q(8, 4);
  EXPECT_FALSE(q->initialised());
  torch::Tensor flat = torch::randn({20, 4});
  q->initialise(flat);
  ASSERT_TRUE(q->initialised());
  for (int64_t k = 0; k < 8; ++k)
    EXPECT_EQ((flat - q->codebook()[k]).abs().sum(1).min().item<float>(), 0.0f) << "code " << k;
  Quantizer small(8, 4);
  small->initialise(flat.narrow(0, 0, 3));  // fewer rows than codes: rows repeat
  for (int64_t k = 0; k < 8; ++k)
    EXPECT_EQ((flat.narrow(0, 0, 3) - small->codebook()[k]).abs().sum(1).min().item<float>(), 0.0f);
}

TEST(Quantizer, EmaUpdateMatchesHandComputation) {
  Quantizer q(3, 2, /*decay=*/0.5);
  {
    torch::NoGradGuard g;
    q->ema_sum().copy_(torch::tensor({{4.0f, 0.0f}, {0.0f, 4.0f}, {-4.0f, -4.0f}}));
    q->ema_count().copy_(torch::tensor({2.0f, 2.0f, 4.0f}));
  }
  torch::Tensor x = torch::tensor({{1.0f, 1.0f}, {3.0f, 1.0f}, {0.0f, 2.0f}, {1.0f, 3.0f}});
  torch::Tensor idx = torch::tensor({0, 0, 1, 1}, torch::kLong);
  q->update_codebook(x, idx);
  // count: 0.5*[2,2,4] + 0.5*[2,2,0] = [2,2,2]; sum: 0.5*old + 0.5*[[4,2],[1,5],[0,0]]
  torch::Tensor count = torch::tensor({2.0f, 2.0f, 2.0f});
  torch::Tensor sum = torch::tensor({{4.0f, 1.0f}, {0.5f, 4.5f}, {-2.0f, -2.0f}});
  EXPECT_TRUE(torch::allclose(q->ema_count(), count));
  EXPECT_TRUE(torch::allclose(q->ema_sum(), sum));
  EXPECT_TRUE(torch::allclose(q->codebook(), sum / count.unsqueeze(1)));
}

TEST(Quantizer, ResetsDeadCodeToBatchOutput) {
  torch::manual_seed(3);
  Quantizer q(3, 2, 0.5);
  {
    torch::NoGradGuard g;
    q->ema_sum().copy_(torch::tensor({{4.0f, 0.0f}, {0.0f, 4.0f}, {9.0f, 9.0f}}));
    q->ema_count().copy_(torch::tensor({2.0f, 2.0f, 1.0f}));  // code 2 gets nothing: 0.5 < 1 -> dead
  }
  torch::Tensor x = torch::tensor({{1.0f, 1.0f}, {3.0f, 1.0f}, {0.0f, 2.0f}, {1.0f, 3.0f}});
  q->update_codebook(x, torch::tensor({0, 0, 1, 1}, torch::kLong));
  torch::Tensor code = q->codebook()[2];
  EXPECT_EQ((x - code).abs().sum(1).min().item<float>(), 0.0f) << "dead code must become a batch row";
  EXPECT_FLOAT_EQ(q->ema_count()[2].item<float>(), 1.0f);
  EXPECT_FLOAT_EQ(q->ema_count()[0].item<float>(), 2.0f);  // live codes keep their statistics
}

TEST(VqVae, ShapesAndStraightThroughGradientsReachEncoder) {
  VqVae model = initialised_model(tiny_config());
  model->train();
  torch::Tensor x = torch::randn({3, 32, kFeatureDim});
  auto [recon, loss] = model->forward(x);
  EXPECT_EQ(recon.sizes(), x.sizes());
  // The reconstruction term alone: the commitment term reaches the encoder without straight-through.
  loss.reconstruction.backward();
  bool encoder_grad = false;
  for (const auto& p : model->named_parameters())
    if (p.key().rfind("encoder.0.", 0) == 0 && p.value().grad().defined() &&
        p.value().grad().abs().sum().item<double>() > 0)
      encoder_grad = true;
  EXPECT_TRUE(encoder_grad) << "the reconstruction loss must reach the first encoder layer";
  // Straight-through: the quantiser passes the gradient of its output to its input unchanged.
  auto latent = torch::randn({2, 8, 5}, torch::requires_grad());
  auto upstream = torch::randn({2, 8, 5});
  (model->quantizer()->forward(latent).quantized * upstream).sum().backward();
  EXPECT_TRUE(torch::allclose(latent.grad(), upstream));
  model->eval();
  EXPECT_EQ(model->encode(x).sizes(), (std::vector<int64_t>{3, 8}));
  EXPECT_THROW(model->encode(torch::randn({1, 30, kFeatureDim})), std::invalid_argument);
  EXPECT_THROW(model->decode(torch::full({1, 2}, 16, torch::kLong)), std::invalid_argument);
}

// The trajectory term sees what per-frame losses cannot: a steady root-speed bias that integrates to drift.
TEST(VqVae, TrajectoryLossIsMeanRunningRootVelocityError) {
  VqVae model = initialised_model(tiny_config());
  model->eval();
  torch::NoGradGuard no_grad;
  torch::Tensor x = torch::randn({2, 16, kFeatureDim});
  auto [recon, loss] = model->forward(x);
  torch::Tensor error = (recon - x).narrow(2, 0, 3);
  double expected = 0;
  for (int64_t b = 0; b < 2; ++b)
    for (int64_t d = 0; d < 3; ++d) {
      double running = 0;
      for (int64_t t = 0; t < 16; ++t) {
        running += error[b][t][d].item<double>();
        expected += std::abs(running);
      }
    }
  expected /= 2 * 16 * 3 * 16;
  EXPECT_NEAR(loss.trajectory.item<double>(), expected, 1e-5 * expected);
  EXPECT_NEAR(loss.total.item<double>(),
              (loss.reconstruction + 0.5 * loss.joints + 0.3 * loss.trajectory + 0.02 * loss.commitment).item<double>(),
              1e-6);
}

namespace {

// The fixture's features as a walk that turns a full circle and more (the fixture barely leaves its spot), as
// raw features (1, T, 263) in double precision, and the joints features_to_joints recovers from them.
std::pair<torch::Tensor, Joints> turning_walk() {
  NpyArray clip = read_npy(std::string(MODDM_FIXTURES) + "/012314_new_joint_vecs.npy");
  const int64_t frames = clip.shape[0];
  Features f = Eigen::Map<const Features>(clip.data.data(), frames, kFeatureDim);
  for (int64_t t = 0; t < frames; ++t) {
    f(t, FeatureLayout::kRootRotVel) = 0.02 + 0.01 * std::sin(0.1 * t);
    f(t, FeatureLayout::kRootLinVel) = 0.01 * std::cos(0.05 * t);
    f(t, FeatureLayout::kRootLinVel + 1) = 0.06;
  }
  torch::Tensor raw = torch::empty({1, frames, kFeatureDim}, torch::kFloat64);
  Eigen::Map<Features>(raw.data_ptr<double>(), frames, kFeatureDim) = f;
  return {raw, features_to_joints(f)};
}

}  // namespace

TEST(RootXzPath, MatchesTheRootPathOfFeaturesToJoints) {
  const auto [raw, joints] = turning_walk();
  const int64_t frames = raw.size(1);
  torch::Tensor path = root_xz_path(raw.to(torch::kFloat32));
  ASSERT_EQ(path.sizes(), (std::vector<int64_t>{1, frames, 2}));
  double max_error = 0, farthest = 0;
  for (int64_t t = 0; t < frames; ++t) {
    max_error = std::max(max_error, std::abs(path[0][t][0].item<double>() - joints(t, 0)));
    max_error = std::max(max_error, std::abs(path[0][t][1].item<double>() - joints(t, 2)));
    farthest = std::max(farthest, std::hypot(joints(t, 0), joints(t, 2)));
  }
  EXPECT_LT(max_error, 1e-4) << "metres, over " << frames << " frames";
  EXPECT_GT(farthest, 1.0);
}

TEST(GlobalJoints, MatchFeaturesToJointsOnATurningWalk) {
  const auto [raw, expected] = turning_walk();
  const int64_t frames = raw.size(1);
  torch::Tensor joints = global_joints(raw.repeat({2, 1, 1}));
  ASSERT_EQ(joints.sizes(), (std::vector<int64_t>{2, frames, kNumJoints, 3}));
  torch::Tensor reference = torch::empty({frames, kNumJoints, 3}, torch::kFloat64);
  Eigen::Map<Joints>(reference.data_ptr<double>(), frames, 3 * kNumJoints) = expected;
  EXPECT_LT((joints[1] - reference).abs().max().item<double>(), 1e-9) << "metres";
  EXPECT_GT(reference.select(2, 0).abs().max().item<double>(), 1.0) << "the walk should leave its spot";
}

// With a lookahead reaching the clip's end every trial scores the whole clip, and the token in place is among the
// trials, so the search can only bring the decoded clip closer to the input.
TEST(TokenSearch, BringsTheDecodedClipCloserUsingOnlyNearCodes) {
  const auto [walk, expected] = turning_walk();
  const int64_t frames = walk.size(1) / 4 * 4;
  torch::Tensor raw = walk.narrow(1, 0, frames).to(torch::kFloat32);
  torch::Tensor mean = raw[0].mean(0), std = raw[0].std(0) + 0.01;
  torch::Tensor x = (raw - mean) / std;
  VqVae model = initialised_model(tiny_config());
  torch::NoGradGuard no_grad;
  const torch::Tensor real = global_joints(raw);
  const auto error = [&](const torch::Tensor& tokens) {
    return (global_joints(model->decode(tokens) * std + mean) - real).norm(2, -1).mean().item<double>();
  };
  const torch::Tensor nearest = model->encode(x);
  const int64_t n = nearest.size(1);
  EXPECT_TRUE(torch::equal(model->encode(x, mean, std, TokenSearch::nearest()), nearest));

  const TokenSearch search{4, n};
  const torch::Tensor searched = model->encode(x, mean, std, search);
  ASSERT_EQ(searched.sizes(), nearest.sizes());
  EXPECT_TRUE(torch::equal(model->encode(x, mean, std, search), searched)) << "the search must be deterministic";
  EXPECT_LT(error(searched), error(nearest));
  EXPECT_LE(error(model->encode(x, mean, std, TokenSearch{4, n, 2})), error(searched) + 1e-6)
      << "a second pass starts from the first one's tokens";
  EXPECT_FALSE(torch::equal(searched, nearest));
  const torch::Tensor latent = model->encode_latent(x).permute({0, 2, 1}).reshape({n, tiny_config().code_dim});
  const torch::Tensor near = model->quantizer()->nearest_k(latent, 4);
  for (int64_t i = 0; i < n; ++i)
    EXPECT_TRUE((near[i] == searched[0][i]).any().item<bool>()) << "token " << i << " is not among its 4 nearest";

  EXPECT_THROW(model->encode(x, mean, std, TokenSearch{0, 8}), std::invalid_argument);
  EXPECT_THROW(model->encode(x, mean, std, TokenSearch{4, -1}), std::invalid_argument);
  EXPECT_THROW(model->encode(x, mean, std, TokenSearch{4, 8, 0}), std::invalid_argument);
}

TEST(VqVae, MetreLossesAreTheMeanPathAndJointErrorsAndNeedTheNormalisation) {
  VqConfig config = tiny_config();
  config.root_path_loss_weight = 2.0;
  config.global_joint_loss_weight = 3.0;
  VqVae model = initialised_model(tiny_config());
  VqVae weighted(config);
  model_file::assign_module_tensors(*weighted, model_file::module_tensors(*model), "the initialised model");
  weighted->eval();
  torch::NoGradGuard no_grad;
  torch::Tensor x = torch::randn({2, 16, kFeatureDim});
  torch::Tensor mean = torch::randn({kFeatureDim}) * 0.01, std = torch::rand({kFeatureDim}) * 0.02 + 0.01;
  EXPECT_THROW(weighted->forward(x), std::invalid_argument);
  auto [recon, loss] = weighted->forward(x, mean, std);
  const torch::Tensor decoded = recon * std + mean, real = x * std + mean;
  EXPECT_NEAR(loss.root_path.item<double>(), (root_xz_path(decoded) - root_xz_path(real)).abs().mean().item<double>(),
              1e-7);
  EXPECT_NEAR(loss.global_joints.item<double>(),
              (global_joints(decoded) - global_joints(real)).abs().mean().item<double>(), 1e-7);
  EXPECT_GT(loss.root_path.item<double>(), 0);
  EXPECT_GT(loss.global_joints.item<double>(), 0);
  EXPECT_NEAR(loss.total.item<double>(),
              (loss.reconstruction + 0.5 * loss.joints + 0.3 * loss.trajectory + 2.0 * loss.root_path +
               3.0 * loss.global_joints + 0.02 * loss.commitment).item<double>(),
              1e-6);
}

// Decoder-only fine-tuning must leave every token as it was, or a diffusion model trained on them breaks.
TEST(VqVae, FrozenEncoderTrainsOnlyTheDecoder) {
  VqVae model = initialised_model(tiny_config());
  torch::Tensor x = torch::randn({4, 32, kFeatureDim});
  model->eval();
  const torch::Tensor tokens_before = model->encode(x);
  model_file::TensorMap before;
  for (const auto& [name, t] : model_file::module_tensors(*model)) before[name] = t.clone();
  model->freeze_encoder();
  model->train();
  model->eval();
  model->train();  // switching modes must not wake the codebook's EMA
  std::vector<torch::Tensor> trained;
  for (const auto& p : model->parameters())
    if (p.requires_grad()) trained.push_back(p);
  torch::optim::AdamW optimizer(trained, torch::optim::AdamWOptions(1e-2));
  for (int step = 0; step < 3; ++step) {
    auto [recon, loss] = model->forward(x + 0.5 * torch::randn_like(x));
    optimizer.zero_grad();
    loss.total.backward();
    optimizer.step();
  }
  bool decoder_changed = false;
  for (const auto& [name, t] : model_file::module_tensors(*model)) {
    if (name.rfind("decoder.", 0) == 0)
      decoder_changed |= !torch::equal(t, before.at(name));
    else
      EXPECT_TRUE(torch::equal(t, before.at(name))) << name << " changed under a frozen encoder";
  }
  EXPECT_TRUE(decoder_changed);
  model->eval();
  EXPECT_TRUE(torch::equal(model->encode(x), tokens_before));
}

TEST(VqConfig, RoundTripsAndRejectsBadValues) {
  VqConfig c = tiny_config();
  c.root_path_loss_weight = 1.5;
  c.global_joint_loss_weight = 2.5;
  VqConfig back = VqConfig::from_json(c.to_json());
  EXPECT_EQ(back.to_json(), c.to_json());
  EXPECT_EQ(back.root_path_loss_weight, 1.5);
  EXPECT_EQ(back.global_joint_loss_weight, 2.5);
  nlohmann::json j = c.to_json();
  j.erase("trajectory_loss_weight");
  EXPECT_EQ(VqConfig::from_json(j).trajectory_loss_weight, 0.0) << "older files were trained without the term";
  j.erase("root_path_loss_weight");
  EXPECT_EQ(VqConfig::from_json(j).root_path_loss_weight, 0.0) << "older files were trained without the term";
  j.erase("global_joint_loss_weight");
  EXPECT_EQ(VqConfig::from_json(j).global_joint_loss_weight, 0.0) << "older files were trained without the term";
  j["codebook_size"] = 1;
  EXPECT_NE(error_of([&] { VqConfig::from_json(j); }).find("codebook_size"), std::string::npos);
  // fuzz_model_dir's regression seed regression_float_for_an_integer: a literal too long for an integer is read
  // as a float, whose conversion to int64 is undefined.
  j["codebook_size"] = 2.1e73;
  EXPECT_NE(error_of([&] { VqConfig::from_json(j); }).find("\"codebook_size\" must be a whole number"), std::string::npos);
  j["codebook_size"] = 512.0;
  EXPECT_NE(error_of([&] { VqConfig::from_json(j); }).find("must be a whole number"), std::string::npos);
  j.erase("width");
  EXPECT_NE(error_of([&] { VqConfig::from_json(j); }).find("width"), std::string::npos);
}

TEST(ModelFile, SaveLoadGivesBitIdenticalOutputs) {
  fs::path dir = temp_dir("roundtrip");
  VqVae model = initialised_model(tiny_config());
  torch::Tensor mean = torch::randn({kFeatureDim}), std = torch::rand({kFeatureDim}) + 0.5;
  save_vqvae(dir.string(), model, mean, std, {{"iterations", 1}});
  MotionTokenizer tok = MotionTokenizer::load(dir.string());
  EXPECT_EQ(tok.codebook_size(), 16);
  torch::Tensor raw = torch::randn({2, 24, kFeatureDim});
  torch::NoGradGuard g;
  torch::Tensor expected_tokens = model->encode((raw - mean) / std, mean, std, TokenSearch{});
  torch::Tensor tokens = tok.encode_batch(raw);
  EXPECT_TRUE(torch::equal(tokens, expected_tokens));
  EXPECT_TRUE(torch::equal(tok.encode_batch(raw, TokenSearch::nearest()), model->encode((raw - mean) / std)));
  EXPECT_TRUE(torch::equal(tok.decode_batch(tokens), model->decode(tokens) * std + mean));
  // The Eigen path crops to a multiple of 4 and agrees with the batch path.
  torch::Tensor one = raw[0].to(torch::kFloat64).contiguous();
  Features f = Eigen::Map<const Features>(one.data_ptr<double>(), 24, kFeatureDim);
  std::vector<int64_t> t = tok.encode(f.topRows(23));
  ASSERT_EQ(t.size(), 5u);
  const torch::Tensor cropped = tok.encode_batch(raw.narrow(0, 0, 1).narrow(1, 0, 20));
  for (size_t i = 0; i < t.size(); ++i) EXPECT_EQ(t[i], cropped[0][i].item<int64_t>());
  EXPECT_EQ(tok.decode(t).rows(), 20);
  fs::remove_all(dir);
}

TEST(ModelFile, HalfPrecisionExportLoadsAndStaysClose) {
  fs::path dir = temp_dir("half");
  VqVae model = initialised_model(tiny_config());
  save_vqvae(dir.string(), model, stats(0), stats(1), {}, /*half=*/true);
  EXPECT_EQ(model_file::load_tensors((dir / kVqWeights).string()).begin()->second.scalar_type(), torch::kFloat16);
  MotionTokenizer tok = MotionTokenizer::load(dir.string());
  torch::Tensor tokens = torch::arange(16, torch::kLong).view({1, 16});
  torch::NoGradGuard g;
  EXPECT_LT((tok.decode_batch(tokens) - model->decode(tokens)).abs().max().item<double>(), 0.05);
  fs::remove_all(dir);
}

TEST(ModelFile, RefusesDamagedOrForeignFilesWithClearMessages) {
  fs::path dir = temp_dir("damaged");
  VqVae model = initialised_model(tiny_config());
  save_vqvae(dir.string(), model, stats(0), stats(1), {});
  const fs::path manifest = dir / kVqManifest, weights = dir / kVqWeights;
  nlohmann::json good;
  std::ifstream(manifest) >> good;
  auto write_manifest = [&](const nlohmann::json& j) { std::ofstream(manifest) << j.dump(); };
  auto load_error = [&] { return error_of([&] { MotionTokenizer::load(dir.string()); }); };

  nlohmann::json j = good;
  j["format"] = "moddm-diffusion";
  write_manifest(j);
  EXPECT_NE(load_error().find("expected 'moddm-vqvae'"), std::string::npos) << load_error();
  j = good;
  j["format_version"] = 2;
  write_manifest(j);
  EXPECT_NE(load_error().find("newer"), std::string::npos) << load_error();
  j["format_version"] = 0;
  write_manifest(j);
  EXPECT_NE(load_error().find("older"), std::string::npos) << load_error();
  j = good;
  j["config"]["width"] = 24;
  write_manifest(j);
  EXPECT_NE(load_error().find("has shape"), std::string::npos) << load_error();
  j = good;
  j["weights"] = 7;  // escaped the loader as a JSON type_error
  write_manifest(j);
  EXPECT_NE(load_error().find("\"weights\" must be the name of a file beside it"), std::string::npos) << load_error();
  j = good;
  j["normalisation"]["mean"][0] = 1e300;  // beyond float: converting it would be undefined
  write_manifest(j);
  EXPECT_NE(load_error().find("outside the range of float32"), std::string::npos) << load_error();
  std::ofstream(manifest) << "{ not json";
  EXPECT_NE(load_error().find("not valid JSON"), std::string::npos) << load_error();
  write_manifest(good);
  EXPECT_EQ(load_error(), "");

  std::string bytes;
  {
    std::ifstream in(weights, std::ios::binary);
    bytes.assign(std::istreambuf_iterator<char>(in), {});
  }
  std::ofstream(weights, std::ios::binary | std::ios::trunc) << bytes.substr(0, bytes.size() / 2);
  EXPECT_NE(load_error().find("truncated or corrupt"), std::string::npos) << load_error();
  std::string garbage = bytes;
  for (size_t i = 0; i < garbage.size(); i += 7) garbage[i] = static_cast<char>(garbage[i] ^ 0x5a);
  std::ofstream(weights, std::ios::binary | std::ios::trunc) << garbage;
  EXPECT_NE(load_error().find("truncated or corrupt"), std::string::npos) << load_error();
  // Every message names the file it is about.
  EXPECT_NE(load_error().find(weights.string()), std::string::npos) << load_error();
  {
    VqVae nan_model = initialised_model(tiny_config());
    torch::NoGradGuard g;
    nan_model->named_parameters()["encoder.0.weight"][0][0][0] = std::numeric_limits<float>::quiet_NaN();
    save_vqvae(dir.string(), nan_model, stats(0), stats(1), {});
  }
  EXPECT_NE(load_error().find("encoder.0.weight' holds NaN"), std::string::npos) << load_error();
  EXPECT_NE(load_error().find(weights.string()), std::string::npos) << load_error();
  fs::remove(weights);
  EXPECT_NE(load_error().find("missing weight file"), std::string::npos) << load_error();
  EXPECT_NE(load_error().find(weights.string()), std::string::npos) << load_error();
  fs::remove_all(dir);
  EXPECT_NE(load_error().find("no model manifest"), std::string::npos) << load_error();
}

// Damaged archives fuzz_model_dir found: one failed in TorchScript's type parser with a torch::jit::ErrorReport
// ("Unknown type name '__tor'"), which escaped the loader's handling of c10::Error; one holds a tensor whose strides
// reach past its storage, which ATen refused only when the loader read its values; one has a stride of 2^62, whose
// product with the size overflowed 64 bits in the loader's own check; one points its TorchScript source record at
// other bytes, on which LibTorch's parser crashed; one stores a memo id past its memo, for which LibTorch reserved
// 10 GB; one names a smaller record as a tensor's storage, which LibTorch read past.
TEST(ModelFile, DamagedArchivesFoundByTheFuzzerAreCorruptFileErrors) {
  for (const char* seed : {"regression_jit_error_report", "regression_strides_past_storage",
                           "regression_stride_overflow", "regression_torchscript_source_crash",
                           "regression_pickle_memo_id", "regression_storage_key_of_a_smaller_record"}) {
    std::ifstream in(fs::path(MODDM_SOURCE_DIR) / "native/fuzz/seeds/model_dir" / seed, std::ios::binary);
    const std::string input((std::istreambuf_iterator<char>(in)), {});
    const size_t marker = input.find("\n#WEIGHTS\n");
    ASSERT_NE(marker, std::string::npos) << seed;
    fs::path dir = temp_dir("fuzzed");
    std::ofstream(dir / kVqManifest, std::ios::binary) << input.substr(0, marker);
    std::ofstream(dir / kVqWeights, std::ios::binary) << input.substr(marker + 10);
    const std::string error = error_of([&] { MotionTokenizer::load(dir.string()); });
    EXPECT_NE(error.find((dir / kVqWeights).string() + " is truncated or corrupt"), std::string::npos) << seed << ": " << error;
    fs::remove_all(dir);
  }
}

// Weights that are finite but overflow in the decoder (as fuzz_model_dir's regression_overflowing_weights, every
// value 60,000 in fp16) give an error naming the file instead of NaN motion.
TEST(ModelFile, WeightsThatOverflowToNonFiniteMotionAreAnErrorNamingTheFile) {
  fs::path dir = temp_dir("overflow");
  VqVae model = initialised_model(tiny_config());
  {
    torch::NoGradGuard g;
    for (auto& p : model->named_parameters())
      if (p.key().rfind("decoder.", 0) == 0) p.value().fill_(60000.0);
  }
  save_vqvae(dir.string(), model, stats(0), stats(1), {}, /*half=*/true);
  const MotionTokenizer tok = MotionTokenizer::load(dir.string());
  const std::string error = error_of([&] { tok.decode({0, 1, 2}); });
  EXPECT_NE(error.find((dir / kVqWeights).string() + ": decoding these tokens gives NaN or infinite motion"),
            std::string::npos) << error;
  fs::remove_all(dir);
}

// The size known before building is what the built network holds, so the limit on it is a limit on memory.
TEST(VqConfig, NetworkValuesAreWhatTheBuiltNetworkHolds) {
  auto held = [](const VqVae& m) {
    int64_t n = 0;
    for (const auto& p : m->parameters()) n += p.numel();
    for (const auto& b : m->buffers()) n += b.numel();
    return n;
  };
  VqConfig shipped;
  VqConfig odd = tiny_config();
  odd.width = 24;
  odd.code_dim = 5;
  odd.codebook_size = 7;
  odd.down_sampling = 3;
  odd.res_depth = 2;
  for (const VqConfig& c : {shipped, tiny_config(), odd}) EXPECT_EQ(c.network_values(), held(VqVae(c)));
}

TEST(VqConfig, RefusesANetworkOverTheSizeLimitThoughEveryFieldIsInRange) {
  VqConfig c;
  c.width = 4096;
  c.down_sampling = 4;
  c.res_depth = 8;
  const std::string error = error_of([&] { VqConfig::from_json(c.to_json()); });
  EXPECT_NE(error.find("VQ-VAE would hold " + std::to_string(c.network_values()) + " parameters, more than the limit of 100000000"),
            std::string::npos)
      << error;
}
