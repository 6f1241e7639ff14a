#include "motion/asf_amc.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <charconv>
#include <cmath>
#include <fstream>
#include <map>
#include <sstream>
#include <stdexcept>
#include <string_view>

#include "motion/text_util.h"

namespace moddm {
namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kMetresPerInch = 0.0254;
constexpr int kMaxBones = 10000;  // far beyond any skeleton, small enough to bound the work

// The text as numbered lines of whitespace-separated tokens; blank lines and '#' comments dropped.
struct Line {
  int64_t number = 0;
  std::vector<std::string_view> tokens;
};

std::vector<Line> tokenise(const std::string& text) {
  std::vector<Line> lines;
  int64_t number = 0;
  for (size_t pos = 0; pos < text.size();) {
    const size_t end = std::min(text.find('\n', pos), text.size());
    ++number;
    Line line{number, {}};
    for (size_t i = pos; i < end;) {
      while (i < end && std::isspace(static_cast<unsigned char>(text[i]))) ++i;
      const size_t begin = i;
      while (i < end && !std::isspace(static_cast<unsigned char>(text[i]))) ++i;
      if (i > begin) line.tokens.push_back(std::string_view(text).substr(begin, i - begin));
    }
    if (!line.tokens.empty() && line.tokens[0][0] != '#') lines.push_back(std::move(line));
    pos = end + 1;
  }
  return lines;
}

class Parser {
 public:
  Parser(const std::string& text, const std::string& source) : lines_(tokenise(text)), source_(source) {}

 protected:
  [[noreturn]] void fail(int64_t line, const std::string& what) const {
    throw std::runtime_error(source_ + ":" + std::to_string(line) + ": " + what);
  }
  [[noreturn]] void fail_here(const std::string& what) const {
    fail(at_ < lines_.size() ? lines_[at_].number : last_line(), what);
  }
  int64_t last_line() const { return lines_.empty() ? 1 : lines_.back().number; }
  bool done() const { return at_ >= lines_.size(); }
  const Line& line() const { return lines_[at_]; }
  bool at_keyword() const { return !done() && line().tokens[0][0] == ':'; }

  double number(const Line& l, std::string_view token, const std::string& what) const {
    std::string_view digits = token;
    if (digits.size() > 1 && digits[0] == '+') digits.remove_prefix(1);
    double value = 0.0;
    const auto [end, ec] = std::from_chars(digits.data(), digits.data() + digits.size(), value);
    if (ec != std::errc() || end != digits.data() + digits.size())
      fail(l.number, "expected " + what + " but found " + quoted(token));
    return value;
  }
  double finite(const Line& l, std::string_view token, const std::string& what) const {
    const double value = number(l, token, what);
    if (!std::isfinite(value)) fail(l.number, what + " is not finite: " + quoted(token));
    return value;
  }
  // The values after the keyword of `l`, exactly `count` of them.
  std::vector<double> values(const Line& l, size_t count, const std::string& what) const {
    if (l.tokens.size() != count + 1)
      fail(l.number, std::string(l.tokens[0]) + " needs " + std::to_string(count) + " values (" + what + "), found " +
                         std::to_string(l.tokens.size() - 1));
    std::vector<double> v;
    for (size_t i = 1; i <= count; ++i) v.push_back(finite(l, l.tokens[i], what));
    return v;
  }

  std::vector<Line> lines_;
  const std::string& source_;
  size_t at_ = 0;
};

Eigen::Matrix3d axis_rotation(int axis, double degrees) {
  return Eigen::AngleAxisd(degrees * kPi / 180.0, Eigen::Vector3d::Unit(axis)).toRotationMatrix();
}

class AsfReader : Parser {
 public:
  using Parser::Parser;

