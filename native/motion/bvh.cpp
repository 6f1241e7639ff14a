#include "motion/bvh.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <charconv>
#include <cmath>
#include <fstream>
#include <functional>
#include <sstream>
#include <stdexcept>
#include <string_view>

#include "motion/text_util.h"

namespace moddm {
namespace {

constexpr int kMaxDepth = 256;     // real skeletons nest a few dozen deep at most
constexpr int kMaxJoints = 10000;  // far beyond any rig, small enough to bound the work
constexpr double kPi = 3.14159265358979323846;

const std::array<const char*, 6> kChannelNames{"Xposition", "Yposition", "Zposition",
                                               "Xrotation", "Yrotation", "Zrotation"};

bool is_rotation(BvhChannel c) { return static_cast<int>(c) >= 3; }
int channel_axis(BvhChannel c) { return static_cast<int>(c) % 3; }

class BvhReader {
 public:
  BvhReader(const std::string& text, const std::string& source) : text_(text), source_(source) {}

  BvhClip read() {
    expect("HIERARCHY");
    read_hierarchy();
    read_motion();
    return std::move(clip_);
  }

 private:
  [[noreturn]] void fail(const std::string& what) const {
    throw std::runtime_error(source_ + ":" + std::to_string(token_line_) + ": " + what);
  }

  static bool space(char c) { return c == ' ' || c == '\t' || c == '\r' || c == '\n' || c == '\f' || c == '\v'; }

  void skip_space() {
    while (pos_ < text_.size() && space(text_[pos_])) {
      if (text_[pos_] == '\n') ++line_;
      ++pos_;
    }
  }

  std::string_view next_token() {
    skip_space();
    token_line_ = line_;
    const size_t begin = pos_;
    while (pos_ < text_.size() && !space(text_[pos_])) ++pos_;
    return std::string_view(text_).substr(begin, pos_ - begin);
  }

  // The rest of the current line, trimmed (joint names may contain spaces).
  std::string_view rest_of_line() {
    while (pos_ < text_.size() && text_[pos_] != '\n' && space(text_[pos_])) ++pos_;
    token_line_ = line_;
    const size_t begin = pos_;
    while (pos_ < text_.size() && text_[pos_] != '\n') ++pos_;
    size_t end = pos_;
    while (end > begin && space(text_[end - 1])) --end;
    return std::string_view(text_).substr(begin, end - begin);
  }

  void expect(std::string_view word) {
    const std::string_view token = next_token();
    if (token != word)
      fail("expected '" + std::string(word) + "' but found " +
           (token.empty() ? std::string("the end of the file") : quoted(token)));
  }

  double number(std::string_view token, const char* what) {
    if (token.empty()) fail(std::string("the file ends where ") + what + " was expected");
    std::string_view digits = token;
    if (digits.size() > 1 && digits[0] == '+') digits.remove_prefix(1);
    double value = 0.0;
    const auto [end, ec] = std::from_chars(digits.data(), digits.data() + digits.size(), value);
    if (ec != std::errc() || end != digits.data() + digits.size())
      fail(std::string("expected ") + what + " but found " + quoted(token));
    if (!std::isfinite(value)) fail(std::string(what) + " is not finite: " + quoted(token));
    return value;
  }

  Eigen::Vector3d vector3(const char* what) {
    Eigen::Vector3d v;
    for (int i = 0; i < 3; ++i) v[i] = number(next_token(), what);
    return v;
  }

