#include <gtest/gtest.h>

#include <ATen/CPUGeneratorImpl.h>

#include "models/diffusion_loss.h"

namespace moddm {
namespace {

constexpr int64_t K = 5, T = 10, L = 6;

// Replaces heavily (β̄ up to 0.08 per code), so that the KL terms see the replace mass.
MaskAndReplaceSchedule heavy_schedule() { return MaskAndReplaceSchedule(K, T, 0.9, 0.01, 0.01, 0.6); }

struct Batch {
  torch::Tensor x0, x_t, t, valid;
};

// Three rows at steps 1, 4 and 9, noised by the forward process; the last row is padded after 4 tokens.
Batch make_batch(const MaskAndReplaceSchedule& sch) {
  auto gen = at::make_generator<at::CPUGeneratorImpl>(11);
  Batch b;
  b.x0 = torch::randint(0, K, {3, L}, gen, torch::kLong);
  b.t = torch::tensor({1, 4, 9}, torch::kLong);
  b.x_t = sch.q_sample(b.x0, b.t, gen);
  b.x_t[0][0] = K;  // at t = 1 both a masked and a replaced code
  b.x_t[0][1] = (b.x0[0][1].item<int64_t>() + 1) % K;
  b.valid = torch::ones({3, L}, torch::kBool);
  b.valid[2].narrow(0, 4, 2).fill_(false);
  return b;
}

torch::Tensor uniform_p(int64_t rows) { return torch::full({rows}, 1.0 / T); }

TEST(DiffusionLoss, PerfectPredictionHasZeroVariationalTerm) {
  const auto sch = heavy_schedule();
  const auto b = make_batch(sch);
  auto perfect = (1.0 - torch::one_hot(b.x0, K).to(torch::kFloat)) * -200.0f;
  auto r = diffusion_loss(sch, b.x0, b.x_t, b.t, perfect, b.valid, uniform_p(3), 0.0);
  EXPECT_LT(r.vb.abs().max().item<double>(), 1e-5) << r.vb;
  EXPECT_LT(r.aux.abs().max().item<double>(), 1e-5);
  auto wrong = (1.0 - torch::one_hot((b.x0 + 1).remainder(K), K).to(torch::kFloat)) * -200.0f;
  auto w = diffusion_loss(sch, b.x0, b.x_t, b.t, wrong, b.valid, uniform_p(3), 0.0);
  EXPECT_TRUE((w.vb > 0.1).all().item<bool>()) << w.vb;
}

// At t > 1 the term is KL(q(k_{t-1} | k_t, k_0) || p_θ(k_{t-1} | k_t)); at t = 1 it is −log p_θ(k_0 | k_1), the
// posterior at s = 0, which is p̂ itself whether k_1 is masked, kept or replaced. Padding is left out of the
// per-row means.
TEST(DiffusionLoss, TermsAreTheKlAndAtStepOneTheReconstructionNll) {
  const auto sch = heavy_schedule();
  const auto b = make_batch(sch);
  torch::manual_seed(3);
  auto logits = torch::randn({3, L, K}) * 2.0;
  auto r = diffusion_loss(sch, b.x0, b.x_t, b.t, logits, b.valid, uniform_p(3), 0.0);
  auto log_p = torch::log_softmax(logits, -1);
  for (int64_t row = 0; row < 3; ++row) {
    const int64_t t = b.t[row].item<int64_t>();
    auto x_t = b.x_t.narrow(0, row, 1), x0 = b.x0.narrow(0, row, 1);
    auto s = torch::tensor({t - 1}), tt = torch::tensor({t});
    auto model = sch.posterior(log_p.narrow(0, row, 1), x_t, s, tt)[0];                          // [L, K+1]
    auto truth = sch.posterior(sch.log_one_hot(x0).narrow(2, 0, K), x_t, s, tt)[0];
    double sum = 0, aux = 0;
    int64_t n = 0;
    for (int64_t l = 0; l < L; ++l) {
      if (!b.valid[row][l].item<bool>()) continue;
      const int64_t k0 = x0[0][l].item<int64_t>();
      ++n;
      aux -= log_p[row][l][k0].item<double>();
      if (t == 1) {
        sum -= model[l][k0].item<double>();
        EXPECT_NEAR(model[l][k0].item<double>(), log_p[row][l][k0].item<double>(), 1e-5) << "p_θ(k_0 | k_1) = p̂";
      } else {
        sum += (truth[l].exp() * (truth[l] - model[l])).sum().item<double>();
      }
    }
    EXPECT_NEAR(r.vb[row].item<double>(), sum / double(n), 1e-4) << "row " << row << ", t = " << t;
    EXPECT_NEAR(r.aux[row].item<double>(), aux / double(n), 1e-4) << "row " << row;
  }
}

// loss = Σ_rows n_row (vb + w_aux(t) aux) / (T p_t) / Σ n_row, with w_aux(t) = aux_weight (2 − t/T).
TEST(DiffusionLoss, ImportanceWeightAndAuxiliaryWeight) {
  const auto sch = heavy_schedule();
  const auto b = make_batch(sch);
  torch::manual_seed(4);
  auto logits = torch::randn({3, L, K});
  const std::vector<double> p = {0.05, 0.2, 0.1}, n = {6, 6, 4};
  const double aux_weight = 0.3;
  auto p_t = torch::tensor(std::vector<float>(p.begin(), p.end()));
  auto r = diffusion_loss(sch, b.x0, b.x_t, b.t, logits, b.valid, p_t, aux_weight);
  double expected = 0;
  for (int row = 0; row < 3; ++row) {
    const double t = double(b.t[row].item<int64_t>());
    expected += n[row] * (r.vb[row].item<double>() + aux_weight * (2.0 - t / T) * r.aux[row].item<double>()) /
                (T * p[row]);
  }
  EXPECT_NEAR(r.loss.item<double>(), expected / 16.0, 1e-4);
  // Under uniform sampling the weights are 1 and the loss is the token-weighted mean.
  auto u = diffusion_loss(sch, b.x0, b.x_t, b.t, logits, b.valid, uniform_p(3), 0.0);
  EXPECT_NEAR(u.loss.item<double>(), ((u.vb * torch::tensor({6.0, 6.0, 4.0})).sum() / 16.0).item<double>(), 1e-5);
  // The gradient reaches the logits through both terms.
  auto g = logits.clone().requires_grad_(true);
  diffusion_loss(sch, b.x0, b.x_t, b.t, g, b.valid, p_t, aux_weight).loss.backward();
  EXPECT_GT(g.grad().abs().sum().item<double>(), 0.0);
  EXPECT_EQ(g.grad()[2].narrow(0, 4, 2).abs().sum().item<double>(), 0.0) << "padding gets no gradient";
}

}  // namespace
}  // namespace moddm
