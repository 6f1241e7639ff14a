#include "models/diffusion_schedule.h"

#include <cmath>
#include <stdexcept>
#include <string>

namespace moddm {

namespace {

double clamped_log(double p) { return p > 0 ? std::max(std::log(p), kLogZero) : kLogZero; }

// Gathers per-row entries table[s, t] as [B, 1, 1].
torch::Tensor gather2(const torch::Tensor& table, const torch::Tensor& s, const torch::Tensor& t) {
  return table.index({s, t}).view({-1, 1, 1});
}

}  // namespace

MaskAndReplaceSchedule::MaskAndReplaceSchedule(int64_t num_codes, int64_t steps, double alpha_bar_1,
                                               double alpha_bar_T, double gamma_bar_1, double gamma_bar_T)
    : num_codes_(num_codes), steps_(steps) {
  if (num_codes < 2) throw std::invalid_argument("diffusion schedule: need at least 2 codes, got " + std::to_string(num_codes));
  if (steps < 2) throw std::invalid_argument("diffusion schedule: need at least 2 steps, got " + std::to_string(steps));
  if (!(alpha_bar_1 + gamma_bar_1 <= 1.0 && alpha_bar_T + gamma_bar_T <= 1.0 && alpha_bar_1 > 0 && gamma_bar_T < 1))
    throw std::invalid_argument("diffusion schedule: alpha_bar + gamma_bar must stay within (0, 1]");
  auto f64 = torch::TensorOptions().dtype(torch::kFloat64);
  alpha_bar_ = torch::empty({steps + 1}, f64);
  gamma_bar_ = torch::empty({steps + 1}, f64);
  auto ab = alpha_bar_.accessor<double, 1>();
  auto gb = gamma_bar_.accessor<double, 1>();
  ab[0] = 1.0;
  gb[0] = 0.0;
  for (int64_t t = 1; t <= steps; ++t) {
    double f = double(t - 1) / double(steps - 1);
    ab[t] = alpha_bar_1 + f * (alpha_bar_T - alpha_bar_1);
    gb[t] = gamma_bar_1 + f * (gamma_bar_T - gamma_bar_1);
  }
  // Every transition s -> t is again mask-and-replace: α = ᾱ_t/ᾱ_s, 1−γ = (1−γ̄_t)/(1−γ̄_s), β = (1−α−γ)/K.
  auto la = torch::full({steps + 1, steps + 1}, kLogZero, f64);
  auto lb = la.clone(), lg = la.clone(), l1g = la.clone();
  auto A = la.accessor<double, 2>(), B = lb.accessor<double, 2>(), G = lg.accessor<double, 2>(), G1 = l1g.accessor<double, 2>();
  for (int64_t s = 0; s <= steps; ++s) {
    for (int64_t t = s; t <= steps; ++t) {
      double alpha = ab[t] / ab[s];
      double keep = (1.0 - gb[t]) / (1.0 - gb[s]);
      double beta = std::max(keep - alpha, 0.0) / double(num_codes);
      A[s][t] = clamped_log(alpha);
      B[s][t] = clamped_log(beta);
      G[s][t] = clamped_log(1.0 - keep);
      G1[s][t] = clamped_log(keep);
    }
  }
  log_alpha_ = la.to(torch::kFloat32);
  log_beta_ = lb.to(torch::kFloat32);
  log_gamma_ = lg.to(torch::kFloat32);
  log_1m_gamma_ = l1g.to(torch::kFloat32);
}

double MaskAndReplaceSchedule::alpha_bar(int64_t t) const { return alpha_bar_[t].item<double>(); }
double MaskAndReplaceSchedule::gamma_bar(int64_t t) const { return gamma_bar_[t].item<double>(); }
double MaskAndReplaceSchedule::beta_bar(int64_t t) const { return (1.0 - alpha_bar(t) - gamma_bar(t)) / double(num_codes_); }
double MaskAndReplaceSchedule::alpha(int64_t t) const { return alpha_bar(t) / alpha_bar(t - 1); }
double MaskAndReplaceSchedule::gamma(int64_t t) const { return 1.0 - (1.0 - gamma_bar(t)) / (1.0 - gamma_bar(t - 1)); }
double MaskAndReplaceSchedule::beta(int64_t t) const { return (1.0 - alpha(t) - gamma(t)) / double(num_codes_); }

MaskAndReplaceSchedule::Transition MaskAndReplaceSchedule::transition(const torch::Tensor& s, const torch::Tensor& t) const {
  if (s.dim() != 1 || t.dim() != 1 || s.size(0) != t.size(0))
    throw std::invalid_argument("diffusion schedule: steps must be [B] tensors of equal size");
  if ((s < 0).any().item<bool>() || (t > steps_).any().item<bool>() || (s > t).any().item<bool>())
    throw std::invalid_argument("diffusion schedule: steps must satisfy 0 <= s <= t <= " + std::to_string(steps_));
  auto si = s.to(torch::kLong), ti = t.to(torch::kLong);
  return {gather2(log_alpha_, si, ti), gather2(log_beta_, si, ti), gather2(log_gamma_, si, ti),
          gather2(log_1m_gamma_, si, ti)};
}

torch::Tensor MaskAndReplaceSchedule::push(const torch::Tensor& log_x_s, const torch::Tensor& s, const torch::Tensor& t) const {
  if (log_x_s.dim() != 3 || log_x_s.size(2) != num_classes())
    throw std::invalid_argument("diffusion schedule: expected log-probabilities [B, L, " + std::to_string(num_classes()) + "]");
  auto tr = transition(s, t);
  auto codes = log_x_s.narrow(2, 0, num_codes_);
  auto mask = log_x_s.narrow(2, num_codes_, 1);
  // A code stays with α and is replaced by each code with β (from any code state); mask stays mask.
  auto code_mass = torch::logsumexp(codes, 2, true);
  auto to_codes = torch::logaddexp(codes + tr.log_alpha, code_mass + tr.log_beta);
  auto to_mask = torch::logaddexp(mask, code_mass + tr.log_gamma);
  return torch::cat({to_codes, to_mask}, 2).clamp(kLogZero, 0.0);
}

torch::Tensor MaskAndReplaceSchedule::q_pred(const torch::Tensor& log_x0, const torch::Tensor& t) const {
  return push(log_x0, torch::zeros_like(t), t);
}

torch::Tensor MaskAndReplaceSchedule::posterior(const torch::Tensor& log_x0, const torch::Tensor& x_t,
                                                const torch::Tensor& s, const torch::Tensor& t) const {
  if (log_x0.dim() != 3 || log_x0.size(2) != num_codes_)
    throw std::invalid_argument("diffusion posterior: expected x0 log-probabilities [B, L, " + std::to_string(num_codes_) + "]");
  if (x_t.sizes() != log_x0.sizes().slice(0, 2))
    throw std::invalid_argument("diffusion posterior: x_t must be [B, L] matching the x0 prediction");
  if ((s >= t).any().item<bool>()) throw std::invalid_argument("diffusion posterior: needs s < t");
  // Every factor below is one value for all codes but the one x_t holds, so each is a per-row scalar plus a lift
  // of that single entry (none when x_t is [MASK]): a few passes over [B, L, K] instead of full likelihood tables.
  auto is_mask = (x_t == num_codes_).unsqueeze(2);                 // [B, L, 1]
  auto code = x_t.clamp_max(num_codes_ - 1).unsqueeze(2);          // [B, L, 1], the entry x_t lifts
  // log q(x_t | that code) - log q(x_t | any other code) for a transition.
  auto lift = [&](const Transition& tr) {
    return torch::where(is_mask, torch::zeros({1, 1, 1}), torch::logaddexp(tr.log_alpha, tr.log_beta) - tr.log_beta);
  };

  // Each k_0 term of Σ q(k_s | x_t, k_0) p̂(k_0) is divided by q(x_t | k_0) (Bayes' rule), normalised over k_0.
  auto q = log_x0.clamp_min(kLogZero).scatter_add(2, code, -lift(transition(torch::zeros_like(t), t)));
  // Pushed to step s (q(k_s | k_0)): a code stays with ᾱ_s, becomes each code with β̄_s, [MASK] with γ̄_s.
  // (Out of place throughout: the training loss differentiates through this.)
  auto to_s = transition(torch::zeros_like(s), s);
  auto codes = torch::logaddexp(q + (to_s.log_alpha - torch::logsumexp(q, 2, true)), to_s.log_beta).clamp(kLogZero, 0.0);
  // Times q(x_t | k_s): a code reaches x_t's code with β (α + β for that code itself) or [MASK] with γ; [MASK]
  // only stays [MASK].
  auto tr = transition(s, t);
  codes = (codes + torch::where(is_mask, tr.log_gamma, tr.log_beta)).scatter_add(2, code, lift(tr));
  auto pushed_mask = torch::logaddexp(torch::full({1, 1, 1}, kLogZero), to_s.log_gamma).clamp(kLogZero, 0.0);
  auto out = torch::cat({codes, pushed_mask + torch::where(is_mask, 0.0, kLogZero)}, 2);
  return (out - torch::logsumexp(out, 2, true)).clamp(kLogZero, 0.0);
}

torch::Tensor MaskAndReplaceSchedule::log_one_hot(const torch::Tensor& tokens) const {
  auto oh = torch::one_hot(tokens.to(torch::kLong), num_classes()).to(torch::kFloat32);
  return (1.0 - oh) * kLogZero;
}

torch::Tensor MaskAndReplaceSchedule::q_sample(const torch::Tensor& x0, const torch::Tensor& t, torch::Generator& gen) const {
  if (((x0 < 0) | (x0 >= num_codes_)).any().item<bool>())
    throw std::invalid_argument("diffusion: clean tokens must be codes in [0, " + std::to_string(num_codes_) + ")");
  return sample_categorical(q_pred(log_one_hot(x0), t), gen);
}

torch::Tensor sample_categorical(const torch::Tensor& log_probs, torch::Generator& gen) {
  // Gumbel noise -log(-log(u)), computed in place in the uniform draws.
  auto noise = torch::rand(log_probs.sizes(), gen, log_probs.options());
  noise.add_(1e-30).log_().neg_().add_(1e-30).log_().neg_();
  return noise.add_(log_probs).argmax(-1);
}

}  // namespace moddm
