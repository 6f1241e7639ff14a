// The text-to-motion metric suite of Guo et al. (REFERENCE.md section 5) as pure functions over embeddings:
// one row per sample. Distances are Euclidean, as in the field's evaluation code.
#pragma once
#include <Eigen/Core>

#include <cstdint>
#include <random>
#include <vector>

namespace moddm::metrics {

using Embeddings = Eigen::MatrixXd;  // (samples, dim)

struct Gaussian {
  Eigen::VectorXd mean;
  Eigen::MatrixXd covariance;  // unbiased (n - 1), as numpy.cov
};

// Mean and covariance of the rows; needs at least 2 rows.
Gaussian fit_gaussian(const Embeddings& x);

// Fréchet distance |mu1 - mu2|^2 + tr(S1 + S2 - 2 (S1^1/2 S2 S1^1/2)^1/2), in double through symmetric
// eigen-decompositions (negative eigenvalues from round-off are clamped to zero).
double frechet_distance(const Gaussian& a, const Gaussian& b);
// FID between two embedding sets.
double fid(const Embeddings& a, const Embeddings& b);

// Symmetric positive semi-definite square root.
Eigen::MatrixXd psd_sqrt(const Eigen::MatrixXd& s);

// Pairwise distances: (a.rows, b.rows).
Eigen::MatrixXd euclidean_distances(const Embeddings& a, const Embeddings& b);

// R-precision: samples are shuffled (by `rng`) into pools of `pool` (text_i, motion_i) pairs; a leftover
// incomplete pool is dropped, as the field's data loaders do. Within each pool each text ranks the pool's
// motions by distance; hits[k] is the fraction of texts whose own motion is among the k+1 nearest.
// Ties count against the text (its motion must be strictly nearer than the ones ranked above it).
std::vector<double> r_precision(const Embeddings& text, const Embeddings& motion, int pool, int top_k,
                                std::mt19937_64& rng);
// The same ranking for a fixed order of samples (no shuffle): used by r_precision and its tests.
std::vector<double> r_precision_in_order(const Embeddings& text, const Embeddings& motion, int pool, int top_k);

// MM-Dist: mean distance between each text and its own motion.
double matching_distance(const Embeddings& text, const Embeddings& motion);

// Diversity: mean distance between two independent draws of `pairs` samples without replacement
// (numpy.random.choice(n, pairs, replace=False) twice). When fewer samples than pairs exist, every sample is
// drawn once per side (pairs = n).
double diversity(const Embeddings& motion, int pairs, std::mt19937_64& rng);

// MultiModality: groups[i] holds the embeddings of several generations for text i; per text two independent
// draws of `pairs` generations without replacement are paired, and the distances averaged over all pairs.
double multimodality(const std::vector<Embeddings>& groups, int pairs, std::mt19937_64& rng);

// Fraction of predictions equal to the labels.
double accuracy(const std::vector<int>& predicted, const std::vector<int>& labels);

// A metric repeated R times: mean and the 95 % half-width 1.96 sigma / sqrt(R) (sigma: population std,
// numpy.std as the field's get_metric_statistics).
struct Interval {
  double mean = 0.0;
  double half_width = 0.0;
};
Interval summarize(const std::vector<double>& values);

// `count` distinct indices out of [0, n), in random order (a partial Fisher-Yates shuffle).
std::vector<int64_t> sample_without_replacement(int64_t n, int64_t count, std::mt19937_64& rng);

}  // namespace moddm::metrics
