#include "models/vqvae.h"

#include <cmath>
#include <filesystem>
#include <stdexcept>
#include <type_traits>

#include "models/model_file.h"

namespace fs = std::filesystem;

namespace moddm {
namespace {

torch::nn::Conv1d conv(int64_t in, int64_t out, int64_t k, int64_t stride = 1, int64_t pad = 1, int64_t dil = 1) {
  return torch::nn::Conv1d(torch::nn::Conv1dOptions(in, out, k).stride(stride).padding(pad).dilation(dil));
}

template <typename T>
T field(const nlohmann::json& j, const char* name, T fallback) {
  if (!j.contains(name)) return fallback;
  // nlohmann converts a float to an integer with a plain cast, undefined beyond the integer's range (2e73 found
  // by fuzz_model_dir): integer fields take integers only.
  if constexpr (std::is_integral_v<T>)
    if (!j.at(name).is_number_integer())
      throw std::runtime_error(std::string("VQ config field \"") + name + "\" must be a whole number");
  try {
    return j.at(name).get<T>();
  } catch (const nlohmann::json::exception&) {
    throw std::runtime_error(std::string("VQ config field \"") + name + "\" has the wrong type");
  }
}

}  // namespace

void VqConfig::validate() const {
  auto require = [](bool ok, const std::string& what) {
    if (!ok) throw std::invalid_argument("invalid VQ config: " + what);
  };
  require(input_dim == kFeatureDim, "input_dim must be " + std::to_string(kFeatureDim));
  require(width >= 8 && width <= 4096, "width must be in [8, 4096]");
  require(code_dim >= 1 && code_dim <= 4096, "code_dim must be in [1, 4096]");
  require(codebook_size >= 2 && codebook_size <= 65536, "codebook_size must be in [2, 65536]");
  require(down_sampling >= 1 && down_sampling <= 4, "down_sampling must be in [1, 4]");
  require(res_depth >= 1 && res_depth <= 8, "res_depth must be in [1, 8]");
  require(dilation_growth >= 1 && dilation_growth <= 9, "dilation_growth must be in [1, 9]");
  require(ema_decay > 0 && ema_decay < 1, "ema_decay must be in (0, 1)");
  require(commitment_beta >= 0 && joint_loss_weight >= 0 && trajectory_loss_weight >= 0 &&
              root_path_loss_weight >= 0 && global_joint_loss_weight >= 0,
          "loss weights must be non-negative");
  model_file::require_network_size(network_values(), "VQ-VAE");
}

int64_t VqConfig::network_values() const {
  const auto conv = [](int64_t in, int64_t out, int64_t k) { return in * out * k + out; };
  const int64_t w = width;
  const int64_t residual = res_depth * (conv(w, w, 3) + conv(w, w, 1));
  const int64_t encoder = conv(input_dim, w, 3) + down_sampling * (conv(w, w, 4) + residual) + conv(w, code_dim, 3);
  const int64_t decoder = conv(code_dim, w, 3) + down_sampling * (residual + conv(w, w, 3)) + conv(w, w, 3) +
                          conv(w, input_dim, 3);
  const int64_t quantizer = 2 * codebook_size * code_dim + codebook_size + 1;
  return encoder + decoder + quantizer;
}

nlohmann::json VqConfig::to_json() const {
  return {{"input_dim", input_dim},         {"width", width},
          {"code_dim", code_dim},           {"codebook_size", codebook_size},
          {"down_sampling", down_sampling}, {"res_depth", res_depth},
          {"dilation_growth", dilation_growth}, {"ema_decay", ema_decay},
          {"commitment_beta", commitment_beta}, {"joint_loss_weight", joint_loss_weight},
          {"trajectory_loss_weight", trajectory_loss_weight}, {"root_path_loss_weight", root_path_loss_weight},
          {"global_joint_loss_weight", global_joint_loss_weight}};
}

VqConfig VqConfig::from_json(const nlohmann::json& j) {
  if (!j.is_object()) throw std::runtime_error("VQ config must be a JSON object");
  for (const char* required : {"width", "code_dim", "codebook_size"})
    if (!j.contains(required)) throw std::runtime_error(std::string("VQ config lacks \"") + required + "\"");
  VqConfig c;
  c.input_dim = field(j, "input_dim", c.input_dim);
  c.width = field(j, "width", c.width);
  c.code_dim = field(j, "code_dim", c.code_dim);
  c.codebook_size = field(j, "codebook_size", c.codebook_size);
  c.down_sampling = field(j, "down_sampling", c.down_sampling);
  c.res_depth = field(j, "res_depth", c.res_depth);
  c.dilation_growth = field(j, "dilation_growth", c.dilation_growth);
  c.ema_decay = field(j, "ema_decay", c.ema_decay);
  c.commitment_beta = field(j, "commitment_beta", c.commitment_beta);
  c.joint_loss_weight = field(j, "joint_loss_weight", c.joint_loss_weight);
  // Files written before the trajectory term existed were trained without it.
  c.trajectory_loss_weight = field(j, "trajectory_loss_weight", 0.0);
  c.root_path_loss_weight = field(j, "root_path_loss_weight", 0.0);
  c.global_joint_loss_weight = field(j, "global_joint_loss_weight", 0.0);
  try {
    c.validate();
  } catch (const std::invalid_argument& e) {
    throw std::runtime_error(e.what());
  }
  return c;
}

ResNet1DImpl::ResNet1DImpl(int64_t width, int64_t depth, int64_t growth) {
  for (int64_t i = 0; i < depth; ++i) {
    int64_t dil = static_cast<int64_t>(std::pow(growth, depth - 1 - i));
    auto a = register_module("block" + std::to_string(i) + "_conv", conv(width, width, 3, 1, dil, dil));
    auto b = register_module("block" + std::to_string(i) + "_proj", conv(width, width, 1, 1, 0));
    blocks_.emplace_back(a, b);
  }
}

torch::Tensor ResNet1DImpl::forward(torch::Tensor x) {
  for (auto& [a, b] : blocks_) x = x + b(torch::relu(a(torch::relu(x))));
  return x;
}

VqVaeImpl::VqVaeImpl(const VqConfig& config) : config_(config) {
  config.validate();
  const int64_t w = config.width;
  torch::nn::Sequential enc;
  enc->push_back(conv(config.input_dim, w, 3));
  enc->push_back(torch::nn::ReLU());
  for (int64_t i = 0; i < config.down_sampling; ++i) {
    enc->push_back(conv(w, w, 4, 2, 1));
    enc->push_back(ResNet1D(w, config.res_depth, config.dilation_growth));
  }
  enc->push_back(conv(w, config.code_dim, 3));
  encoder_ = register_module("encoder", enc);

  torch::nn::Sequential dec;
  dec->push_back(conv(config.code_dim, w, 3));
  dec->push_back(torch::nn::ReLU());
  for (int64_t i = 0; i < config.down_sampling; ++i) {
    dec->push_back(ResNet1D(w, config.res_depth, config.dilation_growth));
    dec->push_back(torch::nn::Upsample(
        torch::nn::UpsampleOptions().scale_factor(std::vector<double>{2.0}).mode(torch::kNearest)));
    dec->push_back(conv(w, w, 3));
  }
  dec->push_back(conv(w, w, 3));
  dec->push_back(torch::nn::ReLU());
  dec->push_back(conv(w, config.input_dim, 3));
  decoder_ = register_module("decoder", dec);

  quantizer_ = register_module("quantizer", Quantizer(config.codebook_size, config.code_dim, config.ema_decay));
}

torch::Tensor VqVaeImpl::encode_latent(const torch::Tensor& x) {
  if (x.dim() != 3 || x.size(2) != config_.input_dim || x.size(1) % config_.frames_per_token() != 0 ||
      x.size(1) == 0)
    throw std::invalid_argument("VQ-VAE input must be (batch, frames, " + std::to_string(config_.input_dim) +
                                ") with frames a positive multiple of " +
                                std::to_string(config_.frames_per_token()));
  return encoder_->forward(x.permute({0, 2, 1}));
}

torch::Tensor VqVaeImpl::encode(const torch::Tensor& x) {
  torch::Tensor z = encode_latent(x);
  const int64_t b = z.size(0), t = z.size(2);
  return quantizer_->nearest(z.permute({0, 2, 1}).reshape({b * t, config_.code_dim})).view({b, t});
}

torch::Tensor VqVaeImpl::decode_latent(const torch::Tensor& z) { return decoder_->forward(z).permute({0, 2, 1}); }

torch::Tensor VqVaeImpl::decode(const torch::Tensor& tokens) {
  if (tokens.dim() != 2) throw std::invalid_argument("tokens must be (batch, n)");
  if (tokens.numel() > 0 &&
      (tokens.min().item<int64_t>() < 0 || tokens.max().item<int64_t>() >= config_.codebook_size))
    throw std::invalid_argument("token out of range [0, " + std::to_string(config_.codebook_size) + ")");
  return decode_latent(quantizer_->lookup(tokens));
}

void TokenSearch::validate() const {
  if (candidates < 1)
    throw std::invalid_argument("the token search needs at least 1 candidate code per token, got " +
                                std::to_string(candidates) + " (--search 1 is nearest-code encoding)");
  if (lookahead < 0)
    throw std::invalid_argument("the token search lookahead must be 0 or more tokens, got " +
                                std::to_string(lookahead));
  if (passes < 1)
    throw std::invalid_argument("the token search needs at least 1 pass, got " + std::to_string(passes));
}

nlohmann::json TokenSearch::to_json() const {
  return {{"candidates", candidates}, {"lookahead", lookahead}, {"passes", passes}};
}

torch::Tensor VqVaeImpl::encode(const torch::Tensor& x, const torch::Tensor& mean, const torch::Tensor& std,
                                const TokenSearch& search) {
  search.validate();
  if (search.candidates == 1) return encode(x);
  torch::NoGradGuard no_grad;
  torch::Tensor z = encode_latent(x);
  const int64_t batch = z.size(0), n = z.size(2), f = config_.frames_per_token();
  const int64_t c = std::min(search.candidates, config_.codebook_size);
  torch::Tensor candidates =
      quantizer_->nearest_k(z.permute({0, 2, 1}).reshape({batch * n, config_.code_dim}), c).view({batch, n, c});
  torch::Tensor tokens = candidates.select(2, 0).clone();
  for (int64_t b = 0; b < batch; ++b) {
    torch::Tensor real = global_joints(x.narrow(0, b, 1) * std + mean);
    torch::Tensor row = tokens[b];
    for (int64_t step = 0; step < search.passes * n; ++step) {
      const int64_t i = step % n;
      const int64_t end = std::min(n, i + 1 + search.lookahead);
      torch::Tensor trial = row.narrow(0, 0, end).unsqueeze(0).repeat({c, 1});
      trial.select(1, i).copy_(candidates[b][i]);
      torch::Tensor decoded = global_joints(decode(trial) * std + mean);
      torch::Tensor error = (decoded - real.narrow(1, 0, end * f)).norm(2, -1).mean({1, 2});
      row[i] = candidates[b][i][error.argmin()];
    }
  }
  return tokens;
}

void VqVaeImpl::freeze_encoder() {
  encoder_frozen_ = true;
  for (auto& p : encoder_->parameters()) p.set_requires_grad(false);
  quantizer_->eval();
}

void VqVaeImpl::train(bool on) {
  torch::nn::Module::train(on);
  if (encoder_frozen_) quantizer_->eval();
}

namespace {

// What turns frame t's root-relative vectors into the world: the heading's cosine and sine (B, T) and the root
// x/z path (B, T, 2).
struct RootFrame {
  torch::Tensor cos, sin, xz;
};

RootFrame root_frame(const torch::Tensor& raw) {
  const int64_t b = raw.size(0), t = raw.size(1);
  // Frame t moves by frame t-1's velocity, turned to the world by the heading accumulated up to frame t.
  torch::Tensor previous = raw.narrow(1, 0, t - 1);
  torch::Tensor zero = torch::zeros({b, 1}, raw.options());
  const auto shifted = [&](int64_t dim) { return torch::cat({zero, previous.select(2, dim)}, 1); };
  torch::Tensor angle = 2 * torch::cumsum(shifted(FeatureLayout::kRootRotVel), 1);  // heading is a half-angle
  torch::Tensor vx = shifted(FeatureLayout::kRootLinVel), vz = shifted(FeatureLayout::kRootLinVel + 1);
  torch::Tensor c = torch::cos(angle), s = torch::sin(angle);
  return {c, s, torch::cumsum(torch::stack({vx * c - vz * s, vx * s + vz * c}, 2), 1)};
}

}  // namespace

torch::Tensor root_xz_path(const torch::Tensor& raw) { return root_frame(raw).xz; }

torch::Tensor global_joints(const torch::Tensor& raw) {
  const int64_t b = raw.size(0), t = raw.size(1);
  const RootFrame root = root_frame(raw);
  torch::Tensor ric = raw.narrow(2, FeatureLayout::kRic, 3 * (kNumJoints - 1)).reshape({b, t, kNumJoints - 1, 3});
  torch::Tensor c = root.cos.unsqueeze(2), s = root.sin.unsqueeze(2);
  torch::Tensor x = root.xz.select(2, 0).unsqueeze(2), z = root.xz.select(2, 1).unsqueeze(2);
  torch::Tensor px = ric.select(3, 0), py = ric.select(3, 1), pz = ric.select(3, 2);
  torch::Tensor body = torch::stack({px * c - pz * s + x, py, px * s + pz * c + z}, 3);
  torch::Tensor pelvis = torch::stack({x, raw.narrow(2, FeatureLayout::kRootHeight, 1), z}, 3);
  return torch::cat({pelvis, body}, 2);
}

std::pair<torch::Tensor, VqLoss> VqVaeImpl::forward(const torch::Tensor& x, const torch::Tensor& mean,
                                                    const torch::Tensor& std) {
  QuantizerOutput q = quantizer_->forward(encode_latent(x));
  torch::Tensor recon = decode_latent(q.quantized);
  VqLoss loss;
  loss.reconstruction = torch::smooth_l1_loss(recon, x);
  const int64_t ric = FeatureLayout::kRic, ric_len = FeatureLayout::kRot6d - FeatureLayout::kRic;
  loss.joints = torch::smooth_l1_loss(recon.narrow(2, ric, ric_len), x.narrow(2, ric, ric_len));
  const int64_t root_velocity_dims = FeatureLayout::kRootHeight;  // yaw rate and x/z velocity
  torch::Tensor drift = torch::cumsum(recon.narrow(2, 0, root_velocity_dims) - x.narrow(2, 0, root_velocity_dims), 1);
  loss.trajectory = drift.abs().mean() / x.size(1);
  if ((config_.root_path_loss_weight > 0 || config_.global_joint_loss_weight > 0) &&
      (!mean.defined() || !std.defined()))
    throw std::invalid_argument("the root-path and global-joint losses need the normalisation (mean and std) of the "
                                "features");
  const torch::Tensor zero = torch::zeros({}, x.options());
  torch::Tensor decoded, real;
  if (config_.root_path_loss_weight > 0 || config_.global_joint_loss_weight > 0) {
    decoded = recon * std + mean;
    real = x * std + mean;
  }
  loss.root_path =
      config_.root_path_loss_weight > 0 ? (root_xz_path(decoded) - root_xz_path(real)).abs().mean() : zero;
  loss.global_joints =
      config_.global_joint_loss_weight > 0 ? (global_joints(decoded) - global_joints(real)).abs().mean() : zero;
  loss.commitment = q.commitment;
  loss.perplexity = q.perplexity;
  loss.tokens = q.indices;
  loss.total = loss.reconstruction + config_.joint_loss_weight * loss.joints +
               config_.trajectory_loss_weight * loss.trajectory + config_.root_path_loss_weight * loss.root_path +
               config_.global_joint_loss_weight * loss.global_joints +
               config_.commitment_beta * loss.commitment;
  return {recon, loss};
}

void save_vqvae(const std::string& dir, VqVae& model, const torch::Tensor& mean, const torch::Tensor& std,
                const nlohmann::json& summary, bool half) {
  fs::create_directories(dir);
  model_file::TensorMap tensors = model_file::module_tensors(*model);
  model_file::save_tensors((fs::path(dir) / kVqWeights).string(),
                           half ? model_file::half_precision(std::move(tensors)) : tensors);
  nlohmann::json manifest = {{"format", kVqFormat},
                             {"format_version", kVqFormatVersion},
                             {"weights", kVqWeights},
                             {"weights_dtype", half ? "float16" : "float32"},
                             {"config", model->config().to_json()},
                             {"normalisation", {{"mean", model_file::tensor_to_json(mean)},
                                                {"std", model_file::tensor_to_json(std)}}},
                             {"training", summary}};
  model_file::write_manifest(dir, kVqManifest, manifest);
}

MotionTokenizer::MotionTokenizer(VqConfig config, VqVae model, torch::Tensor mean, torch::Tensor std,
                                 nlohmann::json manifest, std::string weights_path)
    : config_(std::move(config)), model_(std::move(model)), mean_(std::move(mean)), std_(std::move(std)),
      manifest_(std::move(manifest)), weights_path_(std::move(weights_path)) {}

MotionTokenizer MotionTokenizer::load(const std::string& model_dir) {
  nlohmann::json m = model_file::read_manifest(model_dir, kVqManifest, kVqFormat, kVqFormatVersion);
  std::string manifest_path = (fs::path(model_dir) / kVqManifest).string();
  if (!m.contains("config")) throw std::runtime_error(manifest_path + " lacks \"config\"");
  VqConfig config;
  try {
    config = VqConfig::from_json(m["config"]);
  } catch (const std::runtime_error& e) {
    throw std::runtime_error(manifest_path + ": " + e.what());
  }
  if (!m.contains("normalisation") || !m["normalisation"].is_object())
    throw std::runtime_error(manifest_path + " lacks \"normalisation\" (mean and std)");
  torch::Tensor mean = model_file::tensor_from_json(m["normalisation"].value("mean", nlohmann::json()),
                                                    config.input_dim, manifest_path + " normalisation.mean");
  torch::Tensor std = model_file::tensor_from_json(m["normalisation"].value("std", nlohmann::json()),
                                                   config.input_dim, manifest_path + " normalisation.std");
  if (!(std > 0).all().item<bool>())
    throw std::runtime_error(manifest_path + ": normalisation.std must be positive");
  VqVae model(config);
  std::string weights = model_file::weights_path(model_dir, kVqManifest, m, kVqWeights);
  model_file::assign_module_tensors(*model, model_file::load_tensors(weights), weights);
  if (!model->quantizer()->initialised())
    throw std::runtime_error(weights + " holds an untrained codebook; train the model first");
  model->eval();
  return MotionTokenizer(config, model, mean, std, m, weights);
}

torch::Tensor MotionTokenizer::encode_batch(const torch::Tensor& raw, const TokenSearch& search) const {
  torch::NoGradGuard no_grad;
  return model_->encode((raw.to(torch::kFloat32) - mean_) / std_, mean_, std_, search);
}

torch::Tensor MotionTokenizer::decode_batch(const torch::Tensor& tokens) const {
  torch::NoGradGuard no_grad;
  torch::Tensor motion = model_->decode(tokens.to(torch::kLong)) * std_ + mean_;
  // Finite weights can still overflow on their way through the decoder: NaN keyframes must never reach a rig.
  if (!torch::isfinite(motion).all().item<bool>())
    throw std::runtime_error(weights_path_ + ": decoding these tokens gives NaN or infinite motion (weights that "
                             "overflow: a damaged file or a diverged training run); restore the file or retrain the "
                             "tokenizer");
  return motion;
}

std::vector<int64_t> MotionTokenizer::encode(const Features& raw, const TokenSearch& search) const {
  const int64_t f = config_.frames_per_token();
  if (raw.cols() != config_.input_dim)
    throw std::invalid_argument("features must have " + std::to_string(config_.input_dim) + " columns, got " +
                                std::to_string(raw.cols()));
  int64_t rows = raw.rows() / f * f;
  if (rows == 0)
    throw std::invalid_argument("need at least " + std::to_string(f) + " feature rows to encode, got " +
                                std::to_string(raw.rows()));
  Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> m = raw.topRows(rows).cast<float>();
  torch::Tensor t = torch::from_blob(m.data(), {1, rows, raw.cols()}, torch::kFloat32);
  if (!torch::isfinite(t).all().item<bool>()) throw std::invalid_argument("features contain NaN or Inf");
  torch::Tensor tokens = encode_batch(t, search).contiguous();
  return std::vector<int64_t>(tokens.data_ptr<int64_t>(), tokens.data_ptr<int64_t>() + tokens.numel());
}

Features MotionTokenizer::decode(const std::vector<int64_t>& tokens) const {
  if (tokens.empty()) throw std::invalid_argument("no tokens to decode");
  torch::Tensor t = torch::tensor(tokens, torch::kLong).unsqueeze(0);
  torch::Tensor out = decode_batch(t).squeeze(0).to(torch::kFloat64).contiguous();
  return Eigen::Map<const Features>(out.data_ptr<double>(), out.size(0), out.size(1));
}

}  // namespace moddm
