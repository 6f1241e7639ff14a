#include "models/diffusion_schedule.h"

#include <ATen/CPUGeneratorImpl.h>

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
  const auto B = x_t.size(0), L = x_t.size(1);
  auto is_mask = (x_t == num_codes_).unsqueeze(2);                                     // [B, L, 1]
  auto same = torch::one_hot(x_t.clamp_max(num_codes_ - 1), num_codes_).to(torch::kBool) & ~is_mask;  // [B, L, K]

  // log q(x_t | k_0 = i) over the codes i.
  auto tr0 = transition(torch::zeros_like(t), t);
  auto stay0 = torch::logaddexp(tr0.log_alpha, tr0.log_beta);
  auto log_qt = torch::where(same, stay0.expand({B, L, num_codes_}),
                             torch::where(is_mask, tr0.log_gamma, tr0.log_beta).expand({B, L, num_codes_}));
  auto q = log_x0.clamp_min(kLogZero) - log_qt;
  q = q - torch::logsumexp(q, 2, true);
  auto zero = torch::full({B, L, 1}, kLogZero, q.options());
  auto pushed = push(torch::cat({q, zero}, 2), torch::zeros_like(s), s);              // [B, L, K+1]

  // log q(x_t | k_s = m) over all states m.
  auto tr = transition(s, t);
  auto stay = torch::logaddexp(tr.log_alpha, tr.log_beta);
  auto to_codes = torch::where(same, stay.expand({B, L, num_codes_}),
                               torch::where(is_mask, tr.log_gamma, tr.log_beta).expand({B, L, num_codes_}));
  auto from_mask = torch::where(is_mask, torch::zeros_like(zero), zero);
  auto lik = torch::cat({to_codes, from_mask}, 2);

  auto out = pushed + lik;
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
  auto u = torch::rand(log_probs.sizes(), gen, log_probs.options());
  auto gumbel = -torch::log(-torch::log(u + 1e-30) + 1e-30);
  return (log_probs + gumbel).argmax(-1);
}

torch::Tensor guide(const torch::Tensor& log_p_cond, const torch::Tensor& log_p_uncond, double scale) {
  auto out = log_p_uncond + scale * (log_p_cond - log_p_uncond);
  return (out - torch::logsumexp(out, -1, true)).clamp(kLogZero, 0.0);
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

StepSampler::StepSampler(int64_t steps, int64_t warmup)
    : steps_(steps), warmup_(warmup),
      history_(torch::zeros({steps}, torch::kFloat64)), counts_(torch::zeros({steps}, torch::kFloat64)) {}

bool StepSampler::warmed_up() const { return (counts_ > double(warmup_)).all().item<bool>(); }

std::pair<torch::Tensor, torch::Tensor> StepSampler::sample(int64_t batch, torch::Generator& gen) const {
  if (!warmed_up()) {
    auto t = torch::randint(1, steps_ + 1, {batch}, gen, torch::kLong);
    return {t, torch::full({batch}, 1.0 / double(steps_))};
  }
  auto w = torch::sqrt(history_ + 1e-10) + 1e-4;
  w[0] = w[1];  // the t = 1 term is a reconstruction loss on another scale; weight it like t = 2
  auto p = w / w.sum();
  auto t = torch::multinomial(p, batch, /*replacement=*/true, gen);
  return {t + 1, p.index({t}).to(torch::kFloat32)};
}

void StepSampler::update(const torch::Tensor& t, const torch::Tensor& loss) {
  auto tc = t.to(torch::kLong).contiguous();
  auto lc = loss.detach().to(torch::kFloat64).contiguous();
  auto h = history_.accessor<double, 1>();
  auto c = counts_.accessor<double, 1>();
  const int64_t* tp = tc.data_ptr<int64_t>();
  const double* lp = lc.data_ptr<double>();
  for (int64_t i = 0; i < tc.numel(); ++i) {
    int64_t k = tp[i] - 1;
    h[k] = 0.1 * lp[i] * lp[i] + 0.9 * h[k];
    c[k] += 1.0;
  }
}

DiffusionLoss diffusion_loss(const MaskAndReplaceSchedule& schedule, const torch::Tensor& x0, const torch::Tensor& x_t,
                             const torch::Tensor& t, const torch::Tensor& logits, const torch::Tensor& valid,
                             const torch::Tensor& p_t, double aux_weight) {
  const int64_t K = schedule.num_codes();
  auto log_x0_pred = torch::log_softmax(logits, -1).clamp_min(kLogZero);
  auto log_x0_true = schedule.log_one_hot(x0).narrow(2, 0, K);
  auto s = t - 1;
  auto log_true = schedule.posterior(log_x0_true, x_t, s, t);
  auto log_model = schedule.posterior(log_x0_pred, x_t, s, t);
  auto kl = (log_true.exp() * (log_true - log_model)).sum(-1);            // [B, L]
  auto idx = x0.to(torch::kLong).unsqueeze(2);
  auto nll = -log_model.gather(2, idx).squeeze(2);                         // at t = 1 the posterior is p̂(k_0)
  auto first = (t == 1).unsqueeze(1);
  auto vb_tok = torch::where(first, nll, kl);
  auto aux_tok = -log_x0_pred.gather(2, idx).squeeze(2);
  auto v = valid.to(torch::kFloat32);
  auto n = v.sum(1).clamp_min(1.0);
  auto vb = (vb_tok * v).sum(1) / n;
  auto aux = (aux_tok * v).sum(1) / n;
  auto tf = t.to(torch::kFloat32);
  auto w_aux = aux_weight * (2.0 - tf / double(schedule.steps()));
  // 1/(T p(t)) keeps the importance-sampled estimate unbiased and equal to 1 under uniform sampling.
  auto w = 1.0 / (double(schedule.steps()) * p_t.to(torch::kFloat32));
  auto loss = ((vb + w_aux * aux) * w * n).sum() / n.sum();
  return {loss, vb, aux};
}

}  // namespace moddm

