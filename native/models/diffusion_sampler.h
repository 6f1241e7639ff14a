// The reverse process of the mask-and-replace diffusion: strided steps, classifier-free guidance, truncation and
// in-painting (tokens given in advance are kept while the rest are sampled).
#pragma once
#include <torch/torch.h>

#include <cstdint>
#include <functional>
#include <vector>

#include "models/diffusion_schedule.h"
#include "motion/progress.h"

namespace moddm {

// Classifier-free guidance on the x0 prediction: log p̃ = log p_u + s (log p_c − log p_u), renormalised and clamped.
// s = 1 gives log p_c back (no guidance).
torch::Tensor guide(const torch::Tensor& log_p_cond, const torch::Tensor& log_p_uncond, double scale);

// Truncation: keeps, per position, the most probable classes until their cumulative probability reaches r (the
// top class always stays), sets the rest to kLogZero and renormalises. r >= 1 returns the input.
torch::Tensor truncate(const torch::Tensor& log_probs, double r);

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

// Tokens given in advance (in-painting): where `keep` is true the sample holds `tokens` at every step, in the state
// x_t and as a one-hot x0 prediction, so the rest is sampled around them. Both [length] (the same for every sample)
// or [count, length]; tokens at positions not kept are ignored. Undefined tensors: nothing is given.
struct KnownTokens {
  torch::Tensor tokens;  // int64 codes
  torch::Tensor keep;    // bool
  // Shown noised: at each step t the denoiser sees the known tokens as the forward process would leave them at t
  // (mostly [MASK] early on), as in training, instead of clean; the x0 prediction stays one-hot and the result
  // still holds them exactly.
  bool noised = false;
  bool empty() const { return !keep.defined(); }
};

// Samples `count` token sequences of `length` codes: starts from [MASK] (and the known tokens) at t = T, then for
// each visited step draws k_s ~ p(k_s | k_t) from the (guided, truncated) x0 prediction. Reports (step, total) to
// progress; throws Cancelled when it returns false, std::runtime_error when a prediction holds NaN. Returns
// [count, length] int64 codes.
torch::Tensor sample_tokens(const MaskAndReplaceSchedule& schedule, const X0Predictor& predict, int64_t count,
                            int64_t length, const SamplingOptions& options, const ProgressFn& progress = {},
                            const KnownTokens& known = {});

}  // namespace moddm
