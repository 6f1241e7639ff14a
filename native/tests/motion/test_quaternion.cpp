#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "motion/quaternion.h"

namespace moddm::quat {
namespace {

Quat random_unit(std::mt19937& rng) {
  std::normal_distribution<double> n;
  Quat q(n(rng), n(rng), n(rng), n(rng));
  return q.normalized();
}

TEST(Quaternion, MultiplyComposesRotations) {
  std::mt19937 rng(3);
  for (int i = 0; i < 50; ++i) {
    const Quat a = random_unit(rng), b = random_unit(rng);
    const Eigen::Vector3d v(0.3, -1.2, 2.0);
    EXPECT_LE((rotate(multiply(a, b), v) - rotate(a, rotate(b, v))).norm(), 1e-12);
    EXPECT_LE((to_matrix(multiply(a, b)) - to_matrix(a) * to_matrix(b)).norm(), 1e-12);
    EXPECT_LE((multiply(a, inverse(a)) - identity()).norm(), 1e-12);
  }
}

TEST(Quaternion, KnownRotations) {
  // 90 degrees about +y takes +z to +x.
  const Quat q = about_y(M_PI / 2);
  EXPECT_LE((rotate(q, Eigen::Vector3d::UnitZ()) - Eigen::Vector3d::UnitX()).norm(), 1e-12);
  EXPECT_NEAR(q[0], std::cos(M_PI / 4), 1e-15);
  EXPECT_NEAR(q[2], std::sin(M_PI / 4), 1e-15);
  // Hamilton: i * j = k.
  EXPECT_EQ(multiply(Quat(0, 1, 0, 0), Quat(0, 0, 1, 0)), Quat(0, 0, 0, 1));
}

TEST(Quaternion, MatrixRoundTrip) {
  std::mt19937 rng(5);
  for (int i = 0; i < 50; ++i) {
    Quat q = random_unit(rng);
    if (q[0] < 0) q = -q;
    const Eigen::Matrix3d m = to_matrix(q);
    EXPECT_LE((m * m.transpose() - Eigen::Matrix3d::Identity()).norm(), 1e-12);
    EXPECT_NEAR(m.determinant(), 1.0, 1e-12);
    EXPECT_LE((from_matrix(m) - q).norm(), 1e-12);
  }
  // A half turn (w = 0) comes back too.
  const Quat half(0, 0, 0, 1);
  EXPECT_LE((from_matrix(to_matrix(half)) - half).norm(), 1e-12);
}

TEST(Quaternion, Cont6dLayoutAndRoundTrip) {
  std::mt19937 rng(7);
  const Quat q = random_unit(rng);
  const Eigen::Matrix3d m = to_matrix(q);
  const Vec6 d = to_cont6d(q);
  EXPECT_DOUBLE_EQ(d[0], m(0, 0));
  EXPECT_DOUBLE_EQ(d[1], m(1, 0));
  EXPECT_DOUBLE_EQ(d[2], m(2, 0));
  EXPECT_DOUBLE_EQ(d[3], m(0, 1));
  EXPECT_DOUBLE_EQ(d[4], m(1, 1));
  EXPECT_DOUBLE_EQ(d[5], m(2, 1));
  EXPECT_LE((cont6d_to_matrix(d) - m).norm(), 1e-12);
  const Quat back = from_cont6d(d);
  EXPECT_LE(std::min((back - q).norm(), (back + q).norm()), 1e-12);
  // Unnormalised, non-orthogonal columns still give the Gram-Schmidt rotation.
  Vec6 loose = 2.5 * d;
  loose.tail<3>() += 0.3 * d.head<3>();
  EXPECT_LE((cont6d_to_matrix(loose) - m).norm(), 1e-12);
  EXPECT_THROW(cont6d_to_matrix(Vec6::Zero()), std::invalid_argument);
  Vec6 parallel;
  parallel << 1, 0, 0, 2, 0, 0;
  EXPECT_THROW(cont6d_to_matrix(parallel), std::invalid_argument);
}

TEST(Quaternion, BetweenIsTheShortestArc) {
  std::mt19937 rng(11);
  std::normal_distribution<double> n;
  for (int i = 0; i < 50; ++i) {
    const Eigen::Vector3d a(n(rng), n(rng), n(rng)), b(n(rng), n(rng), n(rng));
    const Quat q = between(a, b);
    EXPECT_NEAR(q.norm(), 1.0, 1e-12);
    EXPECT_LE((rotate(q, a.normalized()) - b.normalized()).norm(), 1e-12);
    // Shortest arc: the axis is perpendicular to both vectors.
    EXPECT_NEAR(q.tail<3>().dot(a), 0.0, 1e-12);
    EXPECT_NEAR(q.tail<3>().dot(b), 0.0, 1e-12);
  }
  EXPECT_EQ(between(Eigen::Vector3d(0, 2, 0), Eigen::Vector3d(0, 5, 0)), identity());
  EXPECT_EQ(between(Eigen::Vector3d::Zero(), Eigen::Vector3d(0, 5, 0)), identity());
  // Opposite directions: a half turn that still maps one onto the other.
  for (const Eigen::Vector3d a : {Eigen::Vector3d(1, 0, 0), Eigen::Vector3d(0, -1, 0), Eigen::Vector3d(0.2, 0.3, -0.9)}) {
    const Quat q = between(a, -3.0 * a);
    EXPECT_NEAR(q[0], 0.0, 1e-12);
    EXPECT_LE((rotate(q, a) + a).norm(), 1e-12);
  }
}

}  // namespace
}  // namespace moddm::quat
