#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <chrono>
#include <cmath>
#include <filesystem>

#include "bandai_test_data.h"
#include "motion/bvh.h"

namespace moddm {
namespace {

// Z up, metres, XYZ order, two End Sites, a position channel on a non-root joint.
const char* kSmall =
    "HIERARCHY\n"
    "ROOT Hips\n"
    "{\n"
    "  OFFSET 0 0 1\n"
    "  CHANNELS 6 Xposition Yposition Zposition Xrotation Yrotation Zrotation\n"
    "  JOINT Chest\n"
    "  {\n"
    "    OFFSET 0 0 0.5\n"
    "    CHANNELS 4 Zposition Zrotation Xrotation Yrotation\n"
    "    End Site\n"
    "    {\n"
    "      OFFSET 0 0 0.25\n"
    "    }\n"
    "  }\n"
    "  JOINT Leg\n"
    "  {\n"
    "    OFFSET 0.1 0 0\n"
    "    CHANNELS 3 Zrotation Xrotation Yrotation\n"
    "    End Site\n"
    "    {\n"
    "      OFFSET 0 0 -0.9\n"
    "    }\n"
    "  }\n"
    "}\n"
    "MOTION\n"
    "Frames: 3\n"
    "Frame Time: 0.05\n"
    "1 2 3 0 0 90 0.5 0 0 0 0 0 0\n"
    "1 2 3 0 0 0 0.7 90 90 0 0 0 0\n"
    "0 0 1 0 0 0 0.5 0 0 0 0 0 0.123456789\n";

Eigen::Vector3d joint(const Eigen::MatrixXd& w, int64_t f, int j) { return w.block<1, 3>(f, 3 * j).transpose(); }

TEST(Bvh, ParsesHierarchyChannelsAndEndSites) {
  const BvhClip clip = parse_bvh(kSmall, "small.bvh");
  ASSERT_EQ(clip.joints.size(), 3u);
  EXPECT_EQ(clip.joints[1].name, "Chest");
  EXPECT_EQ(clip.joints[1].parent, 0);
  EXPECT_EQ(clip.joints[2].parent, 0);
  EXPECT_EQ(clip.joints[1].first_channel, 6);
  EXPECT_EQ(clip.joints[2].first_channel, 10);
  EXPECT_EQ(clip.joints[1].channels[0], BvhChannel::Zposition);
  EXPECT_TRUE(clip.joints[2].has_end_site);
  EXPECT_DOUBLE_EQ(clip.joints[2].end_site.z(), -0.9);
  EXPECT_EQ(clip.frames, 3);
  EXPECT_DOUBLE_EQ(clip.frame_time, 0.05);
  EXPECT_EQ(clip.motion.cols(), 13);
  EXPECT_DOUBLE_EQ(clip.motion(2, 12), 0.123456789);
  EXPECT_EQ(clip.find_joint("Leg"), 2);
  EXPECT_EQ(clip.find_joint("Arm"), -1);
}

TEST(Bvh, ForwardKinematicsFollowsChannelOrderAndPositionChannels) {
  const BvhClip clip = parse_bvh(kSmall, "small.bvh");
  const Eigen::MatrixXd w = world_positions(clip);
  const Eigen::MatrixXd e = world_end_sites(clip);
  // Frame 0: root at (1,2,3) turned 90 degrees about Z; Chest's Zposition channel (0.5) replaces its offset z.
  EXPECT_LT((joint(w, 0, 0) - Eigen::Vector3d(1, 2, 3)).norm(), 1e-12);
  EXPECT_LT((joint(w, 0, 1) - Eigen::Vector3d(1, 2, 3.5)).norm(), 1e-12);
  EXPECT_LT((joint(w, 0, 2) - Eigen::Vector3d(1, 2.1, 3)).norm(), 1e-12);  // (0.1,0,0) turned to +y
  EXPECT_LT((joint(e, 0, 1) - Eigen::Vector3d(1, 2, 3.75)).norm(), 1e-12);
  // Frame 1: Chest "Zrotation 90 Xrotation 90" is Rz * Rx: its End Site (0,0,0.25) goes to Rz(Rx(.)) = (0.25,0,0).
  EXPECT_LT((joint(e, 1, 1) - Eigen::Vector3d(1.25, 2, 3.7)).norm(), 1e-12);
  // Leg's End Site in the rest pose of frame 2 (root at (0,0,1)).
  const double y = 0.123456789 * 3.14159265358979323846 / 180.0;  // Leg's Yrotation
  EXPECT_LT((joint(e, 2, 2) - Eigen::Vector3d(0.1 - 0.9 * std::sin(y), 0, 1 - 0.9 * std::cos(y))).norm(), 1e-12);
}

TEST(Bvh, DetectsMetresZUpAndConvertsToYUp) {
  const BvhClip clip = parse_bvh(kSmall, "small.bvh");
  const BvhAxes axes = detect_axes(clip);
  EXPECT_DOUBLE_EQ(axes.metres_per_unit, 1.0);
  EXPECT_TRUE(axes.z_up);
  const Eigen::MatrixXd y_up = to_metres_y_up(world_positions(clip), axes);
  EXPECT_LT((joint(y_up, 0, 0) - Eigen::Vector3d(1, 3, -2)).norm(), 1e-12);
  const Eigen::MatrixXd cm = to_metres_y_up(world_positions(clip), {0.01, false});
  EXPECT_LT((joint(cm, 0, 0) - Eigen::Vector3d(0.01, 0.02, 0.03)).norm(), 1e-12);
  EXPECT_THROW(to_metres_y_up(world_positions(clip), {0.0, false}), std::invalid_argument);
}

void expect_same(const BvhClip& a, const BvhClip& b) {
  ASSERT_EQ(a.joints.size(), b.joints.size());
  for (size_t j = 0; j < a.joints.size(); ++j) {
    EXPECT_EQ(a.joints[j].name, b.joints[j].name);
    EXPECT_EQ(a.joints[j].parent, b.joints[j].parent);
    EXPECT_EQ(a.joints[j].channels, b.joints[j].channels);
    EXPECT_EQ(a.joints[j].has_end_site, b.joints[j].has_end_site);
    EXPECT_LE((a.joints[j].offset - b.joints[j].offset).cwiseAbs().maxCoeff(), 1e-6);
    EXPECT_LE((a.joints[j].end_site - b.joints[j].end_site).cwiseAbs().maxCoeff(), 1e-6);
  }
  EXPECT_EQ(a.frames, b.frames);
  EXPECT_NEAR(a.frame_time, b.frame_time, 1e-12);
  ASSERT_EQ(a.motion.cols(), b.motion.cols());
  EXPECT_LE((a.motion - b.motion).cwiseAbs().maxCoeff(), 1e-6);
}

TEST(Bvh, WriteReadRoundTripIsExact) {
  const BvhClip clip = parse_bvh(kSmall, "small.bvh");
  const std::string path = (std::filesystem::temp_directory_path() / "moddm_test_roundtrip.bvh").string();
  write_bvh(path, clip);
  const BvhClip again = read_bvh(path);
  std::filesystem::remove(path);
  expect_same(clip, again);
  EXPECT_EQ(format_bvh(again), format_bvh(clip));
}

// fuzz_bvh: "ROOT Hips{{" kept a brace in the name, and the file written from it did not parse again.
TEST(Bvh, ABraceInAJointNameIsRefused) {
  std::string text = kSmall;
  const std::string open = "ROOT Hips\n{";
  text.replace(text.find(open), open.size(), "ROOT Hips{{");
  try {
    parse_bvh(text, "brace.bvh");
    ADD_FAILURE() << "a joint name holding a brace was accepted";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("holds a brace"), std::string::npos) << e.what();
  }
}

TEST(Bvh, RealClipsRoundTripExactly) {
  MODDM_REQUIRE_BANDAI();
  for (const std::string& path : test::bandai_clips()) {
    const BvhClip clip = read_bvh(path);
    EXPECT_EQ(clip.joints.size(), 22u) << path;
    EXPECT_EQ(clip.motion.cols(), 132) << path;
    expect_same(clip, parse_bvh(format_bvh(clip), "formatted"));
  }
}

TEST(Bvh, QuaternionsAreSignContinuousAcrossWrappedEuler) {
  // Yrotation goes 170, 179, -172 (= 188), -163: a wrap of 360 degrees.
  std::string text =
      "HIERARCHY\nROOT A\n{\nOFFSET 0 0 0\nCHANNELS 3 Zrotation Xrotation Yrotation\n"
      "End Site\n{\nOFFSET 0 1 0\n}\n}\nMOTION\nFrames: 4\nFrame Time: 0.1\n"
      "10 20 170\n10 20 179\n10 20 -172\n10 20 -163\n";
  const BvhClip clip = parse_bvh(text, "wrap.bvh");
  const Eigen::MatrixXd q = local_rotations(clip);
  for (int64_t f = 1; f < clip.frames; ++f) EXPECT_GT(q.row(f).dot(q.row(f - 1)), 0.99) << f;
  for (int64_t f = 0; f < clip.frames; ++f) EXPECT_NEAR(q.row(f).norm(), 1.0, 1e-12);
  const Eigen::MatrixXd unwrapped = unwrapped_motion(clip);
  EXPECT_DOUBLE_EQ(unwrapped(2, 2), 188.0);
  EXPECT_DOUBLE_EQ(unwrapped(3, 2), 197.0);
  // The quaternion matches the rotation Rz * Rx * Ry.
  const double d = 3.14159265358979323846 / 180.0;
  const Eigen::Quaterniond expected(Eigen::AngleAxisd(10 * d, Eigen::Vector3d::UnitZ()) *
                                    Eigen::AngleAxisd(20 * d, Eigen::Vector3d::UnitX()) *
                                    Eigen::AngleAxisd(170 * d, Eigen::Vector3d::UnitY()));
  EXPECT_NEAR(std::abs(Eigen::Vector4d(expected.w(), expected.x(), expected.y(), expected.z()).dot(q.row(0).transpose())), 1.0, 1e-12);
}

TEST(Bvh, RealClipQuaternionsAreContinuous) {
  MODDM_REQUIRE_BANDAI();
  for (const std::string& path : test::bandai_clips()) {
    const BvhClip clip = read_bvh(path);
    const Eigen::MatrixXd q = local_rotations(clip);
    const Eigen::MatrixXd unwrapped = unwrapped_motion(clip);
    for (int64_t f = 1; f < clip.frames; ++f) {
      for (size_t j = 0; j < clip.joints.size(); ++j)
        ASSERT_GT((q.block<1, 4>(f, 4 * j).dot(q.block<1, 4>(f - 1, 4 * j))), 0.0) << path << " frame " << f;
      ASSERT_LE((unwrapped.row(f) - unwrapped.row(f - 1)).cwiseAbs().maxCoeff(), 180.0) << path << " frame " << f;
    }
  }
}

// Each malformed input must fail with a runtime_error naming the source and the line.
void expect_error(const std::string& text, const std::string& where, const std::string& what) {
  try {
    parse_bvh(text, "bad.bvh");
    ADD_FAILURE() << "no error for: " << what;
  } catch (const std::runtime_error& e) {
    const std::string message = e.what();
    EXPECT_EQ(message.rfind("bad.bvh:" + where + ":", 0), 0u) << message;
    EXPECT_NE(message.find(what), std::string::npos) << message;
  }
}

std::string small_with(const std::string& from, const std::string& to) {
  std::string text = kSmall;
  const size_t at = text.find(from);
  EXPECT_NE(at, std::string::npos) << from;
  return text.replace(at, from.size(), to);
}

TEST(BvhMalformed, ErrorsNameTheLine) {
  std::string text = kSmall;
  expect_error(text.substr(0, text.find("0 0 1 0 0 0 0.5")), "30", "ends after 2 of 3 frames");
  expect_error(text.substr(0, text.find("1 2 3 0 0 0 0.7")), "26", "remaining bytes");
  expect_error(text.substr(0, text.find("MOTION")), "25", "before its MOTION");
  expect_error(small_with("0.5 0 0 0 0 0 0\n", "0.5 0 0 0 0 0\n"), "28", "has 12 values");
  expect_error(small_with("0.5 0 0 0 0 0 0\n", "0.5 0 0 0 0 0 0 7\n"), "28", "more than the 13");
  expect_error(small_with("0.7 90", "nan 90"), "29", "not finite");
  expect_error(small_with("0.7 90", "inf 90"), "29", "not finite");
  expect_error(small_with("0.7 90", "1e999 90"), "29", "channel value");
  expect_error(small_with("0.7 90", "0.7x 90"), "29", "channel value");
  expect_error(small_with("Frame Time: 0.05", "Frame Time: 0"), "27", "Frame Time must be positive");
  expect_error(small_with("Frame Time: 0.05", "Frame Time: -0.05"), "27", "Frame Time must be positive");
  expect_error(small_with("Frames: 3", "Frames: 0"), "26", "Frames must be positive");
  expect_error(small_with("Frames: 3", "Frames: -5"), "26", "Frames must be positive");
  expect_error(small_with("Frames: 3", "Frames: 2.5"), "26", "whole number");
  expect_error(small_with("Frames: 3", "Frames: 4"), "31", "ends after 3 of 4");
  expect_error(small_with("Frames: 3", "Frames: 2"), "30", "more motion data");
  expect_error(small_with("    }\n  }\n  JOINT Leg", "    }\n  JOINT Leg"), "24", "MOTION inside joint");
  expect_error(small_with("  }\n}\nMOTION", "  }\n}\n}\nMOTION"), "25", "without a matching");
  expect_error(small_with("{\n  OFFSET 0 0 1", "\n  OFFSET 0 0 1"), "4", "expected '{'");
  expect_error(small_with("CHANNELS 3 Zrotation", "CHANNELS 3 Wrotation"), "18", "unknown channel");
  expect_error(small_with("CHANNELS 3 Zrotation Xrotation", "CHANNELS 3 Zrotation Zrotation"), "18", "repeated");
  expect_error(small_with("CHANNELS 3 Zrotation", "CHANNELS 9 Zrotation"), "18", "0 to 6");
  expect_error(small_with("OFFSET 0.1 0 0", "OFFSET 0.1 0"), "18", "OFFSET value");
  expect_error(small_with("HIERARCHY", "HIERARCHX"), "1", "expected 'HIERARCHY'");
  expect_error("", "1", "expected 'HIERARCHY'");
}

TEST(BvhMalformed, AbsurdFrameCountFailsFastWithoutAllocating) {
  const auto start = std::chrono::steady_clock::now();
  expect_error(small_with("Frames: 3", "Frames: 999999999"), "26", "remaining bytes");
  expect_error(small_with("Frames: 3", "Frames: 99999999999999999999"), "26", "whole number");
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  EXPECT_LT(seconds, 0.1);
}

TEST(BvhMalformed, BinaryGarbageAndDeepNesting) {
  std::string garbage = "HIERARCHY\nROOT \x01\x02\xff\n{";
  garbage += std::string("\0\x7f\x80 junk", 9);
  expect_error(garbage, "3", "expected '{' but found '{\\x00");
  std::string noise(1024, '\0');
  for (size_t i = 0; i < noise.size(); ++i) noise[i] = static_cast<char>((i * 2654435761u) >> 13);
  EXPECT_THROW(parse_bvh(noise, "bad.bvh"), std::runtime_error);
  std::string deep = "HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\nCHANNELS 1 Xrotation\n";
  for (int i = 0; i < 100000; ++i) deep += "JOINT j\n{\nOFFSET 0 0 0\n";
  expect_error(deep, "772", "nested deeper than 256");
  // No ROOT at all, and a JOINT outside one.
  expect_error("HIERARCHY\nMOTION\nFrames: 1\n", "2", "MOTION before any ROOT");
  expect_error("HIERARCHY\nJOINT a\n{\n", "2", "JOINT outside any ROOT");
  expect_error("HIERARCHY\nROOT a\n{\nOFFSET 0 0 0\n}\nMOTION\nFrames: 1\nFrame Time: 1\n\n", "6", "no CHANNELS");
}

TEST(BvhMalformed, MissingFileNamesIt) {
  try {
    read_bvh("/nonexistent/clip.bvh");
    FAIL();
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("/nonexistent/clip.bvh"), std::string::npos);
  }
}

}  // namespace
}  // namespace moddm