  AsfSkeleton read() {
    skeleton_.bones.emplace_back().name = "root";
    double length_unit = 1.0;  // Acclaim's default: lengths in inches
    bool have_root = false, have_hierarchy = false;
    std::vector<int64_t> bone_lines{0};
    while (!done()) {
      if (!at_keyword()) fail_here("expected a section such as :units, :root, :bonedata or :hierarchy but found " +
                                   quoted(line().tokens[0]));
      const std::string section = lower(line().tokens[0]);
      ++at_;
      if (section == ":version" || section == ":name") {
        continue;
      } else if (section == ":documentation") {
        while (!done() && !at_keyword()) ++at_;
      } else if (section == ":units") {
        for (; !done() && !at_keyword(); ++at_) {
          const std::string key = lower(line().tokens[0]);
          if (key == "length") {
            length_unit = values(line(), 1, "the length unit")[0];
            if (!(length_unit > 0)) fail_here("the length unit must be positive");
          } else if (key == "angle") {
            if (line().tokens.size() != 2 || (lower(line().tokens[1]) != "deg" && lower(line().tokens[1]) != "rad"))
              fail_here("angle must be 'deg' or 'rad'");
            skeleton_.degrees = lower(line().tokens[1]) == "deg";
          } else if (key == "mass") {
            values(line(), 1, "the mass unit");  // mass plays no part in the motion
          } else {
            fail_here("unknown unit " + quoted(line().tokens[0]) + " (expected mass, length or angle)");
          }
        }
      } else if (section == ":root") {
        read_root();
        have_root = true;
      } else if (section == ":bonedata") {
        while (!done() && !at_keyword()) {
          bone_lines.push_back(line().number);
          read_bone();
        }
      } else if (section == ":hierarchy") {
        read_hierarchy();
        have_hierarchy = true;
      } else {
        fail(lines_[at_ - 1].number, "unknown section " + quoted(section) +
                                         " (expected :version, :name, :units, :documentation, :root, :bonedata or "
                                         ":hierarchy)");
      }
    }
    if (!have_root) fail(last_line(), "no :root section; an ASF file needs one with 'order' and 'axis'");
    if (!have_hierarchy)
      fail(last_line(), "no :hierarchy section; an ASF file needs one listing each bone's parent");
    // Metres per unit: CMU's `length 0.45` means lengths are in inches times 0.45, so one unit is
    // 1/0.45 inch (5.64 cm) and a subject's bones sum to a height of about 1.7 m.
    skeleton_.metres_per_unit = kMetresPerInch / length_unit;
    order_bones(bone_lines);
    int column = 0;
    for (AsfBone& bone : skeleton_.bones) {
      bone.first_value = column;
      column += static_cast<int>(bone.dof.size());
    }
    return std::move(skeleton_);
  }

 private:
  // `axis ax ay az XYZ` or the root's `orientation` with `axis XYZ`: C with the first-named axis applied first.
  static Eigen::Matrix3d frame(const Eigen::Vector3d& angles, const std::string& order) {
    Eigen::Matrix3d c = Eigen::Matrix3d::Identity();
    for (char a : order) c = axis_rotation(a - 'x', angles[a - 'x']) * c;
    return c;
  }
  std::string axis_order(const Line& l, std::string_view token) const {
    std::string order = lower(token);
    std::string sorted = order;
    std::sort(sorted.begin(), sorted.end());
    if (sorted != "xyz") fail(l.number, "axis order " + quoted(token) + " must name X, Y and Z once each, e.g. XYZ");
    return order;
  }
  double to_degrees(double angle) const { return skeleton_.degrees ? angle : angle * 180.0 / kPi; }

  void read_root() {
    AsfBone& root = skeleton_.bones[0];
    Eigen::Vector3d orientation = Eigen::Vector3d::Zero();
    std::string order;
    bool have_order = false;
    for (; !done() && !at_keyword(); ++at_) {
      const Line& l = line();
      const std::string key = lower(l.tokens[0]);
      if (key == "order") {
        root.dof.clear();
        for (size_t i = 1; i < l.tokens.size(); ++i) {
          const std::string t = lower(l.tokens[i]);
          const char* names[6] = {"tx", "ty", "tz", "rx", "ry", "rz"};
          const auto it = std::find_if(names, names + 6, [&](const char* n) { return t == n; });
          if (it == names + 6) fail(l.number, "unknown root channel " + quoted(l.tokens[i]) + " (expected TX TY TZ RX RY RZ)");
          const int code = static_cast<int>(it - names);
          if (std::find(root.dof.begin(), root.dof.end(), code) != root.dof.end())
            fail(l.number, "root channel " + quoted(l.tokens[i]) + " repeated");
          root.dof.push_back(code);
        }
        have_order = true;
      } else if (key == "axis") {
        if (l.tokens.size() != 2) fail(l.number, "root axis needs one order such as XYZ");
        order = axis_order(l, l.tokens[1]);
      } else if (key == "orientation") {
        const auto v = values(l, 3, "the root orientation");
        orientation = Eigen::Vector3d(to_degrees(v[0]), to_degrees(v[1]), to_degrees(v[2]));
      } else if (key == "position") {
        values(l, 3, "the root position");  // the rest position, which the fully specified AMC values replace
      } else {
        fail(l.number, "unknown root field " + quoted(l.tokens[0]) + " (expected order, axis, position, orientation)");
      }
    }
    if (!have_order) fail_here("the :root section has no 'order' line (e.g. order TX TY TZ RX RY RZ)");
    if (order.empty()) fail_here("the :root section has no 'axis' line (e.g. axis XYZ)");
    root.axis = frame(orientation, order);
  }

