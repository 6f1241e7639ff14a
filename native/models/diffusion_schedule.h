// VQ-Diffusion's mask-and-replace discrete diffusion (Gu et al. 2022, section 3; REFERENCE.md section 4): K code
// states plus an absorbing [MASK] (index K): the forward process and its posterior, in log space, tensors laid out
// [B, L, classes]. The loss is in diffusion_loss.h, the reverse process in diffusion_sampler.h.
// Steps are 1-based: t in [1, T]; step 0 is the clean data, so q(k_0 | k_0) is the identity.
#pragma once
#include <torch/torch.h>

#include <cstdint>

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

}  // namespace moddm
