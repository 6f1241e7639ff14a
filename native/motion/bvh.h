// BVH motion capture files: reading, writing, forward kinematics, rotations and unit/axis detection.
// Any skeleton, any rotation-channel order per joint, position channels on any joint, End Sites.
#pragma once
#include <Eigen/Core>
#include <cstdint>
#include <string>
#include <vector>

namespace moddm {

enum class BvhChannel { Xposition, Yposition, Zposition, Xrotation, Yrotation, Zrotation };

struct BvhJoint {
  std::string name;
  int parent = -1;  // index into BvhClip::joints; -1 for a ROOT
  Eigen::Vector3d offset = Eigen::Vector3d::Zero();
  std::vector<BvhChannel> channels;
  int first_channel = 0;  // column of channels[0] in BvhClip::motion
  bool has_end_site = false;
  Eigen::Vector3d end_site = Eigen::Vector3d::Zero();  // offset of the End Site from this joint
};

struct BvhClip {
  std::vector<BvhJoint> joints;  // parents come before their children
  int64_t frames = 0;
  double frame_time = 0.0;  // seconds
  Eigen::MatrixXd motion;   // frames x channels, file units and degrees
  int num_channels() const;
  int find_joint(const std::string& name) const;  // -1 when absent
};

// Parsing throws std::runtime_error "<source>:<line>: what was wrong" for malformed input.
BvhClip parse_bvh(const std::string& text, const std::string& source_name);
BvhClip read_bvh(const std::string& path);
// Shortest round-trip number formatting, so read -> write -> read is exact.
std::string format_bvh(const BvhClip& clip);
void write_bvh(const std::string& path, const BvhClip& clip);

// Forward kinematics. A joint's local transform is translation * R(c1) * R(c2) * R(c3) for its
// rotation channels in file order (intrinsic); the translation is the OFFSET with every axis that has
// a position channel replaced by that channel's value (the usual reading: position channels of
// the root, and of other joints in files such as Bandai-Namco's, carry absolute local positions).
// Result: frames x (3 * joints), row f, columns 3j..3j+2 = joint j in file units and axes.
Eigen::MatrixXd world_positions(const BvhClip& clip);
// The same layout for End Sites; joints without an End Site get their own position.
Eigen::MatrixXd world_end_sites(const BvhClip& clip);

// Local rotation of every joint as a unit quaternion (w, x, y, z): frames x (4 * joints). The sign
// of each joint's sequence is chosen continuous (q and -q are the same rotation), so Euler angles
// that wrap by 360 degrees or flip between equivalent triples give a smooth sequence.
Eigen::MatrixXd local_rotations(const BvhClip& clip);
// The motion matrix with every rotation channel unwrapped: consecutive frames differ by less than
// 180 degrees, by adding multiples of 360 (the pose is unchanged).
Eigen::MatrixXd unwrapped_motion(const BvhClip& clip);

struct BvhAxes {
  double metres_per_unit = 1.0;
  bool z_up = false;
};
// Units from the skeleton's size (the longest path through its bones, which is about a person's
// height or arm span: centimetres, metres, millimetres, inches or CMU's 1/0.45 inch, whichever gives
// the nearest to 1.7 m); up axis from the posed clip: the axis along which the hips sit highest above the lowest
// joint or End Site below them (Y or Z). Override the result when a file is known to differ.
BvhAxes detect_axes(const BvhClip& clip);
// World positions (layout of world_positions) to metres, Y up: Z-up files map (x, y, z) -> (x, z, -y).
Eigen::MatrixXd to_metres_y_up(const Eigen::MatrixXd& world, const BvhAxes& axes);

// The hips: the first joint in hierarchy order with more than one child (the root when none has).
int bvh_hips_joint(const BvhClip& clip);

}  // namespace moddm
