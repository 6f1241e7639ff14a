// Mapping a BVH skeleton onto the 22 SMPL joints of skeleton.h: presets (data files in
// native/data/presets/*.json) for known rigs, and automatic mapping by joint name for others.
//
// Each SMPL joint takes, in order of preference: a BVH joint's position, the End Site of a BVH joint,
// or a point at fraction t of the way from one already-mapped SMPL joint to another (for joints the
// rig lacks, such as a third spine joint or the collars).
//
// Where the rigs differ from SMPL (choices documented here, applied by the presets):
// - pelvis is the hips joint (Bandai-Namco "Hips", a couple of centimetres above the line through
//   the hip joints, as SMPL's pelvis is); Bandai's joint_Root stays on the floor and is unused.
// - SMPL's "foot" joints are the balls of the feet: Bandai "Toes_*", Mixamo "*ToeBase", or the End
//   Site of the ankle joint in rigs without toes (CMU-style "lFoot").
// - SMPL's collars are the clavicle joints (Bandai "Shoulder_*", Mixamo "*Shoulder", CMU "lCollar");
//   SMPL "shoulder" is the upper-arm joint.
#pragma once
#include <array>
#include <optional>
#include <string>
#include <vector>

#include "motion/bvh.h"
#include "motion/skeleton.h"

namespace moddm {

struct SmplSource {
  enum class Kind { Joint, EndSite, Between } kind = Kind::Joint;
  int joint = -1;            // BVH joint index (Joint, EndSite)
  int from = -1, to = -1;    // SMPL joint indices (Between)
  double t = 0.0;            // fraction from `from` to `to`
};

struct SkeletonMapping {
  std::string name;  // preset name or "auto"
  std::array<SmplSource, kNumJoints> sources;
  // A preset's up axis ("up": "y" or "z"), for rigs whose poses can mislead detect_axes (a long
  // running stride spans more than the hips' height); unset: detect it.
  std::optional<bool> z_up;
  std::string describe(const BvhClip& clip) const;  // one line per SMPL joint, for logs and errors
};

// Names of the presets found in the data directory (file names without extension).
std::vector<std::string> skeleton_presets();
// A preset applied to a clip's joints. Throws std::runtime_error listing the SMPL joints the clip
// cannot provide.
SkeletonMapping preset_mapping(const BvhClip& clip, const std::string& preset);
// Mapping by normalised joint names (case, separators, prefixes such as "mixamorig:" or "DEF-",
// side markers L/R/Left/_l/.L, synonyms such as thigh/upleg/upperleg).
SkeletonMapping auto_mapping(const BvhClip& clip);
// "auto" tries every preset that fits the clip completely, then auto_mapping; otherwise the named preset.
SkeletonMapping map_skeleton(const BvhClip& clip, const std::string& preset = "auto");

// SMPL joint positions of every frame: frames x 66, metres, Y up.
Joints smpl_joints(const BvhClip& clip, const SkeletonMapping& mapping, const BvhAxes& axes);

}  // namespace moddm
