#include "motion/rig_pose.h"

#include <algorithm>
#include <cmath>
#include <functional>
#include <limits>
#include <stdexcept>
#include <string>

namespace moddm {
namespace {

using Mat3 = Eigen::Matrix3d;
using Vec3 = Eigen::Vector3d;
using Quat = Eigen::Quaterniond;
using Rest = std::array<Vec3, kNumJoints>;
using Rotations = std::vector<std::array<Quat, kNumJoints>>;

constexpr double kInf = std::numeric_limits<double>::infinity();

Vec3 joint_at(const Joints& joints, Eigen::Index t, int j) { return joints.row(t).segment<3>(3 * j).transpose(); }

bool frame_of(const Vec3& x, const Vec3& y, Mat3& out) {
  if (x.norm() < 1e-9) return false;
  const Vec3 e1 = x.normalized(), e2 = y - y.dot(e1) * e1;
  if (e2.norm() < 1e-9) return false;
  out.col(0) = e1;
  out.col(1) = e2.normalized();
  out.col(2) = e1.cross(out.col(1));
  return true;
}

std::vector<int> children_of(int j) {
  std::vector<int> c;
  for (int k = 1; k < kNumJoints; ++k)
    if (Skeleton::parents()[k] == j) c.push_back(k);
  return c;
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

Vec3 apply(const Eigen::Matrix4d& m, const Vec3& p) { return m.topLeftCorner<3, 3>() * p + m.topRightCorner<3, 1>(); }

// Planted per frame and side (left: channels 0, 1; right: 2, 3).
bool planted(const FootContacts& contacts, Eigen::Index t, int side) {
  return std::max(contacts(t, 2 * side), contacts(t, 2 * side + 1)) > 0.5;
}

}  // namespace

Rotations joint_rotations(const PoseSequence& pose, const Joints& joints, const Rest& rest) {
  const auto bones = world_rotations(pose);
  const Vec3 rest_across = rest[LeftCollar] - rest[RightCollar], rest_neck = rest[Neck] - rest[Spine3];
  Mat3 rest_chest;
  const bool chest_defined = frame_of(rest_neck, rest_across, rest_chest);
  Rotations out(bones.size());
  for (size_t t = 0; t < bones.size(); ++t)
    for (int j = 0; j < kNumJoints; ++j) {
      const auto kids = children_of(j);
      if (j == Pelvis || kids.empty()) out[t][j] = bones[t][j];
      else if (kids.size() == 1) out[t][j] = bones[t][kids[0]];
      else {
        // The chest: its collars and neck sit rigidly on it in the data (SMPL's chest shape), so one frame turns
        // all three: aimed at the neck, turned about it by the collar line; where that is undefined, the neck bone.
        Mat3 chest;
        const Eigen::Index row = static_cast<Eigen::Index>(t);
        if (chest_defined && frame_of(joint_at(joints, row, Neck) - joint_at(joints, row, Spine3),
                                      joint_at(joints, row, LeftCollar) - joint_at(joints, row, RightCollar), chest))
          out[t][j] = Quat(Mat3(chest * rest_chest.transpose())).normalized();
        else
          out[t][j] = bones[t][Neck];
      }
    }
  return out;
}

Rig::Rig(RigSpec spec) : spec_(std::move(spec)) {
  const auto& names = Skeleton::joint_names();
  const auto& parents = Skeleton::parents();
  bone_of_.fill(-1);
  for (size_t k = 0; k < spec_.bones.size(); ++k) {
    const int j = spec_.bones[k].joint;
    if (j < 0 || j >= kNumJoints) throw std::invalid_argument("rig: bone " + std::to_string(k) + " plays joint " +
                                                              std::to_string(j) + "; joints are 0..21");
    if (bone_of_[j] >= 0) throw std::invalid_argument("rig: two bones play joint " + names[j]);
    bone_of_[j] = static_cast<int>(k);
  }
  for (const RigBone& b : spec_.bones)
    if (b.ancestor >= kNumJoints || (b.ancestor >= 0 && bone_of_[b.ancestor] < 0))
      throw std::invalid_argument("rig: the bone for " + names[b.joint] + " hangs from an unmapped joint");
  for (const RigFollower& f : spec_.followers)
    if (f.turns_with < 0 || f.turns_with >= kNumJoints || bone_of_[f.turns_with] < 0 || f.ancestor >= kNumJoints ||
        (f.ancestor >= 0 && bone_of_[f.ancestor] < 0))
      throw std::invalid_argument("rig: a follower bone turns with or hangs from an unmapped joint");
  if (bone_of_[Pelvis] < 0) throw std::invalid_argument("rig: no bone plays the pelvis");
  for (const RigBone& b : spec_.bones) {
    if (b.floating && (b.joint == Pelvis || b.ancestor >= 0))
      throw std::invalid_argument("rig: the bone for " + names[b.joint] +
                                  " is floating but is the pelvis or hangs from a mapped joint");
    int carrier = b.ancestor;
    if (b.floating)
      for (carrier = parents[b.joint]; bone_of_[carrier] < 0;) carrier = parents[carrier];
    carrier_.push_back(carrier);
  }
  if (spec_.bones[bone_of_[Pelvis]].connected)
    throw std::invalid_argument("the pelvis bone is connected to its parent, so it cannot move; disconnect it in Edit Mode");

  const Mat3& to_world = spec_.reference_to_world;
  std::array<Vec3, kNumJoints> heads_world;
  for (const RigBone& b : spec_.bones) heads_world[b.joint] = apply(spec_.world, b.head);
  const Rest ref = Skeleton::reference_rest_positions();
  auto mapped = [&](int j) { return bone_of_[j] >= 0; };

  // Root motion follows the legs: the rig's hip -> knee -> ankle length against the reference's.
  std::vector<double> ratios;
  for (int j = 1; j < kNumJoints; ++j)
    if (mapped(j) && mapped(parents[j]))
      ratios.push_back((heads_world[j] - heads_world[parents[j]]).norm() / (ref[j] - ref[parents[j]]).norm());
  scale_ = ratios.empty() ? 1.0 : median(ratios);
  double rig_leg = 0.0, ref_leg = 0.0;
  int legs = 0;
  for (auto leg : {std::array<int, 3>{LeftHip, LeftKnee, LeftAnkle}, std::array<int, 3>{RightHip, RightKnee, RightAnkle}}) {
    if (!mapped(leg[0]) || !mapped(leg[1]) || !mapped(leg[2])) continue;
    for (int i = 0; i < 2; ++i) {
      rig_leg += (heads_world[leg[i + 1]] - heads_world[leg[i]]).norm();
      ref_leg += (ref[leg[i + 1]] - ref[leg[i]]).norm();
    }
    ++legs;
  }
  if (legs) scale_ = rig_leg / ref_leg;
  if (std::abs(scale_ - 1.0) < 1e-4) scale_ = 1.0;

  // Rest pose in reference axes; unmapped joints follow the reference offsets. The solver gets only the rig's
  // bone directions, with the motion's (reference) bone lengths, since its custom-rest solve loses bone
  // directions when rest lengths differ.
  Rest rest;
  for (int j = 0; j < kNumJoints; ++j)
    rest[j] = mapped(j) ? Vec3(to_world.transpose() * heads_world[j])
                        : Vec3(rest[parents[j]] + (ref[j] - ref[parents[j]]) * scale_);
  solve_rest_[Pelvis] = rest[Pelvis];
  double worst_length = 0.0;
  for (int j = 1; j < kNumJoints; ++j) {
    const Vec3 direction = rest[j] - rest[parents[j]];
    if (direction.norm() < 1e-6 * std::max(1.0, scale_))
      throw std::invalid_argument("the bones for '" + names[parents[j]] + "' and '" + names[j] +
                                  "' start at the same point; check the bone mapping");
    const double length = (ref[j] - ref[parents[j]]).norm();
    solve_rest_[j] = solve_rest_[parents[j]] + direction.normalized() * length;
    worst_length = std::max(worst_length, std::abs(direction.norm() - length));
  }
  exact_ = static_cast<int>(spec_.bones.size()) == kNumJoints && worst_length < 1e-3;
  located_.resize(spec_.bones.size());
  for (size_t k = 0; k < spec_.bones.size(); ++k)
    located_[k] = spec_.bones[k].joint == Pelvis ||
                  ((exact_ || spec_.bones[k].floating) && !spec_.bones[k].connected);

  Mat3 world_rotation = spec_.world.topLeftCorner<3, 3>();
  for (int c = 0; c < 3; ++c) world_rotation.col(c).normalize();
  to_armature_ = world_rotation.transpose() * to_world;
  world_inverse_ = spec_.world.inverse();
  up_ = to_world * Vec3::UnitY();
  for (const RigBone& b : spec_.bones) conjugation_.push_back(Quat(Mat3(to_armature_.transpose() * b.frame)).normalized());
  for (const RigFollower& f : spec_.followers)
    follower_conjugation_.push_back(Quat(Mat3(to_armature_.transpose() * f.frame)).normalized());

  floor_ = kInf;
  for (const auto& foot : spec_.feet)
    for (const auto& [driver, point] : foot) {
      if (driver < 0 || driver >= kNumJoints || !mapped(driver))
        throw std::invalid_argument("rig: a foot point is carried by an unmapped joint");
      floor_ = std::min(floor_, up_.dot(apply(spec_.world, point)));
    }
  if (!std::isfinite(floor_))
    for (const Vec3& h : heads_world) floor_ = std::min(floor_, up_.dot(h));
  rest_pelvis_world_ = heads_world[Pelvis];
}

Rig Rig::reference() {
  RigSpec spec;
  const Rest rest = Skeleton::reference_rest_positions();
  for (int j = 0; j < kNumJoints; ++j) {
    RigBone b;
    b.joint = j;
    b.ancestor = Skeleton::parents()[j];
    b.head = rest[j];
    spec.bones.push_back(b);
  }
  return Rig(std::move(spec));
}

std::array<Vec3, kNumJoints> Rig::chain_heads(const std::array<Quat, kNumJoints>& carried, const Vec3& pelvis) const {
  // A rest offset (armature space) turned by joint j's pose.
  auto turn = [&](int j, const Vec3& v) -> Vec3 { return to_armature_ * (carried[j] * (to_armature_.transpose() * v)); };
  const RigBone& root = spec_.bones[bone_of_[Pelvis]];
  std::array<std::optional<Vec3>, kNumJoints> heads;
  heads[Pelvis] = pelvis;
  std::function<Vec3(int)> head = [&](int j) -> Vec3 {
    if (!heads[j]) {
      const int k = bone_of_[j], carrier = carrier_[k];
      const RigBone& b = spec_.bones[k];
      heads[j] = carrier < 0 ? Vec3(*heads[Pelvis] + b.head - root.head)
                             : Vec3(head(carrier) + turn(carrier, b.head - spec_.bones[bone_of_[carrier]].head));
    }
    return *heads[j];
  };
  std::array<Vec3, kNumJoints> out;
  for (int j = 0; j < kNumJoints; ++j) out[j] = bone_of_[j] >= 0 ? head(j) : Vec3::Zero();
  return out;
}

std::array<Eigen::VectorXd, 2> Rig::foot_heights(const Rotations& carried, const Eigen::MatrixXd& pelvis) const {
  const Eigen::Index frames = pelvis.rows();
  std::array<Eigen::VectorXd, 2> out;
  for (int side = 0; side < 2; ++side) out[side] = Eigen::VectorXd::Constant(frames, kInf);
  for (Eigen::Index t = 0; t < frames; ++t) {
    const auto heads = chain_heads(carried[t], pelvis.row(t).transpose());
    for (int side = 0; side < 2; ++side)
      for (const auto& [driver, point] : spec_.feet[side]) {
        const Vec3 offset = point - spec_.bones[bone_of_[driver]].head;
        const Vec3 p = heads[driver] + to_armature_ * (carried[t][driver] * (to_armature_.transpose() * offset));
        out[side][t] = std::min(out[side][t], up_.dot(apply(spec_.world, p)));
      }
  }
  return out;
}

RigPose Rig::pose(const Joints& input, const RigPoseOptions& options) const {
  if (options.contacts && options.contacts->rows() != input.rows())
    throw std::invalid_argument("rig pose: " + std::to_string(options.contacts->rows()) + " foot-contact rows for " +
                                std::to_string(input.rows()) + " frames; give one row of 4 contacts per frame");
  RigPose out;
  out.joints = options.pin_feet && options.contacts ? pin_feet(input, *options.contacts) : input;
  const Joints& joints = out.joints;
  const PoseSequence solved = solve_pose(joints, solve_rest_);
  const Rotations carried = joint_rotations(solved, joints, solve_rest_);
  const Eigen::Index frames = joints.rows();
  const Mat3& to_world = spec_.reference_to_world;

  // A bone turning with `joint` below `ancestor`, in its rest frame (m: reference axes -> that frame).
  auto local_rotations = [&](int joint, int ancestor, const Quat& m) {
    Eigen::MatrixXd q(frames, 4);
    Quat previous = Quat::Identity();
    for (Eigen::Index t = 0; t < frames; ++t) {
      const Quat relative = ancestor < 0 ? carried[t][joint] : carried[t][ancestor].conjugate() * carried[t][joint];
      Quat r = (m.conjugate() * relative * m).normalized();
      if (t > 0 && r.dot(previous) < 0) r.coeffs() = -r.coeffs();
      previous = r;
      q.row(t) << r.w(), r.x(), r.y(), r.z();
    }
    return q;
  };
  for (size_t k = 0; k < spec_.bones.size(); ++k)
    out.rotations.push_back(local_rotations(spec_.bones[k].joint, spec_.bones[k].ancestor, conjugation_[k]));
  for (size_t k = 0; k < spec_.followers.size(); ++k)
    out.follower_rotations.push_back(
        local_rotations(spec_.followers[k].turns_with, spec_.followers[k].ancestor, follower_conjugation_[k]));

  // Targets: the joints scaled to the rig in world space (each row one joint), then armature space.
  Eigen::MatrixXd world_targets(frames, 3 * kNumJoints), targets(frames, 3 * kNumJoints);
  auto to_armature_space = [&] {
    for (Eigen::Index t = 0; t < frames; ++t)
      for (int j = 0; j < kNumJoints; ++j)
        targets.row(t).segment<3>(3 * j) = apply(world_inverse_, world_targets.row(t).segment<3>(3 * j).transpose());
  };
  for (Eigen::Index t = 0; t < frames; ++t)
    for (int j = 0; j < kNumJoints; ++j)
      world_targets.row(t).segment<3>(3 * j) = to_world * joint_at(joints, t, j) * scale_;
  auto shift = [&](const Vec3& by, Eigen::Index t) {
    for (int j = 0; j < kNumJoints; ++j) world_targets.row(t).segment<3>(3 * j) += by.transpose();
  };
  to_armature_space();
  if (!exact_) {
    // The rig stands where it was at rest (horizontally), its planted feet (else the lower foot) on its floor.
    out.offset = rest_pelvis_world_ - up_.dot(rest_pelvis_world_) * up_;
    for (Eigen::Index t = 0; t < frames; ++t) shift(out.offset, t);
    to_armature_space();
    const bool have_feet = !spec_.feet[0].empty() || !spec_.feet[1].empty();
    auto heights = [&] { return foot_heights(carried, targets.leftCols<3>()); };
    if (have_feet) {
      const auto both = heights();
      std::vector<double> lowest, planted_low;
      for (Eigen::Index t = 0; t < frames; ++t) {
        lowest.push_back(std::min(both[0][t], both[1][t]));
        if (!options.contacts) continue;
        double low = kInf;
        for (int side = 0; side < 2; ++side)
          if (planted(*options.contacts, t, side)) low = std::min(low, both[side][t]);
        if (std::isfinite(low)) planted_low.push_back(low);
      }
      if (static_cast<Eigen::Index>(planted_low.size()) >= std::max<Eigen::Index>(3, frames / 10)) lowest = planted_low;
      const double lift = floor_ - median(lowest);
      out.offset += lift * up_;
      for (Eigen::Index t = 0; t < frames; ++t) shift(lift * up_, t);
      to_armature_space();
    }
    if (have_feet && options.feet_on_floor && options.contacts) {
      // Per frame, within the limit, planted feet onto the floor; eased in and out between planted frames.
      const auto both = heights();
      std::vector<double> known_t, error;
      const double limit = RigPoseOptions::kSettleLimit * scale_;
      for (Eigen::Index t = 0; t < frames; ++t) {
        double low = kInf;
        for (int side = 0; side < 2; ++side)
          if (planted(*options.contacts, t, side)) low = std::min(low, both[side][t]);
        if (!std::isfinite(low)) continue;
        known_t.push_back(double(t));
        error.push_back(std::clamp(floor_ - low, -limit, limit));
      }
      for (Eigen::Index t = 0; t < frames && !known_t.empty(); ++t) {
        const auto after = std::lower_bound(known_t.begin(), known_t.end(), double(t));
        double e;
        if (after == known_t.begin()) e = error.front();
        else if (after == known_t.end()) e = error.back();
        else {
          const size_t i = static_cast<size_t>(after - known_t.begin());
          const double w = (double(t) - known_t[i - 1]) / (known_t[i] - known_t[i - 1]);
          e = error[i - 1] * (1.0 - w) + error[i] * w;
        }
        shift(e * up_, t);
      }
      to_armature_space();
    }
  }

  // A located bone's location: its head's offset from the mapped ancestor, undone by the ancestor's rotation,
  // minus the rest offset, in its own rest frame: loc = R^T (G_a^T (h - h_a) - (r - r_a)).
  out.locations.resize(spec_.bones.size());
  // A floating bone goes where the rig's chain puts its joint, so the mesh it carries stays on the limb.
  std::vector<std::array<Vec3, kNumJoints>> chained;
  if (std::any_of(spec_.bones.begin(), spec_.bones.end(), [](const RigBone& b) { return b.floating; }))
    for (Eigen::Index t = 0; t < frames; ++t)
      chained.push_back(chain_heads(carried[t], targets.row(t).leftCols<3>().transpose()));
  for (size_t k = 0; k < spec_.bones.size(); ++k) {
    if (!located_[k]) continue;
    const RigBone& b = spec_.bones[k];
    Eigen::MatrixXd loc(frames, 3);
    for (Eigen::Index t = 0; t < frames; ++t) {
      const Vec3 h = b.floating ? chained[t][b.joint] : Vec3(targets.row(t).segment<3>(3 * b.joint).transpose());
      Vec3 offset = h - b.head;
      if (b.ancestor >= 0) {
        const Vec3 ha = targets.row(t).segment<3>(3 * b.ancestor).transpose();
        offset = to_armature_ * (carried[t][b.ancestor].conjugate() * (to_armature_.transpose() * (h - ha))) -
                 (b.head - spec_.bones[bone_of_[b.ancestor]].head);
      }
      loc.row(t) = (b.frame.transpose() * offset).transpose();
    }
    out.locations[k] = std::move(loc);
  }
  return out;
}

}  // namespace moddm
