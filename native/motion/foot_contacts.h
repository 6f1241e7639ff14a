// Foot-contact cleanup: while a foot is planted (HumanML3D's contact channels), hold it where it landed and
// re-solve the knee by two-bone IK so the leg keeps its bone lengths.
#pragma once
#include <Eigen/Core>

#include "motion/skeleton.h"

namespace moddm {

// Contact channels, one row per frame: L_ankle, L_foot, R_ankle, R_foot (planted above 0.5).
using FootContacts = Eigen::Matrix<double, Eigen::Dynamic, 4, Eigen::RowMajor>;

struct FootCleanup {
  // The most a held foot may stray from the motion's own foot (m): beyond it the hold gives and the foot slides
  // with the motion, so a sliding generated foot never drags the knee and hip far from the motion.
  static constexpr double kMaxHold = 0.06;
  // The most a flat foot's direction may stray from the motion's (the held toe's offset over the foot's length).
  static constexpr double kMaxTurn = 0.1;
  // Frames over which a held foot eases back to its own path after lifting.
  static constexpr int kReleaseFrames = 4;
};

// A copy of joints (frames x 66, Y up) in which a planted foot does not slide: the heel (ankle channel) or else
// the toe (foot channel) is held horizontally where it landed, and while both are down the foot keeps its
// orientation. Heights come from the motion; knees follow by IK; hips, spine and arms are untouched.
// Throws std::invalid_argument when contacts has another row count than joints.
Joints pin_feet(const Joints& joints, const FootContacts& contacts);

}  // namespace moddm