  void read_bone() {
    if (lower(line().tokens[0]) != "begin") fail_here("expected 'begin' of a bone but found " + quoted(line().tokens[0]));
    const int64_t begin_line = line().number;
    ++at_;
    if (static_cast<int>(skeleton_.bones.size()) > kMaxBones) fail(begin_line, "more than " + std::to_string(kMaxBones) + " bones");
    AsfBone bone;
    bool have_direction = false, have_length = false, have_axis = false, have_limits = false;
    for (;; ++at_) {
      if (done() || at_keyword()) fail(done() ? last_line() : line().number,
                                       "the bone begun on line " + std::to_string(begin_line) + " has no 'end' (truncated file?)");
      const Line& l = line();
      const std::string key = lower(l.tokens[0]);
      if (key == "end") break;
      if (key == "id" || key == "bodymass" || key == "cofmass") {
        values(l, 1, key);  // identification and mass play no part in the motion
      } else if (key == "name") {
        if (l.tokens.size() != 2) fail(l.number, "a bone name is one word");
        bone.name = std::string(l.tokens[1]);
      } else if (key == "direction") {
        const auto v = values(l, 3, "the bone direction");
        bone.direction = Eigen::Vector3d(v[0], v[1], v[2]);
        const double norm = bone.direction.norm();
        if (!(norm > 1e-9)) fail(l.number, "the bone direction is a zero vector");
        bone.direction /= norm;
        have_direction = true;
      } else if (key == "length") {
        bone.length = values(l, 1, "the bone length")[0];
        if (bone.length < 0) fail(l.number, "the bone length is negative");
        have_length = true;
      } else if (key == "axis") {
        if (l.tokens.size() != 5) fail(l.number, "axis needs three angles and an order, e.g. 'axis 0 0 20 XYZ'");
        Eigen::Vector3d angles;
        for (int i = 0; i < 3; ++i) angles[i] = to_degrees(finite(l, l.tokens[i + 1], "an axis angle"));
        bone.axis = frame(angles, axis_order(l, l.tokens[4]));
        have_axis = true;
      } else if (key == "dof") {
        if (have_limits) fail(l.number, "dof after limits; the limits are given per dof");
        for (size_t i = 1; i < l.tokens.size(); ++i) {
          const std::string t = lower(l.tokens[i]);
          if (t != "rx" && t != "ry" && t != "rz")
            fail(l.number, "dof " + quoted(l.tokens[i]) + " is not supported (only rotations rx, ry, rz)");
          const int code = 3 + (t[1] - 'x');
          if (std::find(bone.dof.begin(), bone.dof.end(), code) != bone.dof.end())
            fail(l.number, "dof " + quoted(l.tokens[i]) + " repeated");
          bone.dof.push_back(code);
        }
      } else if (key == "limits") {
        read_limits(bone.dof.size());
        have_limits = true;
      } else {
        fail(l.number, "unknown bone field " + quoted(l.tokens[0]) +
                           " (expected id, name, direction, length, axis, dof, limits or end)");
      }
    }
    ++at_;  // past 'end'
    if (bone.name.empty()) fail(begin_line, "bone without a name");
    if (!have_direction || !have_length || !have_axis)
      fail(begin_line, "bone '" + bone.name + "' needs direction, length and axis");
    if (!index_.emplace(lower(bone.name), static_cast<int>(skeleton_.bones.size())).second)
      fail(begin_line, "bone '" + bone.name + "' defined twice");
    skeleton_.bones.push_back(std::move(bone));
  }

