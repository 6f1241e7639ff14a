#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <functional>
#include <map>

#include "bandai_test_data.h"
#include "motion/bvh.h"
#include "motion/skeleton_map.h"

namespace moddm {
namespace {

Eigen::Vector3d at(const Joints& j, int64_t f, int joint) { return j.block<1, 3>(f, 3 * joint).transpose(); }

// ---- real Bandai-Namco clips ----

TEST(SkeletonMapBandai, PresetIsChosenAutomaticallyAndFits) {
  MODDM_REQUIRE_BANDAI();
  for (const std::string& path : test::bandai_clips()) {
    const BvhClip clip = read_bvh(path);
    EXPECT_EQ(map_skeleton(clip).name, "bandai-namco") << path;
    const BvhAxes axes = detect_axes(clip);
    EXPECT_DOUBLE_EQ(axes.metres_per_unit, 0.01) << path;
    EXPECT_FALSE(axes.z_up) << path;
  }
}

TEST(SkeletonMapBandai, PersonUprightLeftRightAndBoneLengthsPlausible) {
  MODDM_REQUIRE_BANDAI();
  for (const std::string& path : test::bandai_clips()) {
    const BvhClip clip = read_bvh(path);
    const Joints j = smpl_joints(clip, map_skeleton(clip), detect_axes(clip));
    ASSERT_EQ(j.rows(), clip.frames);
    ASSERT_EQ(j.cols(), 66);
    int64_t upright = 0, left_ok = 0, toes_forward = 0;
    for (int64_t f = 0; f < j.rows(); ++f) {
      const double ankles = std::max(at(j, f, LeftAnkle).y(), at(j, f, RightAnkle).y());
      upright += at(j, f, Head).y() > at(j, f, Pelvis).y() && at(j, f, Pelvis).y() > ankles;
      // Facing direction from the hips (SMPL: left hip at +x when facing +z, so forward = across x up).
      const Eigen::Vector3d across = at(j, f, LeftHip) - at(j, f, RightHip);
      const Eigen::Vector3d forward = across.cross(Eigen::Vector3d::UnitY());
      // Independent check of the side: the feet point forward from the ankles.
      const Eigen::Vector3d feet = at(j, f, LeftFoot) - at(j, f, LeftAnkle) + at(j, f, RightFoot) - at(j, f, RightAnkle);
      toes_forward += feet.dot(forward) > 0;
      // The left shoulder is on the same side as the left hip.
      left_ok += (at(j, f, LeftShoulder) - at(j, f, RightShoulder)).dot(across) > 0;
    }
    EXPECT_GT(upright, 0.95 * j.rows()) << path;
    EXPECT_GT(toes_forward, 0.9 * j.rows()) << path;
    EXPECT_GT(left_ok, 0.95 * j.rows()) << path;
    // Bone lengths in metres, frame 0, against broad human ranges.
    auto bone = [&](int a, int b) { return (at(j, 0, a) - at(j, 0, b)).norm(); };
    EXPECT_NEAR(bone(LeftHip, LeftKnee), 0.40, 0.08) << path;
    EXPECT_NEAR(bone(LeftKnee, LeftAnkle), 0.41, 0.08) << path;
    EXPECT_NEAR(bone(RightKnee, RightAnkle), 0.41, 0.08) << path;
    EXPECT_NEAR(bone(LeftShoulder, LeftElbow), 0.25, 0.06) << path;
    EXPECT_NEAR(bone(LeftElbow, LeftWrist), 0.23, 0.06) << path;
    EXPECT_NEAR(bone(LeftHip, RightHip), 0.13, 0.05) << path;
    EXPECT_NEAR(bone(Pelvis, Neck), 0.42, 0.1) << path;
    double tallest = 0.0;  // head above the lower foot, at its highest in the clip
    for (int64_t f = 0; f < j.rows(); ++f)
      tallest = std::max(tallest, at(j, f, Head).y() - std::min(at(j, f, LeftFoot).y(), at(j, f, RightFoot).y()));
    EXPECT_NEAR(tallest, 1.5, 0.25) << path;
  }
}

TEST(SkeletonMapBandai, WalkTravelsForward) {
  MODDM_REQUIRE_BANDAI();
  const std::string& path = test::bandai_clips()[1];  // dataset-1 walk, normal
  ASSERT_NE(path.find("walk_normal"), std::string::npos);
  const BvhClip clip = read_bvh(path);
  const Joints j = smpl_joints(clip, map_skeleton(clip), detect_axes(clip));
  const int64_t last = j.rows() - 1;
  const Eigen::Vector3d travel = at(j, last, Pelvis) - at(j, 0, Pelvis);
  const Eigen::Vector3d across = at(j, 0, LeftHip) - at(j, 0, RightHip);
  const Eigen::Vector3d forward = across.cross(Eigen::Vector3d::UnitY()).normalized();
  EXPECT_GT(travel.dot(forward), 1.0) << "walked " << travel.transpose();
}

// ---- synthetic rigs ----

struct RigJoint {
  std::string name;
  std::string parent;
  Eigen::Vector3d offset;  // metres, Y up, facing +Z (left = +x)
  bool end_site = false;
};

// A T-posed human in the SMPL frame with the given joint names ("" = the rig lacks that joint,
// its children attach to its parent).
std::vector<RigJoint> human(const std::map<std::string, std::string>& names) {
  const std::vector<std::tuple<std::string, std::string, Eigen::Vector3d>> full{
      {"pelvis", "", {0, 0.95, 0}},
      {"left_hip", "pelvis", {0.09, -0.05, 0}}, {"left_knee", "left_hip", {0, -0.42, 0}},
      {"left_ankle", "left_knee", {0, -0.42, 0}}, {"left_foot", "left_ankle", {0, -0.05, 0.12}},
      {"right_hip", "pelvis", {-0.09, -0.05, 0}}, {"right_knee", "right_hip", {0, -0.42, 0}},
      {"right_ankle", "right_knee", {0, -0.42, 0}}, {"right_foot", "right_ankle", {0, -0.05, 0.12}},
      {"spine1", "pelvis", {0, 0.12, 0}}, {"spine2", "spine1", {0, 0.13, 0}}, {"spine3", "spine2", {0, 0.06, 0}},
      {"neck", "spine3", {0, 0.2, 0}}, {"head", "neck", {0, 0.1, 0}},
      {"left_collar", "spine3", {0.07, 0.12, 0}}, {"left_shoulder", "left_collar", {0.12, 0, 0}},
      {"left_elbow", "left_shoulder", {0.26, 0, 0}}, {"left_wrist", "left_elbow", {0.25, 0, 0}},
      {"right_collar", "spine3", {-0.07, 0.12, 0}}, {"right_shoulder", "right_collar", {-0.12, 0, 0}},
      {"right_elbow", "right_shoulder", {-0.26, 0, 0}}, {"right_wrist", "right_elbow", {-0.25, 0, 0}}};
  std::map<std::string, std::pair<std::string, Eigen::Vector3d>> smpl;  // smpl name -> (nearest rig ancestor, offset from it)
  std::vector<RigJoint> rig;
  for (const auto& [joint, parent, offset] : full) {
    Eigen::Vector3d from_ancestor = offset;
    std::string ancestor = parent;
    if (!parent.empty() && !names.count(parent)) {
      from_ancestor += smpl.at(parent).second;
      ancestor = smpl.at(parent).first;
    }
    smpl[joint] = {ancestor, from_ancestor};
    const auto it = names.find(joint);
    if (it == names.end()) continue;
    rig.push_back({it->second, ancestor.empty() ? "" : names.at(ancestor), from_ancestor});
    if (it->second.rfind("@end:", 0) == 0) rig.back().name.clear();
  }
  return rig;
}

// BVH text: root with 6 channels, others with rotations in `order`, `scale` units per metre, Z up
// optionally, and an End Site on every leaf (and on joints listed in `end_sites` that carry the
// offset of a missing toe).
std::string rig_bvh(const std::vector<RigJoint>& rig, double scale, bool z_up, const std::string& order,
                    int frames, const std::function<double(int, int)>& value) {
  auto axes = [&](Eigen::Vector3d v) {
    v *= scale;
    return z_up ? Eigen::Vector3d(v.x(), -v.z(), v.y()) : v;
  };
  std::string out = "HIERARCHY\n";
  int channels = 0;
  std::function<void(const std::string&)> write = [&](const std::string& name) {
    const RigJoint& j = *std::find_if(rig.begin(), rig.end(), [&](const RigJoint& r) { return r.name == name; });
    const Eigen::Vector3d o = axes(j.offset);
    out += (j.parent.empty() ? "ROOT " : "JOINT ") + j.name + "\n{\nOFFSET " + std::to_string(o.x()) + " " +
           std::to_string(o.y()) + " " + std::to_string(o.z()) + "\n";
    if (j.parent.empty()) {
      out += "CHANNELS 6 Xposition Yposition Zposition";
      channels += 3;
    } else {
      out += "CHANNELS 3";
    }
    for (char c : order) out += std::string(" ") + c + "rotation";
    channels += 3;
    out += "\n";
    bool leaf = true;
    for (const RigJoint& c : rig)
      if (c.parent == name) {
        leaf = false;
        write(c.name);
      }
    if (leaf || j.end_site) {
      const Eigen::Vector3d e = axes(j.end_site ? Eigen::Vector3d(0, -0.05, 0.12) : Eigen::Vector3d(0, 0.05, 0));
      out += "End Site\n{\nOFFSET " + std::to_string(e.x()) + " " + std::to_string(e.y()) + " " +
             std::to_string(e.z()) + "\n}\n";
    }
    out += "}\n";
  };
  write(rig.front().name);
  out += "MOTION\nFrames: " + std::to_string(frames) + "\nFrame Time: 0.0333333\n";
  for (int f = 0; f < frames; ++f) {
    const Eigen::Vector3d root = axes(rig.front().offset);  // root position channels replace its offset
    for (int c = 0; c < channels; ++c) out += (c ? " " : "") + std::to_string(value(f, c) + (c < 3 ? root[c] : 0.0));
    out += "\n";
  }
  return out;
}

const std::map<std::string, std::string> kMixamo{
    {"pelvis", "mixamorig:Hips"}, {"left_hip", "mixamorig:LeftUpLeg"}, {"left_knee", "mixamorig:LeftLeg"},
    {"left_ankle", "mixamorig:LeftFoot"}, {"left_foot", "mixamorig:LeftToeBase"},
    {"right_hip", "mixamorig:RightUpLeg"}, {"right_knee", "mixamorig:RightLeg"},
    {"right_ankle", "mixamorig:RightFoot"}, {"right_foot", "mixamorig:RightToeBase"},
    {"spine1", "mixamorig:Spine"}, {"spine2", "mixamorig:Spine1"}, {"spine3", "mixamorig:Spine2"},
    {"neck", "mixamorig:Neck"}, {"head", "mixamorig:Head"},
    {"left_collar", "mixamorig:LeftShoulder"}, {"left_shoulder", "mixamorig:LeftArm"},
    {"left_elbow", "mixamorig:LeftForeArm"}, {"left_wrist", "mixamorig:LeftHand"},
    {"right_collar", "mixamorig:RightShoulder"}, {"right_shoulder", "mixamorig:RightArm"},
    {"right_elbow", "mixamorig:RightForeArm"}, {"right_wrist", "mixamorig:RightHand"}};

// CMU (cgspeed) names: no spine2, no toes (the foot's End Site is the ball of the foot).
const std::map<std::string, std::string> kCmu{
    {"pelvis", "hip"}, {"left_hip", "lThigh"}, {"left_knee", "lShin"}, {"left_ankle", "lFoot"},
    {"right_hip", "rThigh"}, {"right_knee", "rShin"}, {"right_ankle", "rFoot"},
    {"spine1", "abdomen"}, {"spine3", "chest"}, {"neck", "neck"}, {"head", "head"},
    {"left_collar", "lCollar"}, {"left_shoulder", "lShldr"}, {"left_elbow", "lForeArm"}, {"left_wrist", "lHand"},
    {"right_collar", "rCollar"}, {"right_shoulder", "rShldr"}, {"right_elbow", "rForeArm"}, {"right_wrist", "rHand"}};

std::vector<RigJoint> with_toe_end_sites(std::vector<RigJoint> rig, std::initializer_list<const char*> feet) {
  for (RigJoint& j : rig)
    for (const char* f : feet)
      if (j.name == f) j.end_site = true;
  return rig;
}

// Rest pose of the reference human in SMPL coordinates.
std::map<std::string, Eigen::Vector3d> rest_positions() {
  std::map<std::string, std::string> identity;
  for (const std::string& n : Skeleton::joint_names()) identity[n] = n;
  std::map<std::string, Eigen::Vector3d> world;
  for (const RigJoint& j : human(identity)) world[j.name] = (j.parent.empty() ? Eigen::Vector3d::Zero() : world[j.parent]) + j.offset;
  return world;
}

void expect_rest_pose(const Joints& j, const std::vector<int>& exact) {
  const auto rest = rest_positions();
  for (int s : exact)
    EXPECT_LT((at(j, 0, s) - rest.at(Skeleton::joint_names()[s])).norm(), 1e-4) << Skeleton::joint_names()[s];
}

TEST(SkeletonMapSynthetic, MixamoZUpCentimetresWithAndWithoutPrefix) {
  for (bool prefix : {true, false}) {
    std::map<std::string, std::string> names = kMixamo;
    if (!prefix)
      for (auto& [k, v] : names) v = v.substr(v.find(':') + 1);
    const std::string text = rig_bvh(human(names), 100.0, true, "ZXY", 2, [](int, int) { return 0.0; });
    const BvhClip clip = parse_bvh(text, "mixamo.bvh");
    const BvhAxes axes = detect_axes(clip);
    EXPECT_DOUBLE_EQ(axes.metres_per_unit, 0.01);
    EXPECT_TRUE(axes.z_up);
    const SkeletonMapping m = map_skeleton(clip);
    EXPECT_EQ(m.name, "mixamo");
    std::vector<int> all(kNumJoints);
    for (int s = 0; s < kNumJoints; ++s) all[s] = s;
    expect_rest_pose(smpl_joints(clip, m, axes), all);
    // The name-based mapping agrees with the preset.
    expect_rest_pose(smpl_joints(clip, auto_mapping(clip), axes), all);
  }
}

TEST(SkeletonMapSynthetic, CmuMetresUsesEndSitesAndInterpolatesSpine2) {
  const auto rig = with_toe_end_sites(human(kCmu), {"lFoot", "rFoot"});
  const BvhClip clip = parse_bvh(rig_bvh(rig, 1.0, false, "XYZ", 1, [](int, int) { return 0.0; }), "cmu.bvh");
  const BvhAxes axes = detect_axes(clip);
  EXPECT_DOUBLE_EQ(axes.metres_per_unit, 1.0);
  EXPECT_FALSE(axes.z_up);
  for (const SkeletonMapping& m : {map_skeleton(clip), auto_mapping(clip)}) {
    const Joints j = smpl_joints(clip, m, axes);
    std::vector<int> mapped;
    for (int s = 0; s < kNumJoints; ++s)
      if (s != Spine2) mapped.push_back(s);
    expect_rest_pose(j, mapped);
    EXPECT_LT((at(j, 0, Spine2) - 0.5 * (at(j, 0, Spine1) + at(j, 0, Spine3))).norm(), 1e-9);
  }
  EXPECT_EQ(map_skeleton(clip).name, "cmu");
}

TEST(SkeletonMapSynthetic, AutoMappingHandlesOtherConventions) {
  // Blender/Rigify-like names with DEF- prefixes and .L/.R suffixes, no collars, one spine joint.
  const std::map<std::string, std::string> names{
      {"pelvis", "DEF-pelvis"}, {"left_hip", "DEF-thigh.L"}, {"left_knee", "DEF-shin.L"},
      {"left_ankle", "DEF-foot.L"}, {"left_foot", "DEF-toe.L"}, {"right_hip", "DEF-thigh.R"},
      {"right_knee", "DEF-shin.R"}, {"right_ankle", "DEF-foot.R"}, {"right_foot", "DEF-toe.R"},
      {"spine2", "DEF-spine"}, {"neck", "DEF-neck"}, {"head", "DEF-head"},
      {"left_shoulder", "DEF-upper_arm.L"}, {"left_elbow", "DEF-forearm.L"}, {"left_wrist", "DEF-hand.L"},
      {"right_shoulder", "DEF-upper_arm.R"}, {"right_elbow", "DEF-forearm.R"}, {"right_wrist", "DEF-hand.R"}};
  const BvhClip clip = parse_bvh(rig_bvh(human(names), 1.0, false, "YXZ", 1, [](int, int) { return 0.0; }), "rigify.bvh");
  const SkeletonMapping m = map_skeleton(clip);
  EXPECT_EQ(m.name, "auto");
  const Joints j = smpl_joints(clip, m, detect_axes(clip));
  expect_rest_pose(j, {Pelvis, LeftHip, LeftKnee, LeftAnkle, LeftFoot, RightHip, RightFoot, Spine2, Neck, Head,
                       LeftShoulder, LeftWrist, RightShoulder, RightWrist});
  EXPECT_EQ(m.sources[LeftCollar].kind, SmplSource::Kind::Between);
  EXPECT_GT(at(j, 0, LeftCollar).x(), 0.0);
  EXPECT_LT(at(j, 0, RightCollar).x(), 0.0);
}

TEST(SkeletonMapSynthetic, IncompleteRigListsMissingJoints) {
  std::map<std::string, std::string> names = kMixamo;
  names.erase("left_knee");
  names.erase("right_wrist");
  for (auto& [k, v] : names) v = "x_" + v.substr(v.find(':') + 1) + "_zz";  // no preset matches
  const BvhClip clip = parse_bvh(rig_bvh(human(names), 1.0, false, "XYZ", 1, [](int, int) { return 0.0; }), "rig.bvh");
  try {
    map_skeleton(clip);
    FAIL() << "expected an error";
  } catch (const std::runtime_error& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("left_knee"), std::string::npos) << what;
    EXPECT_NE(what.find("right_wrist"), std::string::npos) << what;
  }
  EXPECT_THROW(map_skeleton(clip, "no-such-preset"), std::runtime_error);
  EXPECT_THROW(map_skeleton(clip, "bandai-namco"), std::runtime_error);
}

TEST(SkeletonMapSynthetic, PresetsAreListed) {
  const auto presets = skeleton_presets();
  for (const char* p : {"bandai-namco", "cmu", "mixamo"})
    EXPECT_NE(std::find(presets.begin(), presets.end(), p), presets.end()) << p;
}

TEST(ResampleJoints, InterpolatesBetweenFrames) {
  Joints joints(7, kNumJoints * 3);
  for (int f = 0; f < 7; ++f) joints.row(f).setConstant(f);  // 30 fps, value = source frame
  const Joints at20 = resample_joints(joints, 30, 20);
  ASSERT_EQ(at20.rows(), 5);  // 0, 1.5, 3, 4.5, 6 source frames
  EXPECT_DOUBLE_EQ(at20(1, 0), 1.5);
  EXPECT_DOUBLE_EQ(at20(4, 5), 6.0);
  Joints at60(13, kNumJoints * 3);
  for (int f = 0; f < 13; ++f) at60.row(f).setConstant(f);
  EXPECT_EQ(resample_joints(at60, 60, 20).rows(), 5);
  EXPECT_DOUBLE_EQ(resample_joints(at60, 60, 20)(2, 0), 6.0);
}

}  // namespace
}  // namespace moddm
