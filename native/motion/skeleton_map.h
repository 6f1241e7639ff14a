// Mapping a BVH skeleton onto the 22 SMPL joints of skeleton.h: presets (data files in
// native/data/presets/*.json) for known rigs, and automatic mapping by joint name for others. The same presets
// bind Blender armatures (the add-on reads them through the Python module), so a preset names a rig's joints,
// which are BVH joints or armature bones alike.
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

// A preset file (the schema; native/data/presets/README.md documents it for users):
//   {"label": "...", "description": "...", "up": "y" | "z",
//    "joints": {"<SMPL joint>": {"joints": [rig joint names, in order of preference], "end_site_of": [...],
//                                "between": ["<SMPL joint>", "<SMPL joint>"], "t": 0..1, "head_at": "..."}, ...},
//    "followers": [{"bone": "...", "turns_with": "<SMPL joint>"}],
//    "properties": [{"bone": "...", "property": "...", "value": number}]}
// Only "joints" is required. "head_at", "followers" and "properties" concern armatures: the bone whose rest head
// is the joint's place where the keyed control sits elsewhere, controls that play no joint but
// turn with one (a generated Rigify rig's hip control hangs below its spine control), and custom properties keyed
// with the motion (its IK/FK switches set to FK).
struct SkeletonPreset {
  struct Joint {
    std::vector<std::string> names;        // rig joints (BVH joints or bones), in order of preference
    std::vector<std::string> end_site_of;  // BVH joints whose End Site is used
    int from = -1, to = -1;                // SMPL joints to interpolate between (BVH)
    double t = 0.0;
    std::string head_at;  // armatures: the bone whose rest head is the joint's place, if not the mapped bone's
  };
  struct Follower {
    std::string bone;
    int turns_with = -1;  // SMPL joint
  };
  struct Property {
    std::string bone, name;
    double value = 0.0;
  };
  std::string name, label, description;
  std::array<Joint, kNumJoints> joints;
  std::optional<bool> z_up;
  std::vector<Follower> followers;
  std::vector<Property> properties;
};

// Names of the presets found in the data directory (file names without extension).
std::vector<std::string> skeleton_presets();
// A preset by name (from the data directory) or by the path of a .json file. Throws std::runtime_error naming
// the file and what is wrong in it (unknown keys or joints, wrong types, bad interpolations).
SkeletonPreset read_skeleton_preset(const std::string& name_or_path);
// A preset from JSON text; `name` labels the errors.
SkeletonPreset parse_skeleton_preset(const std::string& text, const std::string& name);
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

// Joint positions resampled from `source_fps` to `target_fps` by linear interpolation between frames.
Joints resample_joints(const Joints& joints, double source_fps, double target_fps);

}  // namespace moddm
