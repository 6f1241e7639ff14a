#include "motion/reference_bvh.h"

#include <Eigen/Geometry>
#include <cmath>
#include <stdexcept>

#include "motion/pose_solver.h"

namespace moddm {
namespace {

using Mat3 = Eigen::Matrix3d;
using Vec3 = Eigen::Vector3d;

const double kPi = std::acos(-1.0);

// Joints whose several child bones one BVH rotation has to carry.
constexpr int kBranches[2] = {Pelvis, Spine3};

std::vector<std::vector<int>> children() {
  std::vector<std::vector<int>> c(kNumJoints);
  for (int j = 1; j < kNumJoints; ++j) c[Skeleton::parents()[j]].push_back(j);
  return c;
}

Vec3 joint(const Joints& joints, Eigen::Index t, int j) { return joints.row(t).segment<3>(3 * j).transpose(); }

// Chest frame from its own child bones (the collar line and the neck), which move rigidly together.
Mat3 chest_frame(const Joints& joints, Eigen::Index t, const Mat3& fallback) {
  const Vec3 a = joint(joints, t, LeftCollar) - joint(joints, t, RightCollar);
  const Vec3 b = joint(joints, t, Neck) - joint(joints, t, Spine3);
  const auto rest = Skeleton::reference_rest_positions();
  const Vec3 ra = rest[LeftCollar] - rest[RightCollar], rb = rest[Neck] - rest[Spine3];
  auto frame = [](const Vec3& x, const Vec3& y, Mat3& out) {
    const Vec3 e1 = x.normalized(), e2 = (y - y.dot(e1) * e1);
    if (e2.norm() < 1e-9) return false;
    out.col(0) = e1;
    out.col(1) = e2.normalized();
    out.col(2) = e1.cross(out.col(1));
    return true;
  };
  Mat3 f, rf;
  if (!frame(a, b, f) || !frame(ra, rb, rf)) return fallback;
  return f * rf.transpose();
}

// Z-X-Y Euler angles (R = Rz * Rx * Ry) in radians, the equivalent triple nearest `previous`.
Vec3 zxy_angles(const Mat3& r, const Vec3* previous) {
  const Vec3 e = r.eulerAngles(2, 0, 1);
  const Vec3 other(e[0] + kPi, kPi - e[1], e[2] + kPi);
  if (!previous) return e;
  auto distance = [&](const Vec3& v) {
    double d = 0;
    for (int i = 0; i < 3; ++i) d += std::abs(std::remainder(v[i] - (*previous)[i], 2 * kPi));
    return d;
  };
  return distance(e) <= distance(other) ? e : other;
}

}  // namespace

BvhClip reference_bvh_clip(const Joints& joints, double fps) {
  if (!(fps > 0) || !std::isfinite(fps))
    throw std::invalid_argument("reference_bvh: fps must be positive (HumanML3D motion is 20 fps)");
  const PoseSequence pose = solve_pose(joints);
  const auto bones = world_rotations(pose);
  const auto kids = children();
  const auto rest = Skeleton::reference_rest_positions();
  const auto& names = Skeleton::joint_names();
  const auto& parents = Skeleton::parents();
  const int frames = pose.frames();

  // World rotation of each BVH joint: that of the bone leaving it.
  std::vector<std::array<Mat3, kNumJoints>> world(frames);
  for (int t = 0; t < frames; ++t)
    for (int j = 0; j < kNumJoints; ++j) {
      if (kids[j].empty()) world[t][j] = bones[t][j].toRotationMatrix();
      else if (kids[j].size() == 1) world[t][j] = bones[t][kids[j][0]].toRotationMatrix();
      else if (j == Pelvis) world[t][j] = bones[t][Pelvis].toRotationMatrix();
      else world[t][j] = chest_frame(joints, t, bones[t][j].toRotationMatrix());
    }

  // Depth-first order, the order a BVH file lists its joints in.
  std::vector<int> order, index(kNumJoints);
  std::vector<int> stack{Pelvis};
  while (!stack.empty()) {
    const int j = stack.back();
    stack.pop_back();
    index[j] = static_cast<int>(order.size());
    order.push_back(j);
    for (auto c = kids[j].rbegin(); c != kids[j].rend(); ++c) stack.push_back(*c);
  }

  BvhClip clip;
  clip.frames = frames;
  clip.frame_time = 1.0 / fps;
  int channel = 0;
  for (int j : order) {
    BvhJoint b;
    b.name = names[j];
    b.parent = j == Pelvis ? -1 : index[parents[j]];
    b.first_channel = channel;
    if (j == Pelvis) {
      b.channels = {BvhChannel::Xposition, BvhChannel::Yposition, BvhChannel::Zposition};
    } else {
      b.offset = rest[j] - rest[parents[j]];
    }
    b.channels.insert(b.channels.end(), {BvhChannel::Zrotation, BvhChannel::Xrotation, BvhChannel::Yrotation});
    channel += static_cast<int>(b.channels.size());
    if (kids[j].empty()) {
      b.has_end_site = true;
      b.end_site = 0.25 * (rest[j] - rest[parents[j]]);
    }
    clip.joints.push_back(b);
  }
  for (int branch : kBranches)
    for (int c : kids[branch]) {
      Vec3 mean = Vec3::Zero();
      for (int t = 0; t < frames; ++t)
        mean += world[t][branch].transpose() * (joint(joints, t, c) - joint(joints, t, branch));
      if (mean.norm() > 1e-9)
        clip.joints[index[c]].offset = mean.normalized() * Skeleton::reference_bone_lengths()[c];
    }

  clip.motion.resize(frames, channel);
  std::vector<Vec3> previous(kNumJoints);
  for (int t = 0; t < frames; ++t) {
    for (int j = 0; j < kNumJoints; ++j) {
      const Mat3 local = j == Pelvis ? world[t][j] : Mat3(world[t][parents[j]].transpose() * world[t][j]);
      const Vec3 angles = zxy_angles(local, t > 0 ? &previous[j] : nullptr);
      previous[j] = angles;
      int col = clip.joints[index[j]].first_channel;
      if (j == Pelvis) {
        clip.motion.block<1, 3>(t, col) = pose.root_translation.row(t);
        col += 3;
      }
      clip.motion.block<1, 3>(t, col) = (angles * 180.0 / kPi).transpose();
    }
  }
  clip.motion = unwrapped_motion(clip);
  return clip;
}

std::string reference_bvh(const Joints& joints, double fps) { return format_bvh(reference_bvh_clip(joints, fps)); }

void write_reference_bvh(const std::string& path, const Joints& joints, double fps) {
  write_bvh(path, reference_bvh_clip(joints, fps));
}

}  // namespace moddm