  // One (min max) pair per dof, possibly over several lines; limits do not constrain the motion read.
  void read_limits(size_t dof) {
    const int64_t first = line().number;
    size_t count = 0;
    for (size_t token = 1;; token = 0) {
      for (; token < line().tokens.size(); ++token) {
        std::string_view t = line().tokens[token];
        while (!t.empty() && t.front() == '(') t.remove_prefix(1);
        while (!t.empty() && t.back() == ')') t.remove_suffix(1);
        if (t.empty()) continue;
        number(line(), t, "a limit");
        ++count;
      }
      if (count >= 2 * dof) break;
      ++at_;
      if (done() || at_keyword() || std::isalpha(static_cast<unsigned char>(line().tokens[0][0])))
        fail(first, "limits need " + std::to_string(2 * dof) + " values (a pair per dof), found " + std::to_string(count));
    }
    if (count != 2 * dof)
      fail(first, "limits need " + std::to_string(2 * dof) + " values (a pair per dof), found " + std::to_string(count));
  }

  void read_hierarchy() {
    if (done() || lower(line().tokens[0]) != "begin") fail_here(":hierarchy must start with 'begin'");
    ++at_;
    for (;; ++at_) {
      if (done() || at_keyword()) fail_here(":hierarchy has no 'end' (truncated file?)");
      const Line& l = line();
      if (lower(l.tokens[0]) == "end") break;
      const int parent = bone_named(l, l.tokens[0]);
      for (size_t i = 1; i < l.tokens.size(); ++i) {
        const int child = bone_named(l, l.tokens[i]);
        if (child == 0) fail(l.number, "the root cannot be a child");
        AsfBone& bone = skeleton_.bones[child];
        if (bone.parent >= 0) fail(l.number, "bone '" + bone.name + "' has a second parent");
        bone.parent = parent;
      }
    }
    ++at_;
  }

  int bone_named(const Line& l, std::string_view name) const {
    const auto it = index_.find(lower(name));
    if (it != index_.end()) return it->second;
    fail(l.number, ":hierarchy names " + quoted(name) + ", which no :bonedata entry defines");
  }

  // Parents before children (depth first from the root, children in hierarchy order); every bone reachable.
  void order_bones(const std::vector<int64_t>& bone_lines) {
    const std::vector<AsfBone> bones = std::move(skeleton_.bones);
    std::vector<std::vector<int>> children(bones.size());
    for (size_t b = 1; b < bones.size(); ++b)
      if (bones[b].parent >= 0) children[bones[b].parent].push_back(static_cast<int>(b));
    std::vector<int> order, index(bones.size(), -1), stack{0};
    while (!stack.empty()) {
      const int b = stack.back();
      stack.pop_back();
      index[b] = static_cast<int>(order.size());
      order.push_back(b);
      for (auto c = children[b].rbegin(); c != children[b].rend(); ++c) stack.push_back(*c);
    }
    for (size_t b = 1; b < bones.size(); ++b)
      if (index[b] < 0)
        fail(bone_lines[b], "bone '" + bones[b].name + "' is not connected to the root in :hierarchy");
    skeleton_.bones.clear();
    for (int b : order) {
      skeleton_.bones.push_back(bones[b]);
      if (b != 0) skeleton_.bones.back().parent = index[bones[b].parent];
    }
  }

  AsfSkeleton skeleton_;
  std::map<std::string, int> index_{{"root", 0}};  // lower-case bone name -> index in :bonedata order
};

class AmcReader : Parser {
 public:
  AmcReader(const std::string& text, const std::string& source, const AsfSkeleton& skeleton)
      : Parser(text, source), skeleton_(skeleton) {}

