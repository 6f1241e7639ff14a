#include <gtest/gtest.h>

#include <ATen/CPUGeneratorImpl.h>

#include "models/denoiser.h"
#include "models/diffusion_sampler.h"
#include "models/motion_generator.h"

namespace moddm {
namespace {

constexpr int64_t K = 12, L = 9, T = 20;

torch::Tensor target_tokens(int64_t n) { return torch::arange(n * L).view({n, L}).remainder(K); }

// Logits that put (almost) all mass on `tokens`.
torch::Tensor sharp_logits(const torch::Tensor& tokens) {
  return torch::one_hot(tokens, K).to(torch::kFloat) * 50.0f;
}

TEST(DiffusionSampler, StartsAllMaskAtTheLastStep) {
  MaskAndReplaceSchedule sch(K, T);
  std::vector<int64_t> seen_steps;
  torch::Tensor first;
  X0Predictor predict = [&](const torch::Tensor& x_t, int64_t t, bool) {
    if (!first.defined()) first = x_t.clone();
    seen_steps.push_back(t);
    return torch::zeros({x_t.size(0), x_t.size(1), K});
  };
  SamplingOptions o;
  o.guidance = 1.0;
  sample_tokens(sch, predict, 3, L, o);
  ASSERT_TRUE(first.defined());
  EXPECT_TRUE((first == K).all().item<bool>());
  ASSERT_EQ(seen_steps.size(), size_t(T));
  EXPECT_EQ(seen_steps.front(), T);
  EXPECT_EQ(seen_steps.back(), 1);
}

TEST(DiffusionSampler, OracleDenoiserRecoversTheTokens) {
  MaskAndReplaceSchedule sch(K, T);
  auto truth = target_tokens(4);
  X0Predictor oracle = [&](const torch::Tensor& x_t, int64_t, bool with_null) {
    EXPECT_FALSE(with_null);
    return sharp_logits(truth.narrow(0, 0, x_t.size(0)));
  };
  for (int64_t steps : {0, 5, 1}) {
    SamplingOptions o;
    o.guidance = 1.0;
    o.steps = steps;
    o.seed = 7;
    EXPECT_TRUE(torch::equal(sample_tokens(sch, oracle, 4, L, o), truth)) << "steps " << steps;
  }
}

// The last step samples straight from the x0 prediction, so an oracle that knows x0 recovers it whatever the
// posterior does. Here the data are independent per position with known marginals π, and the predictor is the
// exact Bayes p(k_0 | k_t) ∝ π q(k_t | k_0). The reverse process through the posterior then samples the forward
// chain conditioned on its start, k_T all [MASK] (the chain is Markov, so p(k_s | k_t, k_T) = p(k_s | k_t)): at every
// visited step t, strided jumps included, k_t follows q(k_t) q(k_T = mask | k_t) / γ̄_T, and k_0 follows π. The
// schedule replaces heavily (β̄ up to 0.098 per code, jumps of four steps replace up to 0.18 per code) and leaves
// 40 % unmasked at T, so that the replace terms and the start condition matter.
TEST(DiffusionSampler, NoisyBayesOracleGivesTheChainsMarginalsAtEveryStridedStep) {
  constexpr int64_t K4 = 4, T20 = 20, N = 600;
  MaskAndReplaceSchedule sch(K4, T20, 0.9, 0.01, 0.01, 0.6);
  torch::manual_seed(5);
  const auto log_pi = torch::log_softmax(torch::randn({L, K4}) * 1.5, -1).to(torch::kFloat64);  // [L, K]
  std::vector<std::pair<int64_t, torch::Tensor>> seen;  // (t, x_t)
  X0Predictor bayes = [&](const torch::Tensor& x_t, int64_t t, bool) {
    seen.emplace_back(t, x_t.clone());
    const double a = sch.alpha_bar(t), b = sch.beta_bar(t);
    // log q(k_t | k_0 = i): a constant over i for a masked k_t, log(β̄ + ᾱ [i = k_t]) for a code.
    auto same = torch::one_hot(x_t.clamp_max(K4 - 1), K4).to(torch::kFloat64);
    auto log_q = torch::where((x_t == K4).unsqueeze(2), torch::zeros_like(same), (same * a + b).log());
    return (log_pi.unsqueeze(0) + log_q).to(torch::kFloat32);
  };
  SamplingOptions o;
  o.guidance = 1.0;
  o.steps = 5;  // t = 20, 16, 12, 8, 4, then 0
  o.seed = 3;
  auto out = sample_tokens(sch, bayes, N, L, o);
  ASSERT_EQ(seen.size(), 5u);
  const auto pi = log_pi.exp();
  auto check = [&](const torch::Tensor& x, const torch::Tensor& expected, const std::string& where) {
    for (int64_t c = 0; c < expected.size(1); ++c) {
      auto error = (x == c).to(torch::kFloat64).mean(0) - expected.select(1, c);  // [L]
      // N = 600 draws per position: 4.5 standard errors at p = 0.5, and 4.4 for the mean over the L positions.
      EXPECT_LT(error.abs().max().item<double>(), 0.09) << where << ", state " << c;
      EXPECT_LT(error.mean().abs().item<double>(), 0.03) << where << ", state " << c;
    }
  };
  const double gT = sch.gamma_bar(T20);
  for (size_t i = 1; i < seen.size(); ++i) {
    const int64_t t = seen[i].first;
    const double g = sch.gamma_bar(t), to_mask = 1.0 - (1.0 - gT) / (1.0 - g);  // a code masked by step T
    auto codes = (pi * sch.alpha_bar(t) + sch.beta_bar(t)) * (to_mask / gT);
    auto expected = torch::cat({codes, torch::full({L, 1}, g / gT, torch::kFloat64)}, 1);
    check(seen[i].second, expected, "x_t at t = " + std::to_string(t));
  }
  check(out, pi, "x_0");
}

// A predictor whose answer depends on x_t, the step and the condition, so that sampling is genuinely random.
struct NoisyPredictor {
  torch::Tensor cond_bias = torch::randn({L, K}), null_bias = torch::randn({L, K}), mix = torch::randn({K + 1, K});
  int64_t calls = 0, rows_seen = 0;
  torch::Tensor operator()(const torch::Tensor& x_t, int64_t t, bool with_null) {
    ++calls;
    rows_seen = x_t.size(0);
    auto base = torch::nn::functional::embedding(x_t, mix) * (double(t) / T);
    if (!with_null) return base + cond_bias;
    const int64_t n = x_t.size(0) / 2;
    return torch::cat({base.narrow(0, 0, n) + cond_bias, base.narrow(0, n, n) + null_bias}, 0);
  }
};

TEST(DiffusionSampler, SameSeedSameTokens) {
  torch::manual_seed(1);
  MaskAndReplaceSchedule sch(K, T);
  NoisyPredictor p;
  X0Predictor predict = [&](const torch::Tensor& x, int64_t t, bool w) { return p(x, t, w); };
  SamplingOptions o;
  o.seed = 11;
  auto a = sample_tokens(sch, predict, 3, L, o), b = sample_tokens(sch, predict, 3, L, o);
  EXPECT_TRUE(torch::equal(a, b));
  o.seed = 12;
  EXPECT_FALSE(torch::equal(a, sample_tokens(sch, predict, 3, L, o)));
  EXPECT_TRUE((a >= 0).all().item<bool>() && (a < K).all().item<bool>());
}

TEST(DiffusionSampler, GuidanceRunsOneBatchedPassAndScaleOneIsConditional) {
  torch::manual_seed(2);
  MaskAndReplaceSchedule sch(K, T);
  NoisyPredictor p;
  X0Predictor predict = [&](const torch::Tensor& x, int64_t t, bool w) { return p(x, t, w); };
  SamplingOptions o;
  o.seed = 5;
  o.guidance = 1.0;
  auto plain = sample_tokens(sch, predict, 3, L, o);
  EXPECT_EQ(p.rows_seen, 3);
  p.calls = 0;
  o.guidance = 1.0 + 1e-7;  // takes the guided path, which at s -> 1 must reduce to the conditional
  auto guided_one = sample_tokens(sch, predict, 3, L, o);
  EXPECT_EQ(p.rows_seen, 6);
  EXPECT_EQ(p.calls, T);  // one forward pass per step for both halves
  EXPECT_TRUE(torch::equal(plain, guided_one));
  o.guidance = 4.0;
  EXPECT_FALSE(torch::equal(plain, sample_tokens(sch, predict, 3, L, o)));
}

TEST(DiffusionSampler, CancelsThroughTheProgressCallback) {
  MaskAndReplaceSchedule sch(K, T);
  X0Predictor predict = [&](const torch::Tensor& x, int64_t, bool) { return torch::zeros({x.size(0), x.size(1), K}); };
  int64_t calls = 0;
  ProgressFn stop_at_3 = [&](int64_t done, int64_t total, const std::string&) {
    EXPECT_EQ(total, T);
    ++calls;
    return done < 3;
  };
  SamplingOptions o;
  EXPECT_THROW(sample_tokens(sch, predict, 1, L, o, stop_at_3), Cancelled);
  EXPECT_EQ(calls, 3);
  EXPECT_THROW(sample_tokens(sch, predict, 0, L, o), std::invalid_argument);
  o.steps = T + 1;
  EXPECT_THROW(sample_tokens(sch, predict, 1, L, o), std::invalid_argument);
}

// A denoiser whose weights overflow predicts NaN: an error, not tokens drawn from it.
TEST(DiffusionSampler, APredictionHoldingNaNIsAnError) {
  MaskAndReplaceSchedule sch(K, T);
  X0Predictor predict = [&](const torch::Tensor& x, int64_t t, bool) {
    torch::Tensor logits = torch::zeros({x.size(0), x.size(1), K});
    if (t < T) logits[0][0][0] = NAN;
    return logits;
  };
  SamplingOptions o;
  try {
    sample_tokens(sch, predict, 1, L, o);
    ADD_FAILURE() << "sampled from NaN";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("prediction at step " + std::to_string(T - 1) + " holds NaN"),
              std::string::npos) << e.what();
  }
}

TEST(DiffusionInpainting, EverythingKnownComesBackUnchanged) {
  MaskAndReplaceSchedule sch(K, T);
  auto given = target_tokens(2);
  X0Predictor predict = [&](const torch::Tensor& x_t, int64_t, bool) {
    EXPECT_TRUE(torch::equal(x_t.narrow(0, 0, 2), given));
    return torch::randn({x_t.size(0), x_t.size(1), K});
  };
  SamplingOptions o;
  o.seed = 3;
  auto out = sample_tokens(sch, predict, 2, L, o, {}, {given, torch::ones({2, L}, torch::kBool)});
  EXPECT_TRUE(torch::equal(out, given));
}

TEST(DiffusionInpainting, KnownTokensNeverChangeAtAnyStep) {
  torch::manual_seed(8);
  MaskAndReplaceSchedule sch(K, T);
  NoisyPredictor p;
  auto given = torch::randint(0, K, {L}, torch::kLong);
  auto keep = torch::zeros({L}, torch::kBool);
  keep.narrow(0, 0, 3).fill_(true);
  keep[L - 1] = true;
  int64_t calls = 0;
  X0Predictor checked = [&](const torch::Tensor& x_t, int64_t t, bool w) {
    ++calls;
    for (int64_t r = 0; r < x_t.size(0); ++r)  // caption and null rows alike
      EXPECT_TRUE(torch::equal(x_t[r].masked_select(keep), given.masked_select(keep))) << "step " << t;
    return p(x_t, t, w);
  };
  SamplingOptions o;
  o.guidance = 4.0;
  o.truncation = 0.9;
  o.steps = 7;
  auto out = sample_tokens(sch, checked, 3, L, o, {}, {given, keep});
  EXPECT_EQ(calls, 7);
  for (int64_t r = 0; r < 3; ++r) EXPECT_TRUE(torch::equal(out[r].masked_select(keep), given.masked_select(keep)));

  // The free positions are sampled, not fixed; with nothing kept, sampling is exactly as without in-painting.
  X0Predictor plain = [&](const torch::Tensor& x, int64_t t, bool w) { return p(x, t, w); };
  o.guidance = 1.0;
  o.truncation = 1.0;
  o.steps = 0;
  auto free = ~keep.expand({3, L});
  o.seed = 1;
  auto a = sample_tokens(sch, plain, 3, L, o, {}, {given, keep});
  o.seed = 2;
  auto b = sample_tokens(sch, plain, 3, L, o, {}, {given, keep});
  EXPECT_FALSE(torch::equal(a.masked_select(free), b.masked_select(free)));
  EXPECT_TRUE(torch::equal(sample_tokens(sch, plain, 3, L, o),
                           sample_tokens(sch, plain, 3, L, o, {}, {given, torch::zeros({L}, torch::kBool)})));
}

TEST(DiffusionInpainting, NoisedKnownTokensAreRevealedStepByStepAndKeptInTheResult) {
  torch::manual_seed(9);
  MaskAndReplaceSchedule sch(K, T);
  NoisyPredictor p;
  auto given = torch::randint(0, K, {L}, torch::kLong);
  auto keep = torch::zeros({L}, torch::kBool);
  keep.narrow(0, 0, 5).fill_(true);
  std::vector<double> shown;  // share of the known positions shown as their token, per step
  X0Predictor predict = [&](const torch::Tensor& x_t, int64_t t, bool w) {
    auto rows = x_t.narrow(0, 0, 3).masked_select(keep.expand({3, L}));
    shown.push_back((rows == given.masked_select(keep).repeat({3})).to(torch::kFloat).mean().item<double>());
    return p(x_t, t, w);
  };
  SamplingOptions o;
  o.seed = 4;
  KnownTokens known{given, keep, /*noised=*/true};
  auto out = sample_tokens(sch, predict, 3, L, o, {}, known);
  for (int64_t r = 0; r < 3; ++r) EXPECT_TRUE(torch::equal(out[r].masked_select(keep), given.masked_select(keep)));
  ASSERT_EQ(shown.size(), size_t(T));
  EXPECT_LT(shown.front(), 0.2) << "at t = T the forward process has masked nearly every token";
  EXPECT_DOUBLE_EQ(shown.back(), 1.0) << "at t = 1 nearly none";
  EXPECT_TRUE(torch::equal(out, sample_tokens(sch, predict, 3, L, o, {}, known))) << "deterministic for a seed";
}

TEST(DiffusionInpainting, OracleFillsTheGapFromTheGivenTokens) {
  MaskAndReplaceSchedule sch(K, T);
  // Each sample is given its first and last two tokens; the oracle reads the first one from x_t at every step
  // and answers with the sequence it implies, so a gap is filled exactly only if the given tokens are in place
  // from the first step on.
  auto first = torch::tensor({2, 5, 9}, torch::kLong);
  auto truth = (first.unsqueeze(1) + torch::arange(L).unsqueeze(0)).remainder(K);
  auto keep = torch::zeros({L}, torch::kBool);
  keep.narrow(0, 0, 2).fill_(true);
  keep.narrow(0, L - 2, 2).fill_(true);
  X0Predictor oracle = [&](const torch::Tensor& x_t, int64_t, bool) {
    auto seen = x_t.select(1, 0);
    EXPECT_TRUE(torch::equal(seen, first));
    return sharp_logits((seen.unsqueeze(1) + torch::arange(L).unsqueeze(0)).remainder(K));
  };
  for (int64_t steps : {0, 4}) {
    SamplingOptions o;
    o.guidance = 1.0;
    o.steps = steps;
    auto given = torch::where(keep.expand({3, L}), truth, torch::full({3, L}, K + 7, torch::kLong));  // junk is ignored
    EXPECT_TRUE(torch::equal(sample_tokens(sch, oracle, 3, L, o, {}, {given, keep.expand({3, L})}), truth))
        << "steps " << steps;
  }
}

TEST(DiffusionInpainting, RefusesKnownTokensThatDoNotFit) {
  MaskAndReplaceSchedule sch(K, T);
  X0Predictor predict = [&](const torch::Tensor& x, int64_t, bool) { return torch::zeros({x.size(0), x.size(1), K}); };
  SamplingOptions o;
  o.guidance = 1.0;
  auto keep = torch::ones({L}, torch::kBool);
  EXPECT_THROW(sample_tokens(sch, predict, 2, L, o, {}, {torch::zeros({L - 1}, torch::kLong), keep.narrow(0, 0, L - 1)}),
               std::invalid_argument);
  EXPECT_THROW(sample_tokens(sch, predict, 2, L, o, {}, {torch::zeros({3, L}, torch::kLong), keep}), std::invalid_argument);
  EXPECT_THROW(sample_tokens(sch, predict, 2, L, o, {}, {torch::full({L}, K, torch::kLong), keep}), std::invalid_argument);
  EXPECT_THROW(sample_tokens(sch, predict, 2, L, o, {}, {torch::Tensor(), keep}), std::invalid_argument);
}

DiffusionConfig tiny_config() {
  DiffusionConfig c;
  c.text.vocab_size = 10;
  c.text.width = 16;
  c.text.layers = 1;
  c.text.heads = 2;
  c.denoiser.num_codes = K;
  c.denoiser.max_tokens = L;
  c.denoiser.steps = T;
  c.denoiser.width = 16;
  c.denoiser.layers = 2;
  c.denoiser.heads = 2;
  c.denoiser.context_width = 16;
  c.min_tokens = 2;
  return c;
}

TEST(Denoiser, PaddingNeitherAttendedToNorChangesTheOutput) {
  torch::manual_seed(4);
  MotionDiffusion model(tiny_config());
  model->eval();
  auto x = torch::randint(0, K + 1, {1, 6}, torch::kLong);
  auto t = torch::tensor({7}, torch::kLong);
  auto text = model->condition({{4, 5, 6}});
  auto short_out = model->forward(x, t, torch::ones({1, 6}, torch::kBool), text);
  auto padded_x = torch::cat({x, torch::full({1, 3}, K, torch::kLong)}, 1);
  auto valid = torch::cat({torch::ones({1, 6}, torch::kBool), torch::zeros({1, 3}, torch::kBool)}, 1);
  auto padded_out = model->forward(padded_x, t, valid, text);
  EXPECT_EQ(padded_out.sizes(), (std::vector<int64_t>{1, 9, K}));
  EXPECT_TRUE(torch::allclose(short_out, padded_out.narrow(1, 0, 6), 1e-4, 1e-5));
  // A padded caption reads like the unpadded one; the null condition differs from both.
  auto padded_text = model->condition({{4, 5, 6}, {4}});
  auto rows = model->forward(x.expand({2, 6}), t.expand({2}), torch::ones({2, 6}, torch::kBool), padded_text);
  EXPECT_TRUE(torch::allclose(rows[0], short_out[0], 1e-4, 1e-5));
  auto one_word = model->forward(x, t, torch::ones({1, 6}, torch::kBool), model->condition({{4}}));
  EXPECT_TRUE(torch::allclose(rows[1], one_word[0], 1e-4, 1e-5));
  auto null_out = model->forward(x, t, torch::ones({1, 6}, torch::kBool), model->condition({{}}));
  EXPECT_FALSE(torch::allclose(null_out, short_out, 1e-3, 1e-3));
  auto dropped = model->forward(x, t, torch::ones({1, 6}, torch::kBool), model->condition({{4, 5, 6}}, {true}));
  EXPECT_TRUE(torch::allclose(dropped, null_out, 1e-5, 1e-6));
}

TEST(Denoiser, RejectsBadInput) {
  MotionDiffusion model(tiny_config());
  auto text = model->condition({{4}});
  EXPECT_THROW(model->forward(torch::zeros({1, L + 1}, torch::kLong), torch::tensor({1}), torch::ones({1, L + 1}, torch::kBool), text),
               std::invalid_argument);
  EXPECT_THROW(model->condition({{42}}), std::invalid_argument);
  auto bad = tiny_config();
  bad.denoiser.heads = 3;
  EXPECT_THROW(MotionDiffusion{bad}, std::invalid_argument);
  bad = tiny_config();
  bad.denoiser.context_width = 8;
  EXPECT_THROW(MotionDiffusion{bad}, std::invalid_argument);
  EXPECT_THROW(DiffusionConfig::from_json(nlohmann::json{{"denoiser", 1}}), std::exception);
}

}  // namespace
}  // namespace moddm
