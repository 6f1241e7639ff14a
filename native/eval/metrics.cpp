#include "eval/metrics.h"

#include <Eigen/Eigenvalues>
#include <cmath>
#include <numeric>
#include <stdexcept>
#include <string>

namespace moddm::metrics {
namespace {

void check_finite(const Embeddings& x, const char* what) {
  if (!x.allFinite()) throw std::invalid_argument(std::string(what) + " holds NaN or Inf values");
}

void check_paired(const Embeddings& text, const Embeddings& motion) {
  if (text.rows() != motion.rows() || text.cols() != motion.cols())
    throw std::invalid_argument("text and motion embeddings must pair up: got " + std::to_string(text.rows()) +
                                "x" + std::to_string(text.cols()) + " and " + std::to_string(motion.rows()) +
                                "x" + std::to_string(motion.cols()));
  if (text.rows() == 0) throw std::invalid_argument("no samples to evaluate");
  check_finite(text, "text embeddings");
  check_finite(motion, "motion embeddings");
}

}  // namespace

Gaussian fit_gaussian(const Embeddings& x) {
  if (x.rows() < 2)
    throw std::invalid_argument("a Gaussian fit needs at least 2 samples, got " + std::to_string(x.rows()));
  check_finite(x, "embeddings");
  Gaussian g;
  g.mean = x.colwise().mean().transpose();
  Eigen::MatrixXd centred = x.rowwise() - g.mean.transpose();
  g.covariance = centred.transpose() * centred / static_cast<double>(x.rows() - 1);
  return g;
}

Eigen::MatrixXd psd_sqrt(const Eigen::MatrixXd& s) {
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(0.5 * (s + s.transpose()));
  if (eig.info() != Eigen::Success) throw std::runtime_error("eigen-decomposition failed in the matrix square root");
  Eigen::VectorXd root = eig.eigenvalues().cwiseMax(0.0).cwiseSqrt();
  return eig.eigenvectors() * root.asDiagonal() * eig.eigenvectors().transpose();
}

double frechet_distance(const Gaussian& a, const Gaussian& b) {
  if (a.mean.size() != b.mean.size())
    throw std::invalid_argument("Fréchet distance between Gaussians of different dimension (" +
                                std::to_string(a.mean.size()) + " vs " + std::to_string(b.mean.size()) + ")");
  // tr((S1 S2)^1/2) = tr((S1^1/2 S2 S1^1/2)^1/2); the latter is symmetric, so a symmetric solver applies.
  Eigen::MatrixXd root_a = psd_sqrt(a.covariance);
  Eigen::MatrixXd product = root_a * b.covariance * root_a;
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(0.5 * (product + product.transpose()), Eigen::EigenvaluesOnly);
  if (eig.info() != Eigen::Success) throw std::runtime_error("eigen-decomposition failed in the Fréchet distance");
  double trace_root = eig.eigenvalues().cwiseMax(0.0).cwiseSqrt().sum();
  double d = (a.mean - b.mean).squaredNorm() + a.covariance.trace() + b.covariance.trace() - 2.0 * trace_root;
  return std::max(d, 0.0);
}

double fid(const Embeddings& a, const Embeddings& b) { return frechet_distance(fit_gaussian(a), fit_gaussian(b)); }

Eigen::MatrixXd euclidean_distances(const Embeddings& a, const Embeddings& b) {
  // |a|^2 + |b|^2 - 2ab, clamped: round-off can push a zero distance slightly negative.
  Eigen::VectorXd na = a.rowwise().squaredNorm(), nb = b.rowwise().squaredNorm();
  Eigen::MatrixXd d2 = (-2.0 * a * b.transpose()).colwise() + na;
  d2.rowwise() += nb.transpose();
  return d2.cwiseMax(0.0).cwiseSqrt();
}

std::vector<double> r_precision_in_order(const Embeddings& text, const Embeddings& motion, int pool, int top_k) {
  check_paired(text, motion);
  if (pool < 2 || top_k < 1 || top_k > pool)
    throw std::invalid_argument("R-precision needs a pool of at least 2 and 1 <= top_k <= pool");
  int64_t pools = text.rows() / pool;
  if (pools == 0)
    throw std::invalid_argument("R-precision needs at least one full pool of " + std::to_string(pool) +
                                " samples, got " + std::to_string(text.rows()) + "; evaluate more texts");
  std::vector<double> hits(top_k, 0.0);
  for (int64_t p = 0; p < pools; ++p) {
    Eigen::MatrixXd d = euclidean_distances(text.middleRows(p * pool, pool), motion.middleRows(p * pool, pool));
    for (int i = 0; i < pool; ++i) {
      int rank = 0;  // motions at least as near as the text's own
      for (int j = 0; j < pool; ++j)
        if (j != i && d(i, j) <= d(i, i)) ++rank;
      for (int k = rank; k < top_k; ++k) hits[k] += 1.0;
    }
  }
  for (double& h : hits) h /= static_cast<double>(pools * pool);
  return hits;
}

std::vector<double> r_precision(const Embeddings& text, const Embeddings& motion, int pool, int top_k,
                                std::mt19937_64& rng) {
  check_paired(text, motion);
  std::vector<int64_t> order = sample_without_replacement(text.rows(), text.rows(), rng);
  Embeddings t(text.rows(), text.cols()), m(motion.rows(), motion.cols());
  for (size_t i = 0; i < order.size(); ++i) {
    t.row(i) = text.row(order[i]);
    m.row(i) = motion.row(order[i]);
  }
  return r_precision_in_order(t, m, pool, top_k);
}

double matching_distance(const Embeddings& text, const Embeddings& motion) {
  check_paired(text, motion);
  return (text - motion).rowwise().norm().mean();
}

double diversity(const Embeddings& motion, int pairs, std::mt19937_64& rng) {
  if (motion.rows() < 2) throw std::invalid_argument("diversity needs at least 2 motions");
  if (pairs < 1) throw std::invalid_argument("diversity needs at least one pair");
  check_finite(motion, "motion embeddings");
  int64_t n = std::min<int64_t>(pairs, motion.rows());
  std::vector<int64_t> first = sample_without_replacement(motion.rows(), n, rng);
  std::vector<int64_t> second = sample_without_replacement(motion.rows(), n, rng);
  double sum = 0.0;
  for (int64_t i = 0; i < n; ++i) sum += (motion.row(first[i]) - motion.row(second[i])).norm();
  return sum / static_cast<double>(n);
}

double multimodality(const std::vector<Embeddings>& groups, int pairs, std::mt19937_64& rng) {
  if (groups.empty()) throw std::invalid_argument("multimodality needs at least one text's generations");
  double sum = 0.0;
  int64_t count = 0;
  for (const Embeddings& g : groups) {
    if (g.rows() < pairs)
      throw std::invalid_argument("multimodality needs at least " + std::to_string(pairs) +
                                  " generations per text, got " + std::to_string(g.rows()));
    check_finite(g, "motion embeddings");
    std::vector<int64_t> first = sample_without_replacement(g.rows(), pairs, rng);
    std::vector<int64_t> second = sample_without_replacement(g.rows(), pairs, rng);
    for (int i = 0; i < pairs; ++i) sum += (g.row(first[i]) - g.row(second[i])).norm();
    count += pairs;
  }
  return sum / static_cast<double>(count);
}

double accuracy(const std::vector<int>& predicted, const std::vector<int>& labels) {
  if (predicted.size() != labels.size() || predicted.empty())
    throw std::invalid_argument("accuracy needs as many predictions as labels, and at least one");
  size_t right = 0;
  for (size_t i = 0; i < labels.size(); ++i) right += predicted[i] == labels[i];
  return static_cast<double>(right) / static_cast<double>(labels.size());
}

Interval summarize(const std::vector<double>& values) {
  if (values.empty()) throw std::invalid_argument("no repeated values to summarize");
  double n = static_cast<double>(values.size());
  double mean = std::accumulate(values.begin(), values.end(), 0.0) / n;
  double var = 0.0;
  for (double v : values) var += (v - mean) * (v - mean);
  return {mean, 1.96 * std::sqrt(var / n) / std::sqrt(n)};
}

std::vector<int64_t> sample_without_replacement(int64_t n, int64_t count, std::mt19937_64& rng) {
  if (count > n || count < 0)
    throw std::invalid_argument("cannot draw " + std::to_string(count) + " of " + std::to_string(n) + " samples");
  std::vector<int64_t> idx(n);
  std::iota(idx.begin(), idx.end(), 0);
  for (int64_t i = 0; i < count; ++i) {
    std::uniform_int_distribution<int64_t> pick(i, n - 1);
    std::swap(idx[i], idx[pick(rng)]);
  }
  idx.resize(count);
  return idx;
}

}  // namespace moddm::metrics
