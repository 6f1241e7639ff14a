// VQ-Diffusion's mask-and-replace discrete diffusion (Gu et al. 2022, section 3; REFERENCE.md section 4): K code
// states plus an absorbing [MASK] (index K). All maths lives here, in log space, tensors laid out [B, L, classes].
// Steps are 1-based: t in [1, T]; step 0 is the clean data, so q(k_0 | k_0) is the identity.
#pragma once
#include <torch/torch.h>

#include <cstdint>
#include <functional>
#include <utility>
#include <vector>

#include "motion/progress.h"

namespace moddm {

// Log-probabilities are clamped here, as in VQ-Diffusion (exp(-70) ~ 4e-31 is "impossible").
constexpr double kLogZero = -70.0;

class MaskAndReplaceSchedule {
 public:
  // ᾱ_t linear from alpha_bar_1 to alpha_bar_T, γ̄_t linear from gamma_bar_1 to gamma_bar_T (t = 1..T).
  MaskAndReplaceSchedule(int64_t num_codes, int64_t steps = 100, double alpha_bar_1 = 0.99999,
                         double alpha_bar_T = 0.000009, double gamma_bar_1 = 0.000009, double gamma_bar_T = 0.99999);

  int64_t num_codes() const { return num_codes_; }
  int64_t num_classes() const { return num_codes_ + 1; }
  int64_t mask_index() const { return num_codes_; }
  int64_t steps() const { return steps_; }

  // Cumulative probabilities of q(k_t | k_0), t in [0, T]: keep-and-not-replaced ᾱ, replace-by-each-code β̄, mask γ̄.
  double alpha_bar(int64_t t) const;
  double beta_bar(int64_t t) const;
  double gamma_bar(int64_t t) const;
  // One-step probabilities of q(k_t | k_{t-1}), t in [1, T].
  double alpha(int64_t t) const;
  double beta(int64_t t) const;
  double gamma(int64_t t) const;

  // log q(k_t | k_s) applied to a distribution over k_s (log_x_s [B, L, K+1], s < t or s == t), per-row steps
  // s, t ([B] int64). s = 0 gives VQ-Diffusion's q_pred, s = t - 1 its q_pred_one_timestep.
  torch::Tensor push(const torch::Tensor& log_x_s, const torch::Tensor& s, const torch::Tensor& t) const;
  torch::Tensor q_pred(const torch::Tensor& log_x0, const torch::Tensor& t) const;

  // log p(k_s | k_t) = log Σ_{k_0} q(k_s | k_t, k_0) p̂(k_0) for s < t: the x0-parameterised posterior of
  // VQ-Diffusion's q_posterior, normalised over k_s. log_x0 [B, L, K] are log-probabilities over the codes, x_t
  // [B, L] token indices. s = t - 1 is the ordinary reverse step; s < t - 1 jumps (fast sampling) with the exact
  // multi-step transition q(k_t | k_s), itself mask-and-replace.
  torch::Tensor posterior(const torch::Tensor& log_x0, const torch::Tensor& x_t, const torch::Tensor& s,
                          const torch::Tensor& t) const;

  // Draws k_t ~ q(k_t | k_0) for tokens x0 [B, L] at steps t [B].
  torch::Tensor q_sample(const torch::Tensor& x0, const torch::Tensor& t, torch::Generator& gen) const;

  // log one-hot [B, L, K+1] of token indices, zeros at kLogZero.
  torch::Tensor log_one_hot(const torch::Tensor& tokens) const;

 private:
  // Log coefficients of the transition s -> t, gathered per row as [B, 1, 1] float tensors.
  struct Transition {
    torch::Tensor log_alpha, log_beta, log_gamma, log_1m_gamma;
  };
  Transition transition(const torch::Tensor& s, const torch::Tensor& t) const;

