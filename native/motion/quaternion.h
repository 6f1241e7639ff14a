// Quaternion helpers in HumanML3D's convention: (w, x, y, z), Hamilton product, unit quaternions
// for rotations. Double precision; the feature codec builds on these.
#pragma once
#include <Eigen/Core>
#include <Eigen/Geometry>

namespace moddm::quat {

using Quat = Eigen::Vector4d;  // (w, x, y, z)
using Vec6 = Eigen::Matrix<double, 6, 1>;

inline Quat identity() { return Quat(1, 0, 0, 0); }

// Hamilton product a * b (apply b first, then a).
Quat multiply(const Quat& a, const Quat& b);
// Conjugate, which is the inverse of a unit quaternion.
Quat inverse(const Quat& q);
// Unit quaternion q rotating v: v + 2 (w (u x v) + u x (u x v)), u = (x, y, z).
Eigen::Vector3d rotate(const Quat& q, const Eigen::Vector3d& v);
// The shortest-arc rotation taking the direction of `from` onto the direction of `to`
// (neither needs unit length). Opposite directions get a half turn about an axis perpendicular to
// `from`; a zero vector gives the identity.
Quat between(const Eigen::Vector3d& from, const Eigen::Vector3d& to);
// Rotation about +y by `angle` radians.
Quat about_y(double angle);

Eigen::Matrix3d to_matrix(const Quat& q);
// Unit quaternion of a rotation matrix, with w >= 0.
Quat from_matrix(const Eigen::Matrix3d& m);

// Continuous 6D representation: the first two columns of the rotation matrix,
// [R00, R10, R20, R01, R11, R21] (HumanML3D's quaternion_to_cont6d).
Vec6 to_cont6d(const Quat& q);
// Back to a rotation matrix by Gram-Schmidt on the two columns (any non-degenerate 6D vector).
Eigen::Matrix3d cont6d_to_matrix(const Vec6& d);
Quat from_cont6d(const Vec6& d);

}  // namespace moddm::quat