  void read_hierarchy() {
    struct Open {
      int joint;
      bool has_offset = false, has_channels = false, has_children = false;
    };
    std::vector<Open> stack;
    int channels = 0;
    for (;;) {
      const std::string_view token = next_token();
      if (token.empty()) fail(stack.empty() ? "the file ends before its MOTION section"
                                            : "the file ends inside the hierarchy (missing '}')");
      if (token == "ROOT" || token == "JOINT") {
        if (token == "ROOT" && !stack.empty()) fail("ROOT inside another joint (missing '}'?)");
        if (token == "JOINT" && stack.empty()) fail("JOINT outside any ROOT (too many '}'?)");
        std::string_view name = rest_of_line();
        bool brace = false;
        if (!name.empty() && name.back() == '{') {
          brace = true;
          name.remove_suffix(1);
          while (!name.empty() && space(name.back())) name.remove_suffix(1);
        }
        if (name.empty()) fail(std::string(token) + " without a name");
        // A brace left in the name would make the file this parser writes unreadable by it.
        if (name.find_first_of("{}") != std::string_view::npos)
          fail(std::string(token) + " name " + quoted(name) + " holds a brace; put the joint's '{' on its own line");
        if (!brace) expect("{");
        if (static_cast<int>(stack.size()) >= kMaxDepth)
          fail("hierarchy nested deeper than " + std::to_string(kMaxDepth) + " joints");
        if (static_cast<int>(clip_.joints.size()) >= kMaxJoints)
          fail("more than " + std::to_string(kMaxJoints) + " joints");
        BvhJoint joint;
        joint.name = std::string(name);
        joint.parent = stack.empty() ? -1 : stack.back().joint;
        if (!stack.empty()) stack.back().has_children = true;
        clip_.joints.push_back(std::move(joint));
        stack.push_back({static_cast<int>(clip_.joints.size()) - 1});
      } else if (token == "OFFSET") {
        if (stack.empty()) fail("OFFSET outside any joint");
        Open& open = stack.back();
        if (open.has_offset || open.has_children) fail("OFFSET repeated or after a child joint");
        clip_.joints[open.joint].offset = vector3("an OFFSET value");
        open.has_offset = true;
      } else if (token == "CHANNELS") {
        if (stack.empty()) fail("CHANNELS outside any joint");
        Open& open = stack.back();
        if (open.has_channels || open.has_children) fail("CHANNELS repeated or after a child joint");
        const double n = number(next_token(), "a channel count");
        if (n != std::floor(n) || n < 0 || n > 6) fail("channel count must be 0 to 6");
        BvhJoint& joint = clip_.joints[open.joint];
        joint.first_channel = channels;
        for (int i = 0; i < static_cast<int>(n); ++i) {
          const std::string_view name = next_token();
          const auto it = std::find_if(kChannelNames.begin(), kChannelNames.end(),
                                       [&](const char* c) { return name == c; });
          if (it == kChannelNames.end())
            fail("unknown channel " + quoted(name) + " (expected X/Y/Z position/rotation)");
          const auto channel = static_cast<BvhChannel>(it - kChannelNames.begin());
          if (std::find(joint.channels.begin(), joint.channels.end(), channel) != joint.channels.end())
            fail("channel " + quoted(name) + " repeated on joint '" + joint.name + "'");
          joint.channels.push_back(channel);
        }
        channels += static_cast<int>(n);
        open.has_channels = true;
      } else if (token == "End") {
        expect("Site");
        if (stack.empty()) fail("End Site outside any joint");
        BvhJoint& joint = clip_.joints[stack.back().joint];
        if (joint.has_end_site) fail("second End Site on joint '" + joint.name + "'");
        expect("{");
        expect("OFFSET");
        joint.end_site = vector3("an End Site OFFSET value");
        joint.has_end_site = true;
        expect("}");
      } else if (token == "}") {
        if (stack.empty()) fail("'}' without a matching joint");
        if (!stack.back().has_offset) fail("joint '" + clip_.joints[stack.back().joint].name + "' has no OFFSET");
        stack.pop_back();
      } else if (token == "MOTION") {
        if (!stack.empty())
          fail("MOTION inside joint '" + clip_.joints[stack.back().joint].name + "' (missing '}')");
        if (clip_.joints.empty()) fail("MOTION before any ROOT");
        break;
      } else {
        fail("unexpected " + quoted(token) + " in the hierarchy");
      }
    }
    if (channels == 0) fail("the hierarchy declares no CHANNELS");
  }

  // "Frames:" or "Frames" ":" or "Frames:328": returns the value token.
  std::string_view labelled(std::string_view label) {
    std::string_view token = next_token();
    if (token.substr(0, label.size()) != label)
      fail("expected '" + std::string(label) + ":' but found " +
           (token.empty() ? std::string("the end of the file") : quoted(token)));
    token.remove_prefix(label.size());
    if (token.empty()) {
      token = next_token();
      if (token.substr(0, 1) != ":") fail("expected ':' after '" + std::string(label) + "'");
    }
    if (token.substr(0, 1) != ":") fail("expected ':' after '" + std::string(label) + "'");
    token.remove_prefix(1);
    return token.empty() ? next_token() : token;
  }

