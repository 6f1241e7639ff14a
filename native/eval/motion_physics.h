// Physical plausibility figures on joint positions (metres, Y up, floor at y = 0, 20 fps), in the spirit of
// the foot-skating / penetration / jerk measures of the field (GMD, PhysDiff), with the thresholds fixed here.
#pragma once
#include <vector>

#include "motion/skeleton.h"

namespace moddm::physics {

struct PhysicsThresholds {
  double contact_height_m = 0.05;   // a toe joint lower than this is on the floor
  double skate_step_m = 0.025;      // ... and skates when it moves more than this horizontally in one frame
};

struct MotionPhysics {
  // Fraction of frame steps (t -> t+1) in which a toe joint (L_foot or R_foot) stays below the contact height
  // in both frames and moves more than skate_step_m in x,z. Counted per step: one or both feet skating = 1.
  double foot_skating_ratio = 0.0;
  // Mean over frames of the depth of the lowest joint below y = 0 (0 when it is above), metres.
  double floor_penetration_m = 0.0;
  // Mean magnitude of the third finite difference of every joint position, times fps^3: m/s^3.
  double jerk = 0.0;
  int64_t frames = 0;
};

// One motion; needs at least 4 frames for jerk (fewer give jerk 0 with no jerk samples).
MotionPhysics measure_physics(const Joints& joints, const PhysicsThresholds& thresholds = {});

// Pooled over motions: skating and penetration weighted by their frame steps / frames, jerk by its samples.
MotionPhysics measure_physics(const std::vector<Joints>& motions, const PhysicsThresholds& thresholds = {});

}  // namespace moddm::physics
