#include "models/diffusion_sampler.h"

#include <ATen/CPUGeneratorImpl.h>

#include <stdexcept>
#include <string>
#include <tuple>
#include <utility>

namespace moddm {

torch::Tensor guide(const torch::Tensor& log_p_cond, const torch::Tensor& log_p_uncond, double scale) {
  auto out = (log_p_cond - log_p_uncond).mul_(scale).add_(log_p_uncond);
  return out.sub_(torch::logsumexp(out, -1, true)).clamp_(kLogZero, 0.0);
}

torch::Tensor truncate(const torch::Tensor& log_probs, double r) {
  if (r >= 1.0) return log_probs;
  if (!(r > 0.0)) throw std::invalid_argument("truncation must be in (0, 1], got " + std::to_string(r));
  auto sorted = log_probs.sort(-1, /*descending=*/true);
  auto p = std::get<0>(sorted).exp();
  auto before = p.cumsum(-1) - p;  // probability of the classes ranked above
  auto keep = torch::zeros_like(log_probs, torch::kBool).scatter(-1, std::get<1>(sorted), before < r);
  auto out = torch::where(keep, log_probs, torch::full_like(log_probs, kLogZero));
  return (out - torch::logsumexp(out, -1, true)).clamp(kLogZero, 0.0);
}

std::vector<int64_t> sampling_steps(int64_t schedule_steps, int64_t steps) {
  if (steps == 0) steps = schedule_steps;
  if (steps < 1 || steps > schedule_steps)
    throw std::invalid_argument("sampling steps must be between 1 and the model's " + std::to_string(schedule_steps) +
                                " diffusion steps, got " + std::to_string(steps));
  std::vector<int64_t> out;
  for (int64_t k = steps; k >= 1; --k) out.push_back((k * schedule_steps + steps - 1) / steps);
  return out;
}

namespace {

// The known tokens and keep-mask expanded to [count, length], checked against the schedule's codes.
std::pair<torch::Tensor, torch::Tensor> expand_known(const KnownTokens& known, int64_t count, int64_t length,
                                                     int64_t num_codes) {
  if (!known.tokens.defined())
    throw std::invalid_argument("in-painting: a keep-mask needs the tokens it keeps");
  auto fit = [&](const torch::Tensor& x, const char* what) {
    const bool shared = x.dim() == 1 && x.size(0) == length;
    const bool per_sample = x.dim() == 2 && x.size(0) == count && x.size(1) == length;
    if (!shared && !per_sample)
      throw std::invalid_argument(std::string("in-painting: the ") + what + " must be [" + std::to_string(length) +
                                  "] or [" + std::to_string(count) + ", " + std::to_string(length) + "]");
    return x.expand({count, length}).contiguous();
  };
  auto keep = fit(known.keep.to(torch::kBool), "keep-mask");
  auto tokens = fit(known.tokens.to(torch::kLong), "known tokens");
  auto kept = tokens.masked_select(keep);
  if (kept.numel() > 0 && ((kept < 0) | (kept >= num_codes)).any().item<bool>())
    throw std::invalid_argument("in-painting: known tokens must be codes in [0, " + std::to_string(num_codes) + ")");
  return {torch::where(keep, tokens, torch::zeros_like(tokens)), keep};
}

}  // namespace

torch::Tensor sample_tokens(const MaskAndReplaceSchedule& schedule, const X0Predictor& predict, int64_t count,
                            int64_t length, const SamplingOptions& options, const ProgressFn& progress,
                            const KnownTokens& known) {
  if (count < 1) throw std::invalid_argument("sample count must be at least 1, got " + std::to_string(count));
  if (length < 1) throw std::invalid_argument("token length must be at least 1, got " + std::to_string(length));
  if (!(options.guidance >= 0.0)) throw std::invalid_argument("guidance scale must be >= 0");
  torch::NoGradGuard no_grad;
  auto gen = at::make_generator<at::CPUGeneratorImpl>(options.seed);
  const auto ts = sampling_steps(schedule.steps(), options.steps);
  const bool guided = options.guidance != 1.0;
  auto x = torch::full({count, length}, schedule.mask_index(), torch::kLong);
  torch::Tensor given, keep, keep_x0, given_x0;
  if (!known.empty()) {
    std::tie(given, keep) = expand_known(known, count, length, schedule.num_codes());
    keep_x0 = keep.unsqueeze(2);
    given_x0 = schedule.log_one_hot(given).narrow(2, 0, schedule.num_codes());
    x = torch::where(keep, given, x);
  }
  for (size_t i = 0; i < ts.size(); ++i) {
    const int64_t t = ts[i], s = i + 1 < ts.size() ? ts[i + 1] : 0;
    if (keep.defined() && known.noised)
      x = torch::where(keep, schedule.q_sample(given, torch::full({count}, t, torch::kLong), gen), x);
    torch::Tensor log_x0;
    if (guided) {
      auto both = torch::log_softmax(predict(torch::cat({x, x}, 0), t, true), -1);
      log_x0 = guide(both.narrow(0, 0, count), both.narrow(0, count, count), options.guidance);
    } else {
      log_x0 = torch::log_softmax(predict(x, t, false), -1).clamp_min(kLogZero);
    }
    // Finite weights can still overflow: tokens drawn from NaN would look valid and decode to some other motion.
    if (torch::isnan(log_x0).any().item<bool>())
      throw std::runtime_error("the denoiser's prediction at step " + std::to_string(t) +
                               " holds NaN (weights that overflow: a damaged diffusion.pt or a diverged training run); "
                               "restore the model's files or retrain it");
    log_x0 = truncate(log_x0, options.truncation);
    if (keep.defined()) log_x0 = torch::where(keep_x0, given_x0, log_x0);
    if (s == 0) {
      x = sample_categorical(log_x0, gen);  // the posterior at s = 0 is the x0 prediction itself
    } else {
      auto tt = torch::full({count}, t, torch::kLong), ss = torch::full({count}, s, torch::kLong);
      x = sample_categorical(schedule.posterior(log_x0, x, ss, tt), gen);
    }
    if (keep.defined()) x = torch::where(keep, given, x);
    report_progress(progress, int64_t(i + 1), int64_t(ts.size()), "step " + std::to_string(t));
  }
  return x;
}

}  // namespace moddm
