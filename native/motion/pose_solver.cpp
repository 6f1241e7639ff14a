#include "motion/pose_solver.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

namespace moddm {
namespace {

using Mat3 = Eigen::Matrix3d;
using Vec3 = Eigen::Vector3d;
using Rest = std::array<Vec3, kNumJoints>;

constexpr double kTiny = 1e-9;
// Near a straight limb the bend normal (length sin(bend angle)) is noise, so a fallback twist axis is
// blended in with a weight that fades from kStraightBlend at 0 to nothing at kBentSine (15 degrees):
// bent limbs take their twist from the bend plane alone, straight ones keep the previous twist.
constexpr double kStraightBlend = 0.1;
constexpr double kBentSine = 0.26;

enum class Twist { ParentSwing, CollarLine, BendPlane, FootOnLeg };

// Twist source of the bone ending at each joint.
constexpr std::array<Twist, kNumJoints> kTwist{
    Twist::ParentSwing, Twist::ParentSwing, Twist::ParentSwing, Twist::CollarLine, Twist::BendPlane,
    Twist::BendPlane,   Twist::CollarLine,  Twist::BendPlane,   Twist::BendPlane,  Twist::CollarLine,
    Twist::FootOnLeg,   Twist::FootOnLeg,   Twist::ParentSwing, Twist::ParentSwing, Twist::ParentSwing,
    Twist::ParentSwing, Twist::ParentSwing, Twist::ParentSwing, Twist::BendPlane,   Twist::BendPlane,
    Twist::BendPlane,   Twist::BendPlane};

// A limb: root, middle and end joint; its two bones end at `mid` and `end`.
struct Limb {
  int root, mid, end;
  double bend_sign;  // the lower bone swings towards sign * forward when the limb bends
};
constexpr std::array<Limb, 4> kLimbs{{{LeftHip, LeftKnee, LeftAnkle, -1.0},
                                      {RightHip, RightKnee, RightAnkle, -1.0},
                                      {LeftShoulder, LeftElbow, LeftWrist, 1.0},
                                      {RightShoulder, RightElbow, RightWrist, 1.0}}};

// Limb whose bone ends at joint j (-1 if none).
int limb_of_bone(int j) {
  for (int l = 0; l < static_cast<int>(kLimbs.size()); ++l)
    if (kLimbs[l].mid == j || kLimbs[l].end == j) return l;
  return -1;
}
// Limb the foot bone ending at j hangs from.
int limb_of_foot(int j) { return j == LeftFoot ? 0 : 1; }

// Orthonormal frame (columns) with `primary` as first axis and `secondary` in the first two axes' plane.
bool frame(const Vec3& primary, const Vec3& secondary, Mat3& out) {
  const double n = primary.norm();
  if (n < kTiny) return false;
  const Vec3 a = primary / n;
  Vec3 b = secondary - secondary.dot(a) * a;
  const double bn = b.norm();
  if (bn < kTiny * std::max(1.0, secondary.norm())) return false;
  b /= bn;
  out.col(0) = a;
  out.col(1) = b;
  out.col(2) = a.cross(b);
  return true;
}

// The rotation taking rest (direction, secondary) onto actual (direction, secondary), direction exactly.
bool align(const Vec3& rest_dir, const Vec3& rest_secondary, const Vec3& dir, const Vec3& secondary, Mat3& out) {
  Mat3 rest, actual;
  if (!frame(rest_dir, rest_secondary, rest) || !frame(dir, secondary, actual)) return false;
  out = actual * rest.transpose();
  return true;
}

// The parent's rotation followed by the smallest rotation taking the rotated rest bone onto `dir`.
Mat3 swing_from(const Mat3& parent, const Vec3& rest_dir, const Vec3& dir) {
  if (dir.norm() < kTiny) return parent;
  return Eigen::Quaterniond::FromTwoVectors(parent * rest_dir, dir).toRotationMatrix() * parent;
}

// Unit normal of the plane of a and b (zero when they are parallel) and the sine of their angle.
Vec3 bend_axis(const Vec3& a, const Vec3& b) {
  const Vec3 n = a.cross(b);
  return n.norm() < kTiny * a.norm() * b.norm() ? Vec3::Zero() : Vec3(n.normalized());
}
double unit_sine(const Vec3& a, const Vec3& b) {
  const double d = a.norm() * b.norm();
  return d < kTiny ? 0.0 : a.cross(b).norm() / d;
}

// Twist axis for a bone along `dir`: `axis` (whose length says how well it is defined) with `fallback`
// blended in as `axis` loses its part across the bone, so the twist moves smoothly onto the fallback.
Vec3 steady(const Vec3& dir, const Vec3& axis, const Vec3& fallback) {
  const Vec3 d = dir.normalized();
  const Vec3 across = axis - axis.dot(d) * d;
  Vec3 backup = fallback - fallback.dot(d) * d;
  if (backup.norm() > kTiny) backup.normalize();
  const double straight = std::max(0.0, 1.0 - across.norm() / kBentSine);
  return across + kStraightBlend * straight * straight * backup;
}

struct RestFrame {
  Rest bone;                           // rest bone vectors, index = child joint
  Vec3 hip_line, spine, collar_line;   // rest counterparts of the twist references
  std::array<Vec3, 4> limb_normal;     // rest bend axis of each limb
};

RestFrame rest_frame(const Rest& rest) {
  RestFrame r;
  const auto& parents = Skeleton::parents();
  r.bone[0].setZero();
  for (int j = 1; j < kNumJoints; ++j) {
    r.bone[j] = rest[j] - rest[parents[j]];
    if (!r.bone[j].allFinite() || r.bone[j].norm() < 1e-6)
      throw std::invalid_argument("rest pose: bone " + Skeleton::joint_names()[parents[j]] + " -> " +
                                  Skeleton::joint_names()[j] +
                                  " has zero length or a non-finite value; give every joint its own position");
  }
  r.hip_line = rest[LeftHip] - rest[RightHip];
  r.spine = rest[Spine1] - rest[Pelvis];
  r.collar_line = rest[LeftCollar] - rest[RightCollar];
  Mat3 f;
  if (!frame(r.hip_line, r.spine, f))
    throw std::invalid_argument("rest pose: the hip line is parallel to the spine; give a rest pose facing +Z, Y up");
  const Vec3 forward = r.hip_line.cross(r.spine).normalized();
  for (size_t l = 0; l < kLimbs.size(); ++l) {
    const Vec3 upper = r.bone[kLimbs[l].mid].normalized(), lower = r.bone[kLimbs[l].end].normalized();
    Vec3 n = upper.cross(lower);
    // A straight rest limb (the usual case) bends about the axis the data's limbs bend about.
    if (n.norm() < 0.1) n = upper.cross(kLimbs[l].bend_sign * forward);
    if (n.norm() < kTiny)
      throw std::invalid_argument("rest pose: limb " + Skeleton::joint_names()[kLimbs[l].root] +
                                  " points along the facing direction; give a rest pose with limbs down or sideways");
    r.limb_normal[l] = n.normalized();
  }
  return r;
}

void check_joints(const Joints& joints) {
  if (joints.cols() != 3 * kNumJoints)
    throw std::invalid_argument("solve_pose: joints have " + std::to_string(joints.cols()) +
                                " columns; expected 66 (22 joints x 3, frames x 66)");
  if (joints.rows() == 0) throw std::invalid_argument("solve_pose: joints have no frames");
  for (Eigen::Index t = 0; t < joints.rows(); ++t)
    for (int c = 0; c < joints.cols(); ++c)
      if (!std::isfinite(joints(t, c)))
        throw std::invalid_argument("solve_pose: frame " + std::to_string(t) + ", joint " +
                                    Skeleton::joint_names()[c / 3] + " is not finite; clean the joints first");
}

}  // namespace

PoseSequence solve_pose(const Joints& joints) { return solve_pose(joints, Skeleton::reference_rest_positions()); }

PoseSequence solve_pose(const Joints& joints, const Rest& rest_positions) {
  check_joints(joints);
  const RestFrame rest = rest_frame(rest_positions);
  const auto& parents = Skeleton::parents();
  const int frames = static_cast<int>(joints.rows());

  PoseSequence pose;
  pose.root_translation.resize(frames, 3);
  pose.local_rotations.resize(frames);
  std::array<Mat3, kNumJoints> world, previous;

  for (int t = 0; t < frames; ++t) {
    std::array<Vec3, kNumJoints> p;
    for (int j = 0; j < kNumJoints; ++j) p[j] = joints.row(t).segment<3>(3 * j).transpose();
    pose.root_translation.row(t) = p[Pelvis].transpose();

    Mat3 root;
    if (!align(rest.hip_line, rest.spine, p[LeftHip] - p[RightHip], p[Spine1] - p[Pelvis], root))
      root = t > 0 ? previous[Pelvis] : Mat3::Identity();
    world[Pelvis] = root;

    // Bones aim from the reconstructed parent at the actual joint, so a bone length that differs from the
    // rest's moves its joint along the bone only instead of turning every joint below it.
    std::array<Vec3, kNumJoints> fk;
    fk[Pelvis] = p[Pelvis];
    for (int j = 1; j < kNumJoints; ++j) {
      const Mat3& parent = world[parents[j]];
      const Vec3 dir = p[j] - fk[parents[j]];
      const Vec3& rest_dir = rest.bone[j];
      Mat3 w = swing_from(parent, rest_dir, dir);
      switch (kTwist[j]) {
        case Twist::ParentSwing:
          break;
        case Twist::CollarLine: {
          Mat3 a;
          if (align(rest_dir, rest.collar_line, dir, p[LeftCollar] - p[RightCollar], a)) w = a;
          break;
        }
        case Twist::BendPlane: {
          const int l = limb_of_bone(j);
          const Limb& limb = kLimbs[l];
          const Vec3 upper = p[limb.mid] - p[limb.root], lower = p[limb.end] - p[limb.mid];
          Vec3 fallback = (t > 0 ? previous[j] : w) * rest.limb_normal[l];
          // A straight leg turns with its foot: the knee bends across the foot's plane.
          if (l < 2) {
            const int foot = l == 0 ? LeftFoot : RightFoot;
            const Vec3 foot_dir = p[foot] - p[limb.end];
            Mat3 foot_frame;
            if (align(rest.bone[limb.end], rest.bone[foot], lower, foot_dir, foot_frame))
              fallback = steady(dir, foot_frame * rest.limb_normal[l] * unit_sine(lower, foot_dir), fallback);
          }
          Mat3 a;
          if (align(rest_dir, rest.limb_normal[l], dir, steady(dir, unit_sine(upper, lower) * bend_axis(upper, lower), fallback), a))
            w = a;
          break;
        }
        case Twist::FootOnLeg: {
          // The foot keeps the leg's bend axis; pointing along it (never in practice) it keeps its last twist.
          const int l = limb_of_foot(j);
          const Vec3 fallback = (t > 0 ? previous[j] : w) * rest.limb_normal[l];
          Mat3 a;
          if (align(rest_dir, rest.limb_normal[l], dir, steady(dir, parent * rest.limb_normal[l], fallback), a)) w = a;
          break;
        }
      }
      world[j] = w;
      fk[j] = fk[parents[j]] + w * rest_dir;
    }

    auto& local = pose.local_rotations[t];
    for (int j = 0; j < kNumJoints; ++j) {
      const Mat3 m = j == 0 ? world[0] : Mat3(world[parents[j]].transpose() * world[j]);
      Eigen::Quaterniond q(m);
      q.normalize();
      if (t > 0 && q.dot(pose.local_rotations[t - 1][j]) < 0) q.coeffs() = -q.coeffs();
      local[j] = q;
    }
    previous = world;
  }
  return pose;
}

std::vector<std::array<Eigen::Quaterniond, kNumJoints>> world_rotations(const PoseSequence& pose) {
  const auto& parents = Skeleton::parents();
  std::vector<std::array<Eigen::Quaterniond, kNumJoints>> world(pose.local_rotations.size());
  for (size_t t = 0; t < world.size(); ++t) {
    world[t][0] = pose.local_rotations[t][0].normalized();
    for (int j = 1; j < kNumJoints; ++j)
      world[t][j] = (world[t][parents[j]] * pose.local_rotations[t][j]).normalized();
  }
  return world;
}

Joints forward_kinematics(const PoseSequence& pose, const Rest& rest) {
  const int frames = pose.frames();
  if (pose.root_translation.rows() != frames || pose.root_translation.cols() != 3)
    throw std::invalid_argument("forward_kinematics: root_translation is " +
                                std::to_string(pose.root_translation.rows()) + " x " +
                                std::to_string(pose.root_translation.cols()) + "; expected " +
                                std::to_string(frames) + " x 3 (one pelvis position per frame)");
  const auto& parents = Skeleton::parents();
  const auto world = world_rotations(pose);
  Joints joints(frames, 3 * kNumJoints);
  for (int t = 0; t < frames; ++t) {
    joints.row(t).segment<3>(0) = pose.root_translation.row(t);
    for (int j = 1; j < kNumJoints; ++j) {
      const int p = parents[j];
      const Vec3 pos = joints.row(t).segment<3>(3 * p).transpose() + world[t][j] * (rest[j] - rest[p]);
      joints.row(t).segment<3>(3 * j) = pos.transpose();
    }
  }
  return joints;
}

}  // namespace moddm
