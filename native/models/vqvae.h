// Motion tokenizer: a T2M-GPT-style convolutional VQ-VAE (REFERENCE.md section 3). The encoder halves the
// time axis twice (4 frames per token); the decoder mirrors it with nearest-neighbour upsampling.
#pragma once
#include <torch/torch.h>

#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "models/quantizer.h"
#include "motion/skeleton.h"

namespace moddm {

// The architecture and quantiser settings; also what vqvae.json stores under "config".
struct VqConfig {
  int64_t input_dim = kFeatureDim;
  int64_t width = 256;          // channels of the conv stack
  int64_t code_dim = 256;       // h
  int64_t codebook_size = 512;  // K
  int64_t down_sampling = 2;    // each halves the frame rate: 4 frames per token
  int64_t res_depth = 3;        // residual blocks per level, dilations 9, 3, 1
  int64_t dilation_growth = 3;
  double ema_decay = 0.99;
  double commitment_beta = 0.02;
  double joint_loss_weight = 0.5;  // extra SmoothL1 on the ric dims 4:67
  // L1 on the running sum of the root-velocity error (dims 0:3), per window frame. Per-frame losses leave a
  // small steady bias in the decoded root speed, and the integrated root trajectory turns it into metres of drift.
  double trajectory_loss_weight = 0.3;
  // L1 in metres between the decoded and the real root x/z path, integrated through the decoded yaw as
  // features_to_joints does. The normalised losses weigh a yaw-rate error like any other feature, yet it turns
  // every later step of the path; this term scores the path itself (docs/RESULTS.md: fine-tuning v3 with it
  // cut the global test MPJPE without costing root-aligned accuracy).
  double root_path_loss_weight = 2.0;
  // L1 in metres between the decoded and the real global joint positions, as features_to_joints recovers them
  // (the tokenizer's global MPJPE). The root path misses turning on the spot, yet a heading error there swings
  // every joint around the pelvis.
  double global_joint_loss_weight = 4.0;

  int64_t frames_per_token() const { return int64_t{1} << down_sampling; }
  void validate() const;
  // Parameters and buffers (codebook and its EMA statistics included) of a VqVae built from this config.
  int64_t network_values() const;
  nlohmann::json to_json() const;
  static VqConfig from_json(const nlohmann::json& j);  // throws on missing/invalid fields
};

struct VqLoss {
  torch::Tensor total, reconstruction, joints, trajectory, root_path, global_joints, commitment, perplexity;
  torch::Tensor tokens;  // (B, T/4) the codes the batch was quantised to
};

// Root x/z positions (B, T, 2) of raw features (B, T, 263), starting at the origin: the differentiable
// counterpart of the root path in features_to_joints.
torch::Tensor root_xz_path(const torch::Tensor& raw);
// Global joint positions (B, T, 22, 3) of raw features, root starting at the origin facing +z: the
// differentiable counterpart of features_to_joints.
torch::Tensor global_joints(const torch::Tensor& raw);

// Analysis-by-synthesis encoding, as CELP speech coders search their codebooks. Each nearest-code token carries
// a small yaw-rate and velocity error, and the root path integrates it into drift that every later frame
// inherits. Token by token from the first, this tries the `candidates` nearest codes and keeps the one whose
// decoded motion, up to `lookahead` tokens further on, is closest to the input in global joint positions, so a
// token can win back the drift of the ones before it. candidates = 1 is plain nearest-code encoding.
// The defaults are the tokenizer's encoding (docs/RESULTS.md, "Analysis-by-synthesis encoding").
struct TokenSearch {
  int64_t candidates = 16;
  int64_t lookahead = 8;
  int64_t passes = 1;  // later passes choose again, now seeing the searched tokens ahead
  void validate() const;
  nlohmann::json to_json() const;
  static TokenSearch nearest() { return {1, 0, 1}; }
};

// Residual stack: blocks x + Conv1x1(ReLU(Conv_k3,dilation(ReLU(x)))), dilations growth^(depth-1) ... 1.
class ResNet1DImpl : public torch::nn::Module {
 public:
  ResNet1DImpl(int64_t width, int64_t depth, int64_t growth);
  torch::Tensor forward(torch::Tensor x);

 private:
  std::vector<std::pair<torch::nn::Conv1d, torch::nn::Conv1d>> blocks_;
};
TORCH_MODULE(ResNet1D);

class VqVaeImpl : public torch::nn::Module {
 public:
  explicit VqVaeImpl(const VqConfig& config);