  AmcMotion read() {
    bool fully_specified = false;
    bool degrees = skeleton_.degrees;
    for (; at_keyword(); ++at_) {
      const std::string key = lower(line().tokens[0]);
      if (key == ":fully-specified") fully_specified = true;
      else if (key == ":degrees") degrees = true;
      else if (key == ":radians") degrees = false;
      else fail_here("unknown keyword " + quoted(line().tokens[0]) + " (expected :FULLY-SPECIFIED, :DEGREES or :RADIANS)");
    }
    if (!fully_specified)
      fail(done() ? last_line() : line().number,
           "no :FULLY-SPECIFIED line before the frames; only fully specified AMC files are supported");
    const int width = skeleton_.num_values();
    std::map<std::string, int> bone_of;
    for (size_t b = 0; b < skeleton_.bones.size(); ++b) bone_of[lower(skeleton_.bones[b].name)] = static_cast<int>(b);
    std::vector<double> data;
    AmcMotion motion;
    int64_t frames = 0;
    while (!done()) {
      const Line& header = line();
      int64_t number = 0;
      const std::string_view token = header.tokens[0];
      const auto [end, ec] = std::from_chars(token.data(), token.data() + token.size(), number);
      if (ec != std::errc() || end != token.data() + token.size() || header.tokens.size() != 1)
        fail(header.number, "expected a frame number but found " + quoted(token) +
                                (frames == 0 ? " (or the keywords must come before the first frame)" : ""));
      if (frames == 0) motion.first_frame_number = number;
      else if (number != motion.first_frame_number + frames)
        fail(header.number, "frame " + std::to_string(number) + " follows frame " +
                                std::to_string(motion.first_frame_number + frames - 1) +
                                "; frame numbers must count up by one");
      ++at_;
      data.resize(data.size() + width, std::nan(""));
      double* row = data.data() + frames * width;
      std::vector<bool> seen(skeleton_.bones.size(), false);
      for (; !done() && !std::isdigit(static_cast<unsigned char>(line().tokens[0][0])); ++at_) {
        const Line& l = line();
        const auto it = bone_of.find(lower(l.tokens[0]));
        if (it == bone_of.end())
          fail(l.number, "bone " + quoted(l.tokens[0]) + " is not in the skeleton; use the ASF file this motion was captured with");
        const AsfBone& bone = skeleton_.bones[it->second];
        if (seen[it->second]) fail(l.number, "bone '" + bone.name + "' given twice in frame " + std::to_string(number));
        seen[it->second] = true;
        if (l.tokens.size() - 1 != bone.dof.size())
          fail(l.number, "bone '" + bone.name + "' has " + std::to_string(l.tokens.size() - 1) + " values but its ASF dof lists " +
                             std::to_string(bone.dof.size()) + "; the AMC and ASF files do not match");
        for (size_t d = 0; d < bone.dof.size(); ++d) {
          const double v = finite(l, l.tokens[d + 1], "a value of bone '" + bone.name + "'");
          row[bone.first_value + d] = bone.dof[d] >= 3 && !degrees ? v * 180.0 / kPi : v;
        }
      }
      for (size_t b = 0; b < skeleton_.bones.size(); ++b)
        if (!seen[b] && !skeleton_.bones[b].dof.empty())
          fail(done() ? last_line() : line().number,
               "frame " + std::to_string(number) + " has no values for bone '" + skeleton_.bones[b].name +
                   "' (truncated file?)");
      ++frames;
    }
    if (frames == 0) fail(last_line(), "no frames; an AMC file lists a frame number, then one line per bone");
    motion.values = Eigen::Map<Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(data.data(), frames, width);
    return motion;
  }

 private:
  const AsfSkeleton& skeleton_;
};

std::string read_text(const std::string& path, const char* what) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error(std::string("cannot open ") + what + " file " + path);
  std::ostringstream buffer;
  buffer << in.rdbuf();
  return buffer.str();
}

// Angles (a, b, c) in degrees with r = Rz(a) * Ry(b) * Rx(c), b in [-90, 90].
Eigen::Vector3d euler_zyx(const Eigen::Matrix3d& r) {
  const double b = std::asin(std::clamp(-r(2, 0), -1.0, 1.0));
  double a, c;
  if (std::abs(r(2, 0)) < 1.0 - 1e-12) {
    a = std::atan2(r(1, 0), r(0, 0));
    c = std::atan2(r(2, 1), r(2, 2));
  } else {  // gimbal lock: only a - c (or a + c) is defined; put it all in a
    a = std::atan2(-r(0, 1), r(1, 1));
    c = 0.0;
  }
  return Eigen::Vector3d(a, b, c) * 180.0 / kPi;
}

}  // namespace

