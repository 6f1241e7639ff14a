#include <gtest/gtest.h>

#include <Eigen/LU>

#include <cmath>
#include <random>

#include "eval/metrics.h"

namespace moddm::metrics {
namespace {

Embeddings gaussian_samples(int64_t n, const Eigen::VectorXd& mean, const Eigen::VectorXd& sd, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> normal;
  Embeddings x(n, mean.size());
  for (int64_t i = 0; i < n; ++i)
    for (int64_t d = 0; d < mean.size(); ++d) x(i, d) = mean(d) + sd(d) * normal(rng);
  return x;
}

TEST(Fid, IdenticalSetsAreZero) {
  Embeddings x = gaussian_samples(200, Eigen::VectorXd::Zero(8), Eigen::VectorXd::Ones(8), 1);
  EXPECT_NEAR(fid(x, x), 0.0, 1e-8);
}

TEST(Fid, ShiftedGaussiansWithSameCovarianceGiveSquaredMeanDistance) {
  Eigen::MatrixXd cov(3, 3);
  cov << 2.0, 0.3, 0.1, 0.3, 1.0, -0.2, 0.1, -0.2, 0.5;
  Gaussian a{Eigen::Vector3d(0, 0, 0), cov}, b{Eigen::Vector3d(1, -2, 0.5), cov};
  EXPECT_NEAR(frechet_distance(a, b), 1 + 4 + 0.25, 1e-9);
  // The same from samples: a shifted copy of one set has exactly the same sample covariance.
  Embeddings x = gaussian_samples(300, Eigen::VectorXd::Zero(4), Eigen::VectorXd::Constant(4, 0.7), 2);
  Eigen::RowVectorXd shift(4);
  shift << 3, 0, -1, 2;
  Embeddings y = x.rowwise() + shift;
  EXPECT_NEAR(fid(x, y), shift.squaredNorm(), 1e-8);
}

TEST(Fid, DiagonalCovariancesMatchClosedForm) {
  // mu equal; S1 = diag(a), S2 = diag(b): FID = sum (sqrt(a) - sqrt(b))^2.
  Eigen::Vector3d va(4, 1, 9), vb(1, 1, 0.25);
  Gaussian a{Eigen::Vector3d(1, 1, 1), va.asDiagonal()}, b{Eigen::Vector3d(1, 1, 1), vb.asDiagonal()};
  double expected = std::pow(2 - 1, 2) + 0 + std::pow(3 - 0.5, 2);
  EXPECT_NEAR(frechet_distance(a, b), expected, 1e-9);
  EXPECT_NEAR(frechet_distance(b, a), expected, 1e-9);
  // And with a mean shift added on top.
  b.mean = Eigen::Vector3d(1, 3, 1);
  EXPECT_NEAR(frechet_distance(a, b), expected + 4, 1e-9);
}

TEST(Fid, NonCommutingCovariancesMatchTwoByTwoFormula) {
  // For 2x2 SPD matrices tr(sqrt(M)) = sqrt(tr M + 2 sqrt(det M)), with M = S1 S2.
  Eigen::Matrix2d s1, s2;
  s1 << 2, 0.5, 0.5, 1;
  s2 << 1, -0.3, -0.3, 3;
  Eigen::Matrix2d m = s1 * s2;
  double tr_root = std::sqrt(m.trace() + 2 * std::sqrt(m.determinant()));
  Gaussian a{Eigen::Vector2d(0, 0), s1}, b{Eigen::Vector2d(0, 0), s2};
  EXPECT_NEAR(frechet_distance(a, b), s1.trace() + s2.trace() - 2 * tr_root, 1e-9);
}

TEST(Fid, RejectsTooFewSamplesAndMismatchedDimensions) {
  EXPECT_THROW(fit_gaussian(Embeddings::Ones(1, 3)), std::invalid_argument);
  EXPECT_THROW(fid(Embeddings::Random(5, 3), Embeddings::Random(5, 4)), std::invalid_argument);
  Embeddings bad = Embeddings::Random(5, 3);
  bad(2, 1) = std::nan("");
  EXPECT_THROW(fid(bad, bad), std::invalid_argument);
}

TEST(RPrecision, PerfectMatcherIsOne) {
  Embeddings t = gaussian_samples(70, Eigen::VectorXd::Zero(6), Eigen::VectorXd::Ones(6), 3);
  std::mt19937_64 rng(4);
  auto r = r_precision(t, t, 32, 3, rng);
  ASSERT_EQ(r.size(), 3u);
  for (double v : r) EXPECT_DOUBLE_EQ(v, 1.0);
}

TEST(RPrecision, ReversedMatcherGivesHandComputedRanks) {
  // 1-D, pool of 4: text_i = i, motion_i = 3 - i. Own distances 3,1,1,3; ranks (ties counted against) 3,2,2,3.
  Embeddings t(4, 1), m(4, 1);
  for (int i = 0; i < 4; ++i) {
    t(i, 0) = i;
    m(i, 0) = 3 - i;
  }
  auto r = r_precision_in_order(t, m, 4, 3);
  EXPECT_DOUBLE_EQ(r[0], 0.0);
  EXPECT_DOUBLE_EQ(r[1], 0.0);
  EXPECT_DOUBLE_EQ(r[2], 0.5);
}

TEST(RPrecision, LeftoverPoolIsDroppedAndTooFewSamplesThrow) {
  // 5 samples, pool 4: only the first pool counts; the fifth (a miss) is ignored.
  Embeddings t(5, 1), m(5, 1);
  for (int i = 0; i < 5; ++i) t(i, 0) = m(i, 0) = 10.0 * i;
  m(4, 0) = 0.0;
  EXPECT_DOUBLE_EQ(r_precision_in_order(t, m, 4, 1)[0], 1.0);
  EXPECT_THROW(r_precision_in_order(t.topRows(3), m.topRows(3), 4, 1), std::invalid_argument);
}

TEST(MatchingDistance, IsMeanPairDistance) {
  Embeddings t(2, 2), m(2, 2);
  t << 0, 0, 1, 1;
  m << 3, 4, 1, 2;
  EXPECT_DOUBLE_EQ(matching_distance(t, m), (5.0 + 1.0) / 2);
}

// Both draws are uniform and independent per pair, so the expected value is the mean distance over all ordered
// pairs (a, b), a == b included.
double mean_ordered_pair_distance(const Embeddings& x) {
  double s = 0;
  for (int64_t a = 0; a < x.rows(); ++a)
    for (int64_t b = 0; b < x.rows(); ++b) s += (x.row(a) - x.row(b)).norm();
  return s / static_cast<double>(x.rows() * x.rows());
}

TEST(Diversity, AveragesToMeanPairDistance) {
  Embeddings x(4, 1);
  x << 0, 1, 3, 7;  // ordered-pair distance sum 2*(1+3+7+2+6+4) = 46, mean 46/16
  EXPECT_DOUBLE_EQ(mean_ordered_pair_distance(x), 46.0 / 16.0);
  std::mt19937_64 rng(5);
  double sum = 0;
  const int trials = 4000;
  for (int i = 0; i < trials; ++i) sum += diversity(x, 2, rng);
  EXPECT_NEAR(sum / trials, 46.0 / 16.0, 0.05);
  // Identical motions have no diversity.
  EXPECT_DOUBLE_EQ(diversity(Embeddings::Ones(10, 3), 300, rng), 0.0);
}

TEST(MultiModality, AveragesToMeanPairDistancePerText) {
  Embeddings g1(3, 1), g2(3, 1);
  g1 << 0, 0, 0;  // no spread
  g2 << 0, 3, 6;  // ordered pairs: 2*(3+6+3) / 9 = 24/9
  std::mt19937_64 rng(6);
  double sum = 0;
  const int trials = 4000;
  for (int i = 0; i < trials; ++i) sum += multimodality({g1, g2}, 2, rng);
  EXPECT_NEAR(sum / trials, 0.5 * (0 + 24.0 / 9.0), 0.05);
  EXPECT_THROW(multimodality({g1}, 4, rng), std::invalid_argument);
}

TEST(Summary, MeanAndConfidenceHalfWidth) {
  Interval i = summarize({1, 2, 3, 4});
  EXPECT_DOUBLE_EQ(i.mean, 2.5);
  EXPECT_NEAR(i.half_width, 1.96 * std::sqrt(1.25) / 2.0, 1e-12);
  EXPECT_THROW(summarize({}), std::invalid_argument);
}

TEST(Accuracy, CountsMatches) {
  EXPECT_DOUBLE_EQ(accuracy({1, 2, 3, 0}, {1, 2, 0, 0}), 0.75);
  EXPECT_THROW(accuracy({1}, {1, 2}), std::invalid_argument);
}

TEST(Sampling, DrawsDistinctIndicesDeterministically) {
  std::mt19937_64 a(7), b(7);
  auto x = sample_without_replacement(50, 20, a), y = sample_without_replacement(50, 20, b);
  EXPECT_EQ(x, y);
  std::sort(x.begin(), x.end());
  EXPECT_EQ(std::unique(x.begin(), x.end()), x.end());
  EXPECT_THROW(sample_without_replacement(3, 4, a), std::invalid_argument);
}

}  // namespace
}  // namespace moddm::metrics
