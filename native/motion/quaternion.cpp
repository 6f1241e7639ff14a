#include "motion/quaternion.h"

#include <cmath>
#include <stdexcept>

namespace moddm::quat {

Quat multiply(const Quat& a, const Quat& b) {
  return Quat(a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
              a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
              a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
              a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0]);
}

Quat inverse(const Quat& q) { return Quat(q[0], -q[1], -q[2], -q[3]); }

Eigen::Vector3d rotate(const Quat& q, const Eigen::Vector3d& v) {
  const Eigen::Vector3d u = q.tail<3>();
  const Eigen::Vector3d uv = u.cross(v);
  return v + 2.0 * (q[0] * uv + u.cross(uv));
}

Quat between(const Eigen::Vector3d& from, const Eigen::Vector3d& to) {
  const double norms = from.norm() * to.norm();
  if (norms == 0.0) return identity();
  // HumanML3D's qbetween: (|a||b| + a.b, a x b), normalised.
  Quat q;
  q[0] = norms + from.dot(to);
  q.tail<3>() = from.cross(to);
  const double n = q.norm();
  if (n <= 1e-12 * norms) {
    // Opposite directions: any axis perpendicular to `from` gives a shortest arc.
    Eigen::Vector3d axis = from.cross(Eigen::Vector3d::UnitX());
    if (axis.squaredNorm() < 1e-12 * from.squaredNorm()) axis = from.cross(Eigen::Vector3d::UnitY());
    axis.normalize();
    return Quat(0, axis.x(), axis.y(), axis.z());
  }
  return q / n;
}

Quat about_y(double angle) { return Quat(std::cos(angle / 2), 0, std::sin(angle / 2), 0); }

Eigen::Matrix3d to_matrix(const Quat& q) {
  const double w = q[0], x = q[1], y = q[2], z = q[3];
  Eigen::Matrix3d m;
  m << 1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
       2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
       2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y);
  return m;
}

Quat from_matrix(const Eigen::Matrix3d& m) {
  Eigen::Quaterniond e(m);  // Shepperd's method, numerically stable for every angle
  e.normalize();
  Quat q(e.w(), e.x(), e.y(), e.z());
  return q[0] < 0 ? Quat(-q) : q;
}

Vec6 to_cont6d(const Quat& q) {
  const Eigen::Matrix3d m = to_matrix(q);
  Vec6 d;
  d << m.col(0), m.col(1);
  return d;
}

Eigen::Matrix3d cont6d_to_matrix(const Vec6& d) {
  const Eigen::Vector3d a = d.head<3>(), b = d.tail<3>();
  if (a.norm() < 1e-12) throw std::invalid_argument("cont6d_to_matrix: the first column is zero");
  const Eigen::Vector3d c0 = a.normalized();
  Eigen::Vector3d c1 = b - c0.dot(b) * c0;
  if (c1.norm() < 1e-12)
    throw std::invalid_argument("cont6d_to_matrix: the two columns are parallel or the second is zero");
  c1.normalize();
  Eigen::Matrix3d m;
  m.col(0) = c0;
  m.col(1) = c1;
  m.col(2) = c0.cross(c1);
  return m;
}

Quat from_cont6d(const Vec6& d) { return from_matrix(cont6d_to_matrix(d)); }

}  // namespace moddm::quat
