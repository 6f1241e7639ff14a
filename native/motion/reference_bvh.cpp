#include "motion/reference_bvh.h"

#include <Eigen/Geometry>
#include <cmath>
#include <stdexcept>

#include "motion/rig_pose.h"

namespace moddm {
namespace {

using Mat3 = Eigen::Matrix3d;
using Vec3 = Eigen::Vector3d;

const double kPi = std::acos(-1.0);

std::vector<std::vector<int>> children() {
  std::vector<std::vector<int>> c(kNumJoints);
  for (int j = 1; j < kNumJoints; ++j) c[Skeleton::parents()[j]].push_back(j);
  return c;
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

BvhClip reference_bvh_clip(const Joints& joints, double fps, const RigPoseOptions& options) {
  if (!(fps > 0) || !std::isfinite(fps))
    throw std::invalid_argument("reference_bvh: fps must be positive (HumanML3D motion is 20 fps)");
  const Rig rig = Rig::reference();
  const RigPose pose = rig.pose(joints, options);
  const auto kids = children();
  const auto rest = Skeleton::reference_rest_positions();
  const auto& names = Skeleton::joint_names();
  const auto& parents = Skeleton::parents();
  const int frames = static_cast<int>(pose.joints.rows());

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
    if (j != Pelvis) b.offset = rest[j] - rest[parents[j]];
    b.channels = {BvhChannel::Xposition, BvhChannel::Yposition, BvhChannel::Zposition,
                  BvhChannel::Zrotation, BvhChannel::Xrotation, BvhChannel::Yrotation};
    channel += static_cast<int>(b.channels.size());
    if (kids[j].empty()) {
      b.has_end_site = true;
      b.end_site = 0.25 * (rest[j] - rest[parents[j]]);
    }
    clip.joints.push_back(b);
  }

  // The reference rig's bone j is joint j, at rest aligned with the file's axes: its rotation is the joint's
  // local rotation and its location the joint's position channels less the OFFSET.
  clip.motion.resize(frames, channel);
  std::vector<Vec3> previous(kNumJoints);
  for (int t = 0; t < frames; ++t) {
    for (int j = 0; j < kNumJoints; ++j) {
      const auto q = pose.rotations[j].row(t);
      const Mat3 local = Eigen::Quaterniond(q[0], q[1], q[2], q[3]).normalized().toRotationMatrix();
      const Vec3 angles = zxy_angles(local, t > 0 ? &previous[j] : nullptr);
      previous[j] = angles;
      const int col = clip.joints[index[j]].first_channel;
      const Vec3 rest_offset = j == Pelvis ? rest[Pelvis] : Vec3(rest[j] - rest[parents[j]]);
      clip.motion.block<1, 3>(t, col) = pose.locations[j]->row(t) + rest_offset.transpose();
      clip.motion.block<1, 3>(t, col + 3) = (angles * 180.0 / kPi).transpose();
    }
  }
  clip.motion = unwrapped_motion(clip);
  return clip;
}

std::string reference_bvh(const Joints& joints, double fps, const RigPoseOptions& options) {
  return format_bvh(reference_bvh_clip(joints, fps, options));
}

void write_reference_bvh(const std::string& path, const Joints& joints, double fps, const RigPoseOptions& options) {
  write_bvh(path, reference_bvh_clip(joints, fps, options));
}

}  // namespace moddm
