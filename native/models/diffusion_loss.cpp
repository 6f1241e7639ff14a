#include "models/diffusion_loss.h"

namespace moddm {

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