  int64_t num_codes_, steps_;
  // float64 [T+1] cumulative tables, index t = step.
  torch::Tensor alpha_bar_, gamma_bar_;
  // float32 [T+1, T+1] log coefficients of every transition s -> t (rows s, columns t; s > t unused).
  torch::Tensor log_alpha_, log_beta_, log_gamma_, log_1m_gamma_;
};

// Gumbel-max sampling from log-probabilities [.., C]: index tensor [..].
torch::Tensor sample_categorical(const torch::Tensor& log_probs, torch::Generator& gen);

// Classifier-free guidance on the x0 prediction: log p̃ = log p_u + s (log p_c − log p_u), renormalised and clamped.
// s = 1 gives log p_c back (no guidance).
torch::Tensor guide(const torch::Tensor& log_p_cond, const torch::Tensor& log_p_uncond, double scale);

// Truncation: keeps, per position, the most probable classes until their cumulative probability reaches r (the
// top class always stays), sets the rest to kLogZero and renormalises. r >= 1 returns the input.
torch::Tensor truncate(const torch::Tensor& log_probs, double r);

// Picks training steps: uniform until every step has been seen `warmup` times, then importance-sampled with
// p(t) ∝ sqrt(E[L_t²]) (a running average), as VQ-Diffusion's sample_time. Its state goes into checkpoints.
class StepSampler {
 public:
  explicit StepSampler(int64_t steps, int64_t warmup = 10);
  // Steps [B] (1-based) and their probabilities p(t) [B].
  std::pair<torch::Tensor, torch::Tensor> sample(int64_t batch, torch::Generator& gen) const;
  // Records per-row losses L_t for steps t.
  void update(const torch::Tensor& t, const torch::Tensor& loss);
  bool warmed_up() const;
  torch::Tensor& history() { return history_; }
  torch::Tensor& counts() { return counts_; }

 private:
  int64_t steps_, warmup_;
  torch::Tensor history_, counts_;  // float64 [T]: running E[L_t²], number of updates
};

// VQ-Diffusion's training objective for one batch.
struct DiffusionLoss {
  torch::Tensor loss;     // scalar to minimise: Σ_rows (L_vb + w(t) L_aux) / p(t), per valid token
  torch::Tensor vb;       // [B] per-row variational term per valid token (KL; −log p(k_0) at t = 1)
  torch::Tensor aux;      // [B] per-row −log p̂(k_0) per valid token
};

// x0 [B, L] true tokens, x_t [B, L] their noised version at steps t [B], logits [B, L, K] the denoiser's x0
// prediction, valid [B, L] bool (false at padding, excluded), p_t [B] the probability t was drawn with.
// aux_weight scales the auxiliary term by aux_weight (2 − t/T) (VQ-Diffusion's adaptive form).
DiffusionLoss diffusion_loss(const MaskAndReplaceSchedule& schedule, const torch::Tensor& x0, const torch::Tensor& x_t,
                             const torch::Tensor& t, const torch::Tensor& logits, const torch::Tensor& valid,
                             const torch::Tensor& p_t, double aux_weight);

// Reverse process settings. steps < T jumps t -> s along an evenly strided subset of the T steps.
struct SamplingOptions {
  int64_t steps = 0;        // 0: all of the schedule's T steps
  double guidance = 4.0;    // classifier-free guidance scale s; 1 = no guidance (the null pass is skipped)
  double truncation = 1.0;  // keep the top classes up to this cumulative probability; 1 = off
  uint64_t seed = 0;
};

// The x0 prediction: logits [rows, L, K] for tokens x_t [rows, L] at step t. With with_null the batch holds the N
// samples twice, rows [0, N) under the caption and [N, 2N) under the null condition, so that the guided and the
// unguided prediction come from one forward pass.
using X0Predictor = std::function<torch::Tensor(const torch::Tensor& x_t, int64_t t, bool with_null)>;

// The descending steps T = t_n > ... > t_1 > 0 visited by a sampler of `steps` steps (0 = all).
std::vector<int64_t> sampling_steps(int64_t schedule_steps, int64_t steps);

// Samples `count` token sequences of `length` codes: starts all-[MASK] at t = T, then for each visited step draws
// k_s ~ p(k_s | k_t) from the (guided, truncated) x0 prediction. Reports (step, total) to progress; throws
// Cancelled when it returns false. Returns [count, length] int64 codes.
torch::Tensor sample_tokens(const MaskAndReplaceSchedule& schedule, const X0Predictor& predict, int64_t count,
                            int64_t length, const SamplingOptions& options, const ProgressFn& progress = {});

}  // namespace moddm
