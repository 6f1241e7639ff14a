// VQ-Diffusion's training objective (Gu et al. 2022, eq. 11 with the auxiliary x0 term) and its importance
// sampling of training steps, on the mask-and-replace schedule.
#pragma once
#include <torch/torch.h>

#include <cstdint>
#include <utility>

#include "models/diffusion_schedule.h"

namespace moddm {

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

}  // namespace moddm