  // x: (B, T, 263) normalised, T a multiple of frames_per_token().
  torch::Tensor encode_latent(const torch::Tensor& x);  // (B, h, T/4) pre-quantisation
  torch::Tensor encode(const torch::Tensor& x);         // (B, T/4) int64 tokens
  // encode() with a TokenSearch; mean/std (263,) undo the normalisation of x.
  torch::Tensor encode(const torch::Tensor& x, const torch::Tensor& mean, const torch::Tensor& std,
                       const TokenSearch& search);
  torch::Tensor decode(const torch::Tensor& tokens);    // (B, T/4) -> (B, T, 263) normalised
  torch::Tensor decode_latent(const torch::Tensor& z);  // (B, h, T/4) -> (B, T, 263)
  // Reconstruction and the training loss. mean/std (263,) undo the normalisation for the root-path and
  // global-joint losses and may be left undefined only when both weights are 0.
  std::pair<torch::Tensor, VqLoss> forward(const torch::Tensor& x, const torch::Tensor& mean = {},
                                           const torch::Tensor& std = {});

  // Keeps the encoder and the codebook as they are (no gradients, no EMA updates, no code resets), so that
  // training changes only the decoder, nearest-code encoding gives the same tokens, and every token sequence
  // keeps meaning the same motion: a fine-tuned decoder then serves a diffusion model trained on the old tokens.
  void freeze_encoder();
  bool encoder_frozen() const { return encoder_frozen_; }
  void train(bool on = true) override;

  const VqConfig& config() const { return config_; }
  Quantizer quantizer() const { return quantizer_; }

 private:
  VqConfig config_;
  torch::nn::Sequential encoder_{nullptr}, decoder_{nullptr};
  Quantizer quantizer_{nullptr};
  bool encoder_frozen_ = false;
};
TORCH_MODULE(VqVae);

// Model directory files.
inline constexpr const char* kVqManifest = "vqvae.json";
inline constexpr const char* kVqWeights = "vqvae.pt";
inline constexpr const char* kVqFormat = "moddm-vqvae";
inline constexpr int kVqFormatVersion = 1;

// Writes vqvae.json + vqvae.pt (atomically). `summary` goes under "training"; mean/std are the (263,)
// normalisation. half stores the weights as fp16 (manifest "weights_dtype": "float16").
void save_vqvae(const std::string& dir, VqVae& model, const torch::Tensor& mean, const torch::Tensor& std,
                const nlohmann::json& summary, bool half = false);

// The trained tokenizer: raw (unnormalised) features <-> tokens. Inference only, thread-compatible for const use.
class MotionTokenizer {
 public:
  // Validates the manifest (format, version, config), the normalisation and every tensor's shape.
  static MotionTokenizer load(const std::string& model_dir);

  // raw: (T, 263); T is cropped to a multiple of 4 (at least 4 rows needed). Returns T/4 tokens.
  std::vector<int64_t> encode(const Features& raw, const TokenSearch& search = {}) const;
  // tokens -> (4n, 263) raw features.
  Features decode(const std::vector<int64_t>& tokens) const;
  // Batched: raw (B, T, 263) float32 -> (B, T/4) int64; tokens (B, n) -> (B, 4n, 263) raw float32. Decoding
  // throws std::runtime_error, naming the weight file, when the weights overflow to NaN or infinite motion.
  torch::Tensor encode_batch(const torch::Tensor& raw, const TokenSearch& search = {}) const;
  torch::Tensor decode_batch(const torch::Tensor& tokens) const;

  int codebook_size() const { return static_cast<int>(config_.codebook_size); }
  const VqConfig& config() const { return config_; }
  const nlohmann::json& manifest() const { return manifest_; }
  const torch::Tensor& mean() const { return mean_; }
  const torch::Tensor& std() const { return std_; }
  VqVae& model() const { return model_; }

 private:
  MotionTokenizer(VqConfig config, VqVae model, torch::Tensor mean, torch::Tensor std, nlohmann::json manifest,
                  std::string weights_path);
  VqConfig config_;
  mutable VqVae model_;
  torch::Tensor mean_, std_;
  nlohmann::json manifest_;
  std::string weights_path_;
};

}  // namespace moddm