namespace moddm {

std::vector<int64_t> sampling_steps(int64_t schedule_steps, int64_t steps) {
  if (steps == 0) steps = schedule_steps;
  if (steps < 1 || steps > schedule_steps)
    throw std::invalid_argument("sampling steps must be between 1 and the model's " + std::to_string(schedule_steps) +
                                " diffusion steps, got " + std::to_string(steps));
  std::vector<int64_t> out;
  for (int64_t k = steps; k >= 1; --k) out.push_back((k * schedule_steps + steps - 1) / steps);
  return out;
}

torch::Tensor sample_tokens(const MaskAndReplaceSchedule& schedule, const X0Predictor& predict, int64_t count,
                            int64_t length, const SamplingOptions& options, const ProgressFn& progress) {
  if (count < 1) throw std::invalid_argument("sample count must be at least 1, got " + std::to_string(count));
  if (length < 1) throw std::invalid_argument("token length must be at least 1, got " + std::to_string(length));
  if (!(options.guidance >= 0.0)) throw std::invalid_argument("guidance scale must be >= 0");
  torch::NoGradGuard no_grad;
  auto gen = at::make_generator<at::CPUGeneratorImpl>(options.seed);
  const auto ts = sampling_steps(schedule.steps(), options.steps);
  const bool guided = options.guidance != 1.0;
  auto x = torch::full({count, length}, schedule.mask_index(), torch::kLong);
  for (size_t i = 0; i < ts.size(); ++i) {
    const int64_t t = ts[i], s = i + 1 < ts.size() ? ts[i + 1] : 0;
    torch::Tensor log_x0;
    if (guided) {
      auto both = torch::log_softmax(predict(torch::cat({x, x}, 0), t, true), -1);
      log_x0 = guide(both.narrow(0, 0, count), both.narrow(0, count, count), options.guidance);
    } else {
      log_x0 = torch::log_softmax(predict(x, t, false), -1).clamp_min(kLogZero);
    }
    log_x0 = truncate(log_x0, options.truncation);
    if (s == 0) {
      x = sample_categorical(log_x0, gen);  // the posterior at s = 0 is the x0 prediction itself
    } else {
      auto tt = torch::full({count}, t, torch::kLong), ss = torch::full({count}, s, torch::kLong);
      x = sample_categorical(schedule.posterior(log_x0, x, ss, tt), gen);
    }
    report_progress(progress, int64_t(i + 1), int64_t(ts.size()), "step " + std::to_string(t));
  }
  return x;
}

}  // namespace moddm
