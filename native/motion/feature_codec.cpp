#include "motion/feature_codec.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

#include "motion/quaternion.h"

namespace moddm {
namespace {

using Eigen::Vector3d;
using quat::Quat;
using FramePose = std::array<Vector3d, kNumJoints>;

Vector3d joint_at(const Joints& joints, int frame, int joint) {
  return joints.row(frame).segment<3>(3 * joint).transpose();
}

FramePose frame_pose(const Joints& joints, int frame) {
  FramePose pose;
  for (int j = 0; j < kNumJoints; ++j) pose[j] = joint_at(joints, frame, j);
  return pose;
}

void set_frame_pose(Joints& joints, int frame, const FramePose& pose) {
  for (int j = 0; j < kNumJoints; ++j) joints.row(frame).segment<3>(3 * j) = pose[j].transpose();
}

void check_finite(const double* data, Eigen::Index size, const std::string& what) {
  for (Eigen::Index i = 0; i < size; ++i)
    if (!std::isfinite(data[i]))
      throw std::invalid_argument(what + " holds a non-finite value (NaN or Inf) at flat index " +
                                  std::to_string(i) + "; clean the input first");
}

// IK of one frame: for every bone, the shortest arc from its raw-offset direction to its actual
// direction, in world space (index = child joint; the pelvis slot stays identity).
std::array<Quat, kNumJoints> bone_world_rotations(const FramePose& pose) {
  std::array<Quat, kNumJoints> world;
  world.fill(quat::identity());
  const auto& parents = Skeleton::parents();
  for (int j = 1; j < kNumJoints; ++j)
    world[j] = quat::between(Skeleton::raw_offsets()[j], pose[j] - pose[parents[j]]);
  return world;
}

// HumanML3D's facing direction: forward = y x normalize(across), not yet normalised.
Vector3d forward_of(const Vector3d& across) {
  return Vector3d::UnitY().cross(across.normalized());
}

// scipy.ndimage.gaussian_filter1d(x, sigma, axis=0, mode='nearest') with truncate 4.
std::vector<Vector3d> gaussian_smooth(const std::vector<Vector3d>& x, double sigma) {
  const int radius = static_cast<int>(4.0 * sigma + 0.5);
  std::vector<double> weights(2 * radius + 1);
  double total = 0;
  for (int k = -radius; k <= radius; ++k) total += weights[k + radius] = std::exp(-0.5 * k * k / (sigma * sigma));
  for (double& w : weights) w /= total;
  const int n = static_cast<int>(x.size());
  std::vector<Vector3d> out(n, Vector3d::Zero());
  for (int t = 0; t < n; ++t)
    for (int k = -radius; k <= radius; ++k) out[t] += weights[k + radius] * x[std::clamp(t + k, 0, n - 1)];
  return out;
}

std::string shape_text(const std::vector<int64_t>& shape) {
  std::string text = "(";
  for (size_t i = 0; i < shape.size(); ++i) text += (i ? ", " : "") + std::to_string(shape[i]);
  return text + ")";
}

}  // namespace

void validate_joints(const Joints& joints, int min_frames) {
  if (joints.cols() != 3 * kNumJoints)
    throw std::invalid_argument("joints need " + std::to_string(3 * kNumJoints) + " columns (22 joints x 3), got " +
                                std::to_string(joints.cols()));
  if (joints.rows() < min_frames)
    throw std::invalid_argument("joints need at least " + std::to_string(min_frames) + " frame(s), got " +
                                std::to_string(joints.rows()));
  check_finite(joints.data(), joints.size(), "joints");
}

void validate_features(const Features& features) {
  if (features.cols() != kFeatureDim)
    throw std::invalid_argument("features need " + std::to_string(kFeatureDim) + " columns, got " +
                                std::to_string(features.cols()));
  if (features.rows() < 1) throw std::invalid_argument("features need at least one row, got none");
  check_finite(features.data(), features.size(), "features");
}

Joints features_to_joints(const Features& f) {
  validate_features(f);
  const Eigen::Index n = f.rows();
  Joints joints(n, 3 * kNumJoints);
  double heading = 0;  // half-angle about +y (recover_root_rot_pos)
  Vector3d root = Vector3d::Zero();
  for (Eigen::Index t = 0; t < n; ++t) {
    if (t > 0) heading += f(t - 1, FeatureLayout::kRootRotVel);
    const Quat to_world = quat::inverse(Quat(std::cos(heading), 0, std::sin(heading), 0));
    if (t > 0) {
      root += quat::rotate(to_world, Vector3d(f(t - 1, FeatureLayout::kRootLinVel), 0,
                                              f(t - 1, FeatureLayout::kRootLinVel + 1)));
    }
    Vector3d root_pos(root.x(), f(t, FeatureLayout::kRootHeight), root.z());
    joints.row(t).segment<3>(0) = root_pos.transpose();
    for (int j = 1; j < kNumJoints; ++j) {
      const Vector3d ric = f.row(t).segment<3>(FeatureLayout::kRic + 3 * (j - 1)).transpose();
      Vector3d p = quat::rotate(to_world, ric);
      p.x() += root.x();
      p.z() += root.z();
      joints.row(t).segment<3>(3 * j) = p.transpose();
    }
  }
  return joints;
}

Joints retarget_to_reference(const Joints& raw) {
  validate_joints(raw, 1);
  const auto& lengths = Skeleton::reference_bone_lengths();
  const auto& offsets = Skeleton::raw_offsets();
  const auto& parents = Skeleton::parents();
  // Leg length: right hip -> knee -> ankle at frame 0 (HumanML3D's l_idx1, l_idx2 = 5, 8).
  const FramePose first = frame_pose(raw, 0);
  const double source_leg = (first[RightKnee] - first[RightHip]).norm() + (first[RightAnkle] - first[RightKnee]).norm();
  if (source_leg < 1e-6)
    throw std::invalid_argument("retarget_to_reference: the right leg has zero length in frame 0; "
                                "the joints are degenerate");
  const double scale = (lengths[RightKnee] + lengths[RightAnkle]) / source_leg;

  Joints out(raw.rows(), raw.cols());
  for (Eigen::Index t = 0; t < raw.rows(); ++t) {
    const FramePose pose = frame_pose(raw, static_cast<int>(t));
    const auto world = bone_world_rotations(pose);
    FramePose target;
    target[0] = pose[0] * scale;
    for (const auto& chain : Skeleton::kinematic_chains())  // parents come before children
      for (size_t i = 1; i < chain.size(); ++i) {
        const int j = chain[i];
        target[j] = target[parents[j]] + quat::rotate(world[j], offsets[j] * lengths[j]);
      }
    set_frame_pose(out, static_cast<int>(t), target);
  }
  return out;
}

Features joints_to_features(const Joints& input, bool retarget, double foot_contact_threshold) {
  validate_joints(input, 2);
  Joints p = retarget ? retarget_to_reference(input) : input;
  const int frames = static_cast<int>(p.rows());

  // Floor: lowest y over all joints and frames.
  double floor = p(0, 1);
  for (int t = 0; t < frames; ++t)
    for (int j = 0; j < kNumJoints; ++j) floor = std::min(floor, p(t, 3 * j + 1));
  // Frame 0's root x,z to the origin.
  const Vector3d origin(p(0, 0), floor, p(0, 2));
  for (int t = 0; t < frames; ++t)
    for (int j = 0; j < kNumJoints; ++j) p.row(t).segment<3>(3 * j) -= origin.transpose();

  // Frame 0 faces +Z; across = (R_hip - L_hip) + (R_shoulder - L_shoulder), unsmoothed.
  {
    const FramePose f0 = frame_pose(p, 0);
    const Vector3d across = (f0[RightHip] - f0[LeftHip]) + (f0[RightShoulder] - f0[LeftShoulder]);
    const Quat face = quat::between(forward_of(across).normalized(), Vector3d::UnitZ());
    for (int t = 0; t < frames; ++t) {
      FramePose pose = frame_pose(p, t);
      for (auto& v : pose) v = quat::rotate(face, v);
      set_frame_pose(p, t, pose);
    }
  }

  // Per-frame root rotation, as HumanML3D's inverse_kinematics_np(smooth_forward=True): its hip
  // term is flipped (L_hip - R_hip) relative to the frame-0 facing above, and frame 0 is identity.
  std::vector<Vector3d> forward(frames);
  for (int t = 0; t < frames; ++t) {
    const Vector3d across = (joint_at(p, t, LeftHip) - joint_at(p, t, RightHip)) +
                            (joint_at(p, t, RightShoulder) - joint_at(p, t, LeftShoulder));
    forward[t] = forward_of(across);
  }
  forward = gaussian_smooth(forward, 20.0);
  std::vector<Quat> root_rot(frames);
  for (int t = 0; t < frames; ++t) root_rot[t] = quat::between(forward[t].normalized(), Vector3d::UnitZ());
  root_rot[0] = quat::identity();

  const int rows = frames - 1;
  Features f(rows, kFeatureDim);
  const auto& chains = Skeleton::kinematic_chains();
  for (int t = 0; t < rows; ++t) {
    const FramePose pose = frame_pose(p, t);
    const FramePose next = frame_pose(p, t + 1);
    const Quat& r = root_rot[t];
    const Quat& r_next = root_rot[t + 1];

    // Rotation velocity: asin of the y part of r[t+1] r[t]^-1, no sign check (HumanML3D).
    const double dy = quat::multiply(r_next, quat::inverse(r))[2];
    f(t, FeatureLayout::kRootRotVel) = std::asin(std::clamp(dy, -1.0, 1.0));
    // Root linear velocity, rotated by the next frame's root rotation.
    const Vector3d lin = quat::rotate(r_next, next[0] - pose[0]);
    f(t, FeatureLayout::kRootLinVel) = lin.x();
    f(t, FeatureLayout::kRootLinVel + 1) = lin.z();
    f(t, FeatureLayout::kRootHeight) = pose[0].y();

    // Rotation-invariant positions: relative to the root's x,z (y absolute), in the facing frame.
    const Vector3d root_xz(pose[0].x(), 0, pose[0].z());
    for (int j = 1; j < kNumJoints; ++j)
      f.row(t).segment<3>(FeatureLayout::kRic + 3 * (j - 1)) = quat::rotate(r, pose[j] - root_xz).transpose();

    // Local rotations: every chain, the arm chains too, starts from the root rotation.
    const auto world = bone_world_rotations(pose);
    for (const auto& chain : chains) {
      Quat parent = r;
      for (size_t i = 1; i < chain.size(); ++i) {
        const int j = chain[i];
        const Quat local = quat::multiply(quat::inverse(parent), world[j]);
        f.row(t).segment<6>(FeatureLayout::kRot6d + 6 * (j - 1)) = quat::to_cont6d(local).transpose();
        parent = quat::multiply(parent, local);
      }
    }

    // Joint velocities, rotated by the current frame's root rotation.
    for (int j = 0; j < kNumJoints; ++j)
      f.row(t).segment<3>(FeatureLayout::kLocalVel + 3 * j) = quat::rotate(r, next[j] - pose[j]).transpose();

    // Foot contacts: L_ankle, L_foot, R_ankle, R_foot; velocity test only.
    const std::array<int, 4> contact_joints{LeftAnkle, LeftFoot, RightAnkle, RightFoot};
    for (int c = 0; c < 4; ++c) {
      const int j = contact_joints[c];
      f(t, FeatureLayout::kFootContact + c) = (next[j] - pose[j]).squaredNorm() < foot_contact_threshold ? 1.0 : 0.0;
    }
  }
  return f;
}

EncodedMotion encode_motion(const Joints& raw, bool retarget) {
  EncodedMotion out;
  out.features = joints_to_features(raw, retarget);
  out.joints = features_to_joints(out.features);
  return out;
}

Joints mirror_joints(const Joints& joints) {
  validate_joints(joints, 1);
  const auto& mirror = Skeleton::mirror_joints();
  Joints out(joints.rows(), joints.cols());
  for (int j = 0; j < kNumJoints; ++j) {
    out.middleCols<3>(3 * j) = joints.middleCols<3>(3 * mirror[j]);
    out.col(3 * j) *= -1.0;
  }
  return out;
}

Joints joints_from_npy(const NpyArray& array) {
  const auto& s = array.shape;
  const bool nested = s.size() == 3 && s[1] == kNumJoints && s[2] == 3;
  const bool flat = s.size() == 2 && s[1] == 3 * kNumJoints;
  if (!nested && !flat) {
    throw std::invalid_argument("joints must have shape (T, 22, 3) or (T, 66), got " + shape_text(s));
  }
  Joints joints = Eigen::Map<const Joints>(array.data.data(), s[0], 3 * kNumJoints);
  validate_joints(joints, 1);
  return joints;
}

Features features_from_npy(const NpyArray& array) {
  const auto& s = array.shape;
  if (s.size() != 2 || s[1] != kFeatureDim) {
    throw std::invalid_argument("features must have shape (N, 263), got " + shape_text(s));
  }
  Features features = Eigen::Map<const Features>(array.data.data(), s[0], kFeatureDim);
  validate_features(features);
  return features;
}

NpyArray joints_to_npy(const Joints& joints) {
  validate_joints(joints, 1);
  return NpyArray{{joints.rows(), kNumJoints, 3}, std::vector<double>(joints.data(), joints.data() + joints.size())};
}

NpyArray features_to_npy(const Features& features) {
  validate_features(features);
  return NpyArray{{features.rows(), kFeatureDim},
                  std::vector<double>(features.data(), features.data() + features.size())};
}

}  // namespace moddm