int AsfSkeleton::num_values() const {
  int n = 0;
  for (const AsfBone& b : bones) n += static_cast<int>(b.dof.size());
  return n;
}

AsfSkeleton parse_asf(const std::string& text, const std::string& source_name) {
  return AsfReader(text, source_name).read();
}

AsfSkeleton read_asf(const std::string& path) { return parse_asf(read_text(path, "ASF"), path); }

AmcMotion parse_amc(const std::string& text, const std::string& source_name, const AsfSkeleton& skeleton) {
  return AmcReader(text, source_name, skeleton).read();
}

AmcMotion read_amc(const std::string& path, const AsfSkeleton& skeleton) {
  return parse_amc(read_text(path, "AMC"), path, skeleton);
}

BvhClip amc_to_bvh(const AsfSkeleton& skeleton, const AmcMotion& motion, double fps) {
  if (!(fps > 0) || !std::isfinite(fps)) throw std::invalid_argument("the AMC frame rate must be a positive number");
  if (skeleton.bones.empty()) throw std::invalid_argument("the ASF skeleton has no bones");
  if (motion.values.cols() != skeleton.num_values())
    throw std::invalid_argument("the AMC motion has " + std::to_string(motion.values.cols()) +
                                " values per frame but the ASF skeleton needs " + std::to_string(skeleton.num_values()));
  const double cm = skeleton.metres_per_unit * 100.0;
  const int n = static_cast<int>(skeleton.bones.size());
  std::vector<bool> has_child(n, false);
  for (const AsfBone& b : skeleton.bones)
    if (b.parent >= 0) has_child[b.parent] = true;
  BvhClip clip;
  clip.frames = motion.values.rows();
  clip.frame_time = 1.0 / fps;
  int channels = 0;
  for (int b = 0; b < n; ++b) {
    const AsfBone& bone = skeleton.bones[b];
    BvhJoint joint;
    joint.name = bone.name;
    joint.parent = bone.parent;
    // A bone starts at its parent's tail; the root has no length, so its children start at it.
    if (bone.parent >= 0) joint.offset = skeleton.bones[bone.parent].direction * skeleton.bones[bone.parent].length * cm;
    if (b == 0) joint.channels = {BvhChannel::Xposition, BvhChannel::Yposition, BvhChannel::Zposition};
    if (b == 0 || !bone.dof.empty())
      joint.channels.insert(joint.channels.end(), {BvhChannel::Zrotation, BvhChannel::Yrotation, BvhChannel::Xrotation});
    joint.first_channel = channels;
    channels += static_cast<int>(joint.channels.size());
    if (!has_child[b] && b != 0) {
      joint.has_end_site = true;
      joint.end_site = bone.direction * bone.length * cm;
    }
    clip.joints.push_back(joint);
  }
  clip.motion.resize(clip.frames, channels);
  for (int64_t f = 0; f < clip.frames; ++f) {
    for (int b = 0; b < n; ++b) {
      const AsfBone& bone = skeleton.bones[b];
      const BvhJoint& joint = clip.joints[b];
      if (joint.channels.empty()) continue;
      Eigen::Matrix3d m = Eigen::Matrix3d::Identity();
      Eigen::Vector3d translation = Eigen::Vector3d::Zero();
      for (size_t d = 0; d < bone.dof.size(); ++d) {
        const double v = motion.values(f, bone.first_value + static_cast<int>(d));
        if (bone.dof[d] < 3) translation[bone.dof[d]] = v * cm;
        else m = axis_rotation(bone.dof[d] - 3, v) * m;  // the first-listed dof is applied first
      }
      const Eigen::Vector3d zyx = euler_zyx(bone.axis * m * bone.axis.transpose());
      int c = joint.first_channel;
      if (b == 0)
        for (int a = 0; a < 3; ++a) clip.motion(f, c++) = translation[a];
      for (int a = 0; a < 3; ++a) clip.motion(f, c++) = zyx[a];
    }
  }
  clip.motion = unwrapped_motion(clip);
  return clip;
}

}  // namespace moddm