  void read_motion() {
    const int channels = [&] {
      int n = 0;
      for (const BvhJoint& j : clip_.joints) n += static_cast<int>(j.channels.size());
      return n;
    }();
    const std::string_view frames_token = labelled("Frames");
    int64_t frames = 0;
    const auto [end, ec] =
        std::from_chars(frames_token.data(), frames_token.data() + frames_token.size(), frames);
    if (ec != std::errc() || end != frames_token.data() + frames_token.size())
      fail("expected a whole number of frames but found " + quoted(frames_token));
    if (frames <= 0) fail("Frames must be positive, found " + std::to_string(frames));
    // Each value takes at least two bytes (digit and separator): reject counts the file cannot hold
    // before allocating anything.
    const int64_t max_values = static_cast<int64_t>(text_.size() - pos_) / 2 + 1;
    if (frames > max_values / channels)
      fail("Frames: " + std::to_string(frames) + " needs " + std::to_string(channels) +
           " values per frame, more than the " + std::to_string(text_.size() - pos_) +
           " remaining bytes can hold (truncated file or wrong frame count)");
    {
      const std::string_view label = next_token();
      if (label != "Frame") fail("expected 'Frame Time:' but found " + quoted(label));
    }
    const double frame_time = number(labelled("Time"), "a frame time");
    if (frame_time <= 0) fail("Frame Time must be positive");
    clip_.frames = frames;
    clip_.frame_time = frame_time;
    clip_.motion.resize(frames, channels);
    if (!rest_of_line().empty()) fail("unexpected text after the frame time");
    for (int64_t f = 0; f < frames; ++f) {
      skip_blank_lines();
      token_line_ = line_;
      if (pos_ >= text_.size())
        fail("the file ends after " + std::to_string(f) + " of " + std::to_string(frames) + " frames");
      read_frame(f, channels);
    }
    skip_space();
    token_line_ = line_;
    if (pos_ < text_.size())
      fail("more motion data than 'Frames: " + std::to_string(frames) + "' declares");
  }

  void skip_blank_lines() {
    for (;;) {
      size_t p = pos_;
      while (p < text_.size() && text_[p] != '\n' && space(text_[p])) ++p;
      if (p < text_.size() && text_[p] == '\n') {
        pos_ = p + 1;
        ++line_;
      } else {
        pos_ = p;
        return;
      }
    }
  }

  void read_frame(int64_t f, int channels) {
    token_line_ = line_;
    int count = 0;
    for (;;) {
      while (pos_ < text_.size() && text_[pos_] != '\n' && space(text_[pos_])) ++pos_;
      if (pos_ >= text_.size() || text_[pos_] == '\n') break;
      const size_t begin = pos_;
      while (pos_ < text_.size() && !space(text_[pos_])) ++pos_;
      const std::string_view token = std::string_view(text_).substr(begin, pos_ - begin);
      if (count >= channels) fail("frame " + std::to_string(f + 1) + " has more than the " +
                                  std::to_string(channels) + " values the hierarchy declares");
      clip_.motion(f, count++) = number(token, "a channel value");
    }
    if (count != channels)
      fail("frame " + std::to_string(f + 1) + " has " + std::to_string(count) + " values but the hierarchy declares " +
           std::to_string(channels) + " channels");
    if (pos_ < text_.size()) {
      ++pos_;
      ++line_;
    }
  }

