#include "eval/motion_physics.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include "motion/feature_codec.h"

namespace moddm::physics {
namespace {

struct Sums {
  double skating_steps = 0, steps = 0, penetration = 0, frames = 0, jerk = 0, jerk_samples = 0;
};

void accumulate(const Joints& j, const PhysicsThresholds& th, Sums& s) {
  validate_joints(j, 1);
  const int64_t n = j.rows();
  auto pos = [&](int64_t t, int joint) { return Eigen::Vector3d(j(t, 3 * joint), j(t, 3 * joint + 1), j(t, 3 * joint + 2)); };
  for (int64_t t = 0; t + 1 < n; ++t) {
    bool skating = false;
    for (int foot : Skeleton::kFeet) {
      Eigen::Vector3d a = pos(t, foot), b = pos(t + 1, foot);
      bool contact = a.y() < th.contact_height_m && b.y() < th.contact_height_m;
      double step = std::hypot(b.x() - a.x(), b.z() - a.z());
      skating = skating || (contact && step > th.skate_step_m);
    }
    s.skating_steps += skating;
    s.steps += 1;
  }
  for (int64_t t = 0; t < n; ++t) {
    double lowest = j(t, 1);
    for (int k = 1; k < kNumJoints; ++k) lowest = std::min(lowest, j(t, 3 * k + 1));
    s.penetration += std::max(0.0, -lowest);
    s.frames += 1;
  }
  const double fps3 = static_cast<double>(kFps) * kFps * kFps;
  for (int64_t t = 0; t + 3 < n; ++t)
    for (int k = 0; k < kNumJoints; ++k) {
      Eigen::Vector3d d3 = pos(t + 3, k) - 3.0 * pos(t + 2, k) + 3.0 * pos(t + 1, k) - pos(t, k);
      s.jerk += d3.norm() * fps3;
      s.jerk_samples += 1;
    }
}

MotionPhysics finish(const Sums& s) {
  MotionPhysics m;
  m.foot_skating_ratio = s.steps > 0 ? s.skating_steps / s.steps : 0.0;
  m.floor_penetration_m = s.frames > 0 ? s.penetration / s.frames : 0.0;
  m.jerk = s.jerk_samples > 0 ? s.jerk / s.jerk_samples : 0.0;
  m.frames = static_cast<int64_t>(s.frames);
  return m;
}

}  // namespace

MotionPhysics measure_physics(const Joints& joints, const PhysicsThresholds& thresholds) {
  Sums s;
  accumulate(joints, thresholds, s);
  return finish(s);
}

MotionPhysics measure_physics(const std::vector<Joints>& motions, const PhysicsThresholds& thresholds) {
  if (motions.empty()) throw std::invalid_argument("no motions to measure");
  Sums s;
  for (const Joints& j : motions) accumulate(j, thresholds, s);
  return finish(s);
}

}  // namespace moddm::physics
