#include <gtest/gtest.h>

#include <ATen/CPUGeneratorImpl.h>

#include <cmath>
#include <vector>

#include "models/diffusion_loss.h"
#include "models/diffusion_sampler.h"
#include "models/diffusion_schedule.h"

namespace moddm {
namespace {

using Matrix = std::vector<std::vector<double>>;  // M[i][j] = q(next = j | previous = i), K codes + mask (last)

Matrix mask_and_replace(int K, double alpha, double beta, double gamma) {
  Matrix m(K + 1, std::vector<double>(K + 1, 0.0));
  for (int i = 0; i < K; ++i) {
    for (int j = 0; j < K; ++j) m[i][j] = beta + (i == j ? alpha : 0.0);
    m[i][K] = gamma;
  }
  m[K][K] = 1.0;
  return m;
}

Matrix identity(int n) {
  Matrix m(n, std::vector<double>(n, 0.0));
  for (int i = 0; i < n; ++i) m[i][i] = 1.0;
  return m;
}

Matrix multiply(const Matrix& a, const Matrix& b) {
  const size_t n = a.size();
  Matrix c(n, std::vector<double>(n, 0.0));
  for (size_t i = 0; i < n; ++i)
    for (size_t k = 0; k < n; ++k)
      for (size_t j = 0; j < n; ++j) c[i][j] += a[i][k] * b[k][j];
  return c;
}

// Product of the one-step matrices s+1 .. t.
Matrix steps_product(const MaskAndReplaceSchedule& sch, int s, int t) {
  const int K = int(sch.num_codes());
  Matrix m = identity(K + 1);
  for (int u = s + 1; u <= t; ++u) m = multiply(m, mask_and_replace(K, sch.alpha(u), sch.beta(u), sch.gamma(u)));
  return m;
}

Matrix cumulative(const MaskAndReplaceSchedule& sch, int t) {
  return mask_and_replace(int(sch.num_codes()), sch.alpha_bar(t), sch.beta_bar(t), sch.gamma_bar(t));
}

// The default schedule replaces almost nothing (β̄ ~ 2.5e-7 at K = 4, below the tolerances), so the replace terms
// are also checked on one whose uniform-replace mass is large: β̄ reaches 0.098 per code (39 % of all mass) and the
// one-step β 0.19.
std::vector<MaskAndReplaceSchedule> schedules_to_check() {
  return {MaskAndReplaceSchedule(4, 10), MaskAndReplaceSchedule(4, 10, 0.9, 0.01, 0.01, 0.6)};
}

TEST(MaskAndReplaceSchedule, ClosedFormMatchesProductOfOneStepMatrices) {
  for (const auto& sch : schedules_to_check()) {
    for (int t = 1; t <= 10; ++t) {
      Matrix prod = steps_product(sch, 0, t), closed = cumulative(sch, t);
      for (int i = 0; i <= 4; ++i)
        for (int j = 0; j <= 4; ++j)
          EXPECT_NEAR(prod[i][j], closed[i][j], 1e-6) << "β̄_1=" << sch.beta_bar(1) << " t=" << t << " i=" << i << " j=" << j;
    }
    EXPECT_GT(sch.beta(5), 0.0);
  }
  MaskAndReplaceSchedule sch(4, 10);
  EXPECT_NEAR(sch.alpha_bar(1), 0.99999, 1e-12);
  EXPECT_NEAR(sch.gamma_bar(10), 0.99999, 1e-12);
  EXPECT_GT(schedules_to_check()[1].beta_bar(10), 0.09);
  EXPECT_GT(schedules_to_check()[1].beta(10), 0.15);
}

TEST(MaskAndReplaceSchedule, PushMatchesExplicitMatrices) {
  // Rows: each state one-hot, plus an arbitrary mixture including mask mass.
  std::vector<std::vector<double>> dists;
  for (int i = 0; i <= 4; ++i) {
    std::vector<double> d(5, 0.0);
    d[i] = 1.0;
    dists.push_back(d);
  }
  dists.push_back({0.1, 0.2, 0.3, 0.15, 0.25});
  const std::vector<std::pair<int, int>> pairs = {{0, 1}, {0, 7}, {3, 4}, {2, 9}, {0, 10}};
  for (const auto& sch : schedules_to_check()) {
    for (auto [s, t] : pairs) {
      Matrix m = steps_product(sch, s, t);
      auto x = torch::empty({1, int64_t(dists.size()), 5});
      for (size_t r = 0; r < dists.size(); ++r)
        for (int i = 0; i < 5; ++i) x[0][r][i] = std::log(std::max(dists[r][i], 1e-35));
      auto out = sch.push(x.clamp_min(kLogZero), torch::tensor({int64_t(s)}), torch::tensor({int64_t(t)})).exp();
      for (size_t r = 0; r < dists.size(); ++r)
        for (int j = 0; j < 5; ++j) {
          double expected = 0;
          for (int i = 0; i < 5; ++i) expected += dists[r][i] * m[i][j];
          EXPECT_NEAR(out[0][r][j].item<double>(), expected, 1e-6)
              << "β̄_1=" << sch.beta_bar(1) << " s=" << s << " t=" << t << " row=" << r;
        }
    }
  }
}

TEST(MaskAndReplaceSchedule, PosteriorEqualsBayesOverExplicitMatrices) {
  const int K = 4;
  const std::vector<double> p0 = {0.5, 0.1, 0.3, 0.1};  // x0 prediction over codes
  auto log_x0 = torch::tensor(std::vector<float>(p0.begin(), p0.end())).log().view({1, 1, K}).expand({1, K + 1, K}).contiguous();
  auto x_t = torch::arange(K + 1).view({1, K + 1});  // every state, code and mask, once
  for (const auto& sch : schedules_to_check()) {
    for (auto [s, t] : std::vector<std::pair<int, int>>{{0, 1}, {4, 5}, {9, 10}, {2, 6}, {0, 8}}) {
      Matrix qs = cumulative(sch, s), qt = cumulative(sch, t), step = steps_product(sch, s, t);
      auto post = sch.posterior(log_x0, x_t, torch::tensor({int64_t(s)}), torch::tensor({int64_t(t)})).exp();
      for (int xt = 0; xt <= K; ++xt) {
        // Bayes: q(k_s = m | k_t, k_0 = i) = q(m | i) q(k_t | m) / q(k_t | i), mixed over p̂(i).
        std::vector<double> expected(K + 1, 0.0);
        for (int i = 0; i < K; ++i)
          for (int m = 0; m <= K; ++m) expected[m] += p0[i] * qs[i][m] * step[m][xt] / qt[i][xt];
        for (int m = 0; m <= K; ++m)
          EXPECT_NEAR(post[0][xt][m].item<double>(), expected[m], 1e-5)
              << "β̄_1=" << sch.beta_bar(1) << " s=" << s << " t=" << t << " x_t=" << xt << " m=" << m;
      }
    }
  }
}

TEST(MaskAndReplaceSchedule, PosteriorAtStepZeroIsTheX0Prediction) {
  MaskAndReplaceSchedule sch(5, 20);
  auto log_x0 = torch::log_softmax(torch::randn({2, 3, 5}), -1);
  auto x_t = torch::tensor({{5, 1, 2}, {0, 5, 5}});
  auto post = sch.posterior(log_x0, x_t, torch::tensor({0, 0}), torch::tensor({1, 1}));
  // Non-mask x_t = j slightly favours j, but at t = 1 the mask rows must reproduce p̂ exactly.
  EXPECT_TRUE(torch::allclose(post.index({0, 0}).narrow(0, 0, 5).exp(), log_x0.index({0, 0}).exp(), 1e-5, 1e-6));
  EXPECT_TRUE(torch::allclose(post.index({1, 2}).narrow(0, 0, 5).exp(), log_x0.index({1, 2}).exp(), 1e-5, 1e-6));
}

TEST(MaskAndReplaceSchedule, QSampleAtTheLastStepIsAlmostAllMask) {
  MaskAndReplaceSchedule sch(8, 100);
  auto gen = at::make_generator<at::CPUGeneratorImpl>(3);
  auto x0 = torch::randint(0, 8, {4, 49}, gen, torch::kLong);
  auto last = sch.q_sample(x0, torch::full({4}, 100, torch::kLong), gen);
  EXPECT_GT((last == 8).to(torch::kFloat).mean().item<double>(), 0.99);
  auto first = sch.q_sample(x0, torch::full({4}, 1, torch::kLong), gen);
  EXPECT_TRUE(torch::equal(first, x0));
}

TEST(MaskAndReplaceSchedule, RejectsBadInput) {
  EXPECT_THROW(MaskAndReplaceSchedule(1, 100), std::invalid_argument);
  EXPECT_THROW(MaskAndReplaceSchedule(8, 1), std::invalid_argument);
  MaskAndReplaceSchedule sch(8, 10);
  auto log_x0 = torch::log_softmax(torch::randn({1, 3, 8}), -1);
  auto x_t = torch::full({1, 3}, 8, torch::kLong);
  EXPECT_THROW(sch.posterior(log_x0, x_t, torch::tensor({5}), torch::tensor({5})), std::invalid_argument);
  EXPECT_THROW(sch.posterior(log_x0, x_t, torch::tensor({0}), torch::tensor({11})), std::invalid_argument);
  EXPECT_THROW(sch.posterior(log_x0.narrow(2, 0, 7), x_t, torch::tensor({0}), torch::tensor({1})), std::invalid_argument);
  auto gen = at::make_generator<at::CPUGeneratorImpl>(0);
  EXPECT_THROW(sch.q_sample(torch::full({1, 3}, 8, torch::kLong), torch::tensor({1}), gen), std::invalid_argument);
  EXPECT_THROW(sampling_steps(100, 101), std::invalid_argument);
  EXPECT_THROW(truncate(log_x0, 0.0), std::invalid_argument);
}

TEST(MaskAndReplaceSchedule, StridedStepsEndAtOne) {
  auto s = sampling_steps(100, 25);
  ASSERT_EQ(s.size(), 25u);
  EXPECT_EQ(s.front(), 100);
  EXPECT_EQ(s[1], 96);
  EXPECT_EQ(s.back(), 4);
  auto all = sampling_steps(100, 0);
  ASSERT_EQ(all.size(), 100u);
  EXPECT_EQ(all.back(), 1);
  auto odd = sampling_steps(100, 30);
  EXPECT_EQ(odd.size(), 30u);
  for (size_t i = 1; i < odd.size(); ++i) EXPECT_LT(odd[i], odd[i - 1]);
}

TEST(Guidance, ScaleOneIsTheConditionalAndTruncationKeepsTheTop) {
  auto c = torch::log_softmax(torch::randn({2, 3, 6}), -1), u = torch::log_softmax(torch::randn({2, 3, 6}), -1);
  EXPECT_TRUE(torch::allclose(guide(c, u, 1.0), c, 1e-5, 1e-6));
  EXPECT_FALSE(torch::allclose(guide(c, u, 4.0), c, 1e-3, 1e-3));
  auto p = torch::tensor({0.5f, 0.3f, 0.15f, 0.05f}).log().view({1, 1, 4});
  auto tr = truncate(p, 0.7).exp().view({4});
  EXPECT_NEAR(tr[0].item<double>(), 0.5 / 0.8, 1e-5);
  EXPECT_NEAR(tr[1].item<double>(), 0.3 / 0.8, 1e-5);
  EXPECT_LT(tr[2].item<double>(), 1e-20);
  EXPECT_NEAR(truncate(p, 0.01).exp()[0][0][0].item<double>(), 1.0, 1e-6);
}

// p̃ ∝ p_u^(1−s) p_c^s at s = 4 on hand-made distributions; the inputs carry arbitrary offsets (unnormalised
// logits) that only the renormalisation removes, and a class pushed below e^-70 is clamped there.
TEST(Guidance, ScaleFourIsTheRenormalisedClosedForm) {
  const std::vector<double> pc = {0.6, 0.3, 0.1, 1e-9}, pu = {0.2, 0.5, 0.2, 0.1};
  const double s = 4.0;
  std::vector<double> expected(4);
  double z = 0;
  for (int k = 0; k < 4; ++k) z += expected[k] = std::pow(pu[k], 1 - s) * std::pow(pc[k], s);
  for (double& e : expected) e /= z;
  EXPECT_NEAR(expected[0], 0.99525, 1e-5);  // 16.2 / (16.2 + 0.0648 + 0.0125 + 1e-33)
  auto log_c = torch::tensor(std::vector<float>(pc.begin(), pc.end())).log().view({1, 1, 4}) + 3.0f;
  auto log_u = torch::tensor(std::vector<float>(pu.begin(), pu.end())).log().view({1, 1, 4}) - 2.0f;
  auto out = guide(log_c, log_u, s).view({4});
  for (int k = 0; k < 3; ++k) EXPECT_NEAR(out[k].exp().item<double>(), expected[k], 1e-5) << "class " << k;
  EXPECT_NEAR(out.exp().sum().item<double>(), 1.0, 1e-5);
  EXPECT_FLOAT_EQ(out[3].item<float>(), float(kLogZero)) << "log p̃ = " << std::log(expected[3]) << " is clamped";
}

TEST(StepSampler, UniformThenImportanceWeighted) {
  StepSampler sampler(10, 2);
  auto gen = at::make_generator<at::CPUGeneratorImpl>(1);
  EXPECT_FALSE(sampler.warmed_up());
  for (int r = 0; r < 3; ++r) {
    auto t = torch::arange(1, 11);
    // Step 7 has a much larger loss than the others.
    auto loss = torch::where(t == 7, torch::full({10}, 10.0), torch::full({10}, 0.1));
    sampler.update(t, loss);
  }
  EXPECT_TRUE(sampler.warmed_up());
  auto [t, p] = sampler.sample(2000, gen);
  EXPECT_GE(t.min().item<int64_t>(), 1);
  EXPECT_LE(t.max().item<int64_t>(), 10);
  EXPECT_GT((t == 7).to(torch::kFloat).mean().item<double>(), 0.5);
  EXPECT_NEAR(p.index({(t == 7).nonzero().view(-1)[0]}).item<double>(), (t == 7).to(torch::kFloat).mean().item<double>(), 0.05);
}

}  // namespace
}  // namespace moddm