  const std::string& text_;
  const std::string& source_;
  size_t pos_ = 0;
  int64_t line_ = 1;
  int64_t token_line_ = 1;
  BvhClip clip_;
};

void append_number(std::string& out, double v) {
  char buf[32];
  const auto result = std::to_chars(buf, buf + sizeof buf, v);
  out.append(buf, result.ptr);
}

void append_vector(std::string& out, const Eigen::Vector3d& v) {
  for (int i = 0; i < 3; ++i) {
    out += ' ';
    append_number(out, v[i]);
  }
}

std::vector<std::vector<int>> children_of(const BvhClip& clip) {
  std::vector<std::vector<int>> children(clip.joints.size());
  for (size_t j = 0; j < clip.joints.size(); ++j)
    if (clip.joints[j].parent >= 0) children[clip.joints[j].parent].push_back(static_cast<int>(j));
  return children;
}

void check_clip(const BvhClip& clip) {
  const int channels = clip.num_channels();
  for (size_t j = 0; j < clip.joints.size(); ++j) {
    const BvhJoint& joint = clip.joints[j];
    if (joint.parent >= static_cast<int>(j))
      throw std::invalid_argument("BVH joint '" + joint.name + "' comes before its parent");
    if (joint.first_channel < 0 || joint.first_channel + static_cast<int>(joint.channels.size()) > channels)
      throw std::invalid_argument("BVH joint '" + joint.name + "' has channels outside the motion matrix");
  }
  if (clip.motion.rows() != clip.frames || clip.motion.cols() != channels)
    throw std::invalid_argument("BVH motion matrix is " + std::to_string(clip.motion.rows()) + " x " +
                                std::to_string(clip.motion.cols()) + ", expected frames x channels = " +
                                std::to_string(clip.frames) + " x " + std::to_string(channels));
}

Eigen::Matrix3d local_rotation(const BvhJoint& joint, const Eigen::MatrixXd& motion, int64_t f) {
  Eigen::Matrix3d r = Eigen::Matrix3d::Identity();
  for (size_t c = 0; c < joint.channels.size(); ++c) {
    if (!is_rotation(joint.channels[c])) continue;
    const double angle = motion(f, joint.first_channel + static_cast<int>(c)) * kPi / 180.0;
    r = r * Eigen::AngleAxisd(angle, Eigen::Vector3d::Unit(channel_axis(joint.channels[c]))).toRotationMatrix();
  }
  return r;
}

// Joint (and End Site) world positions, frames x (3 * joints).
void forward_kinematics(const BvhClip& clip, Eigen::MatrixXd* joints, Eigen::MatrixXd* end_sites) {
  check_clip(clip);
  const int n = static_cast<int>(clip.joints.size());
  if (joints) joints->resize(clip.frames, 3 * n);
  if (end_sites) end_sites->resize(clip.frames, 3 * n);
  std::vector<Eigen::Matrix3d> rotation(n);
  std::vector<Eigen::Vector3d> position(n);
  for (int64_t f = 0; f < clip.frames; ++f) {
    for (int j = 0; j < n; ++j) {
      const BvhJoint& joint = clip.joints[j];
      Eigen::Vector3d t = joint.offset;
      for (size_t c = 0; c < joint.channels.size(); ++c)
        if (!is_rotation(joint.channels[c]))
          t[channel_axis(joint.channels[c])] = clip.motion(f, joint.first_channel + static_cast<int>(c));
      const Eigen::Matrix3d r = local_rotation(joint, clip.motion, f);
      if (joint.parent < 0) {
        rotation[j] = r;
        position[j] = t;
      } else {
        rotation[j] = rotation[joint.parent] * r;
        position[j] = position[joint.parent] + rotation[joint.parent] * t;
      }
      if (joints) joints->block<1, 3>(f, 3 * j) = position[j].transpose();
      if (end_sites)
        end_sites->block<1, 3>(f, 3 * j) =
            (joint.has_end_site ? Eigen::Vector3d(position[j] + rotation[j] * joint.end_site) : position[j])
                .transpose();
    }
  }
}

}  // namespace

int BvhClip::num_channels() const {
  int n = 0;
  for (const BvhJoint& j : joints) n += static_cast<int>(j.channels.size());
  return n;
}

int BvhClip::find_joint(const std::string& name) const {
  for (size_t j = 0; j < joints.size(); ++j)
    if (joints[j].name == name) return static_cast<int>(j);
  return -1;
}

BvhClip parse_bvh(const std::string& text, const std::string& source_name) {
  return BvhReader(text, source_name).read();
}

BvhClip read_bvh(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error("cannot open BVH file " + path);
  std::ostringstream buffer;
  buffer << in.rdbuf();
  return parse_bvh(buffer.str(), path);
}

std::string format_bvh(const BvhClip& clip) {
  check_clip(clip);
  std::string out = "HIERARCHY\n";
  const auto children = children_of(clip);
  std::vector<int> order;  // joints in written (depth-first) order: their channels' column order
  std::function<void(int, int)> write_joint = [&](int j, int depth) {
    const BvhJoint& joint = clip.joints[j];
    const std::string indent(2 * depth, ' ');
    out += indent + (joint.parent < 0 ? "ROOT " : "JOINT ") + joint.name + "\n" + indent + "{\n";
    out += indent + "  OFFSET";
    append_vector(out, joint.offset);
    out += "\n";
    if (!joint.channels.empty()) {
      out += indent + "  CHANNELS " + std::to_string(joint.channels.size());
      for (BvhChannel c : joint.channels) out += std::string(" ") + kChannelNames[static_cast<int>(c)];
      out += "\n";
    }
    order.push_back(j);
    for (int child : children[j]) write_joint(child, depth + 1);
    if (joint.has_end_site) {
      out += indent + "  End Site\n" + indent + "  {\n" + indent + "    OFFSET";
      append_vector(out, joint.end_site);
      out += "\n" + indent + "  }\n";
    }
    out += indent + "}\n";
  };
  for (size_t j = 0; j < clip.joints.size(); ++j)
    if (clip.joints[j].parent < 0) write_joint(static_cast<int>(j), 0);
  out += "MOTION\nFrames: " + std::to_string(clip.frames) + "\nFrame Time: ";
  append_number(out, clip.frame_time);
  out += "\n";
  for (int64_t f = 0; f < clip.frames; ++f) {
    bool first = true;
    for (int j : order) {
      const BvhJoint& joint = clip.joints[j];
      for (size_t c = 0; c < joint.channels.size(); ++c) {
        if (!first) out += ' ';
        first = false;
        append_number(out, clip.motion(f, joint.first_channel + static_cast<int>(c)));
      }
    }
    out += "\n";
  }
  return out;
}

void write_bvh(const std::string& path, const BvhClip& clip) {
  const std::string text = format_bvh(clip);
  std::ofstream out(path, std::ios::binary);
  if (!out) throw std::runtime_error("cannot write BVH file " + path);
  out << text;
  if (!out) throw std::runtime_error("failed writing BVH file " + path);
}

Eigen::MatrixXd world_positions(const BvhClip& clip) {
  Eigen::MatrixXd joints;
  forward_kinematics(clip, &joints, nullptr);
  return joints;
}

Eigen::MatrixXd world_end_sites(const BvhClip& clip) {
  Eigen::MatrixXd ends;
  forward_kinematics(clip, nullptr, &ends);
  return ends;
}

Eigen::MatrixXd local_rotations(const BvhClip& clip) {
  check_clip(clip);
  const int n = static_cast<int>(clip.joints.size());
  Eigen::MatrixXd out(clip.frames, 4 * n);
  for (int j = 0; j < n; ++j) {
    Eigen::Quaterniond previous = Eigen::Quaterniond::Identity();
    for (int64_t f = 0; f < clip.frames; ++f) {
      Eigen::Quaterniond q(local_rotation(clip.joints[j], clip.motion, f));
      q.normalize();
      if (f > 0 && q.dot(previous) < 0) q.coeffs() = -q.coeffs();
      if (f == 0 && q.w() < 0) q.coeffs() = -q.coeffs();
      out.block<1, 4>(f, 4 * j) << q.w(), q.x(), q.y(), q.z();
      previous = q;
    }
  }
  return out;
}

Eigen::MatrixXd unwrapped_motion(const BvhClip& clip) {
  check_clip(clip);
  Eigen::MatrixXd motion = clip.motion;
  for (const BvhJoint& joint : clip.joints)
    for (size_t c = 0; c < joint.channels.size(); ++c) {
      if (!is_rotation(joint.channels[c])) continue;
      const int col = joint.first_channel + static_cast<int>(c);
      for (int64_t f = 1; f < clip.frames; ++f)
        motion(f, col) -= 360.0 * std::round((motion(f, col) - motion(f - 1, col)) / 360.0);
    }
  return motion;
}

int bvh_hips_joint(const BvhClip& clip) {
  if (clip.joints.empty()) throw std::invalid_argument("BVH clip has no joints");
  const auto children = children_of(clip);
  for (size_t j = 0; j < clip.joints.size(); ++j)
    if (children[j].size() > 1) return static_cast<int>(j);
  return 0;
}

BvhAxes detect_axes(const BvhClip& clip) {
  check_clip(clip);
  if (clip.frames <= 0) throw std::invalid_argument("BVH clip has no frames to detect its axes from");
  // Sample a few frames: enough to be robust to one odd pose, cheap on long clips.
  const int64_t samples = std::min<int64_t>(clip.frames, 16);
  BvhClip sampled = clip;
  sampled.frames = samples;
  sampled.motion.resize(samples, clip.motion.cols());
  for (int64_t s = 0; s < samples; ++s)
    sampled.motion.row(s) = clip.motion.row(s * (clip.frames - 1) / std::max<int64_t>(samples - 1, 1));
  const Eigen::MatrixXd world = world_positions(sampled);
  const Eigen::MatrixXd ends = world_end_sites(sampled);
  const int n = static_cast<int>(clip.joints.size());

  // Longest path through the bones of the first sampled pose (position channels included), from the
  // hips down: a joint above the hips (Bandai-Namco's joint_Root on the floor) is joined to it by
  // the travel, not by a bone.
  const int hips = bvh_hips_joint(clip);
  std::vector<bool> body(n, false);
  for (int j = 0; j < n; ++j) body[j] = j == hips || (clip.joints[j].parent >= 0 && body[clip.joints[j].parent]);
  std::vector<double> reach(n, 0.0);  // longest path from a joint down into its subtree
  double longest = 0.0;
  for (int j = n - 1; j >= 0; --j) {
    if (!body[j]) continue;
    const double end = (ends.block<1, 3>(0, 3 * j) - world.block<1, 3>(0, 3 * j)).norm();
    reach[j] = std::max(reach[j], end);
    longest = std::max(longest, reach[j]);
    const int p = clip.joints[j].parent;
    if (j == hips || p < 0) continue;
    const double down = reach[j] + (world.block<1, 3>(0, 3 * j) - world.block<1, 3>(0, 3 * p)).norm();
    longest = std::max(longest, reach[p] + down);  // two branches meeting at p
    reach[p] = std::max(reach[p], down);
  }
  BvhAxes axes;
  double best = 1e300;
  // Metres, centimetres, millimetres, inches, and CMU's ASF unit of 1/0.45 inch that the cgspeed
  // conversions of CMU's motion capture keep.
  for (double unit : {1.0, 0.01, 0.001, 0.0254, 0.0254 / 0.45}) {
    const double misfit = longest > 0 ? std::abs(std::log(longest * unit / 1.7)) : 0.0;
    if (misfit < best) {
      best = misfit;
      axes.metres_per_unit = unit;
    }
  }

  std::array<std::vector<double>, 3> rise;  // per axis: hips above the lowest joint, per frame
  for (int64_t f = 0; f < samples; ++f)
    for (int a = 1; a < 3; ++a) {
      double lowest = 1e300;
      for (int j = 0; j < n; ++j)
        if (body[j]) lowest = std::min({lowest, world(f, 3 * j + a), ends(f, 3 * j + a)});
      rise[a].push_back(world(f, 3 * hips + a) - lowest);
    }
  auto median = [](std::vector<double> v) {
    std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
    return v[v.size() / 2];
  };
  axes.z_up = median(rise[2]) > median(rise[1]);
  return axes;
}

Eigen::MatrixXd to_metres_y_up(const Eigen::MatrixXd& world, const BvhAxes& axes) {
  if (world.cols() % 3 != 0) throw std::invalid_argument("world positions need 3 columns per joint");
  if (!(axes.metres_per_unit > 0) || !std::isfinite(axes.metres_per_unit))
    throw std::invalid_argument("metres_per_unit must be a positive number");
  Eigen::MatrixXd out = world * axes.metres_per_unit;
  if (axes.z_up)
    for (Eigen::Index j = 0; j < world.cols(); j += 3) {
      out.col(j + 1) = world.col(j + 2) * axes.metres_per_unit;
      out.col(j + 2) = -world.col(j + 1) * axes.metres_per_unit;
    }
  return out;
}

}  // namespace moddm
