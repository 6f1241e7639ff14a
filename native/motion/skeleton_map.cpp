#include "motion/skeleton_map.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <optional>
#include <sstream>
#include <stdexcept>

#include "motion/text_util.h"

namespace moddm {
namespace {

namespace fs = std::filesystem;

// What may provide one SMPL joint, in order of preference.
struct Candidates {
  std::vector<int> joints;       // BVH joints
  std::vector<int> end_site_of;  // BVH joints whose End Site is used
  int from = -1, to = -1;        // SMPL joints to interpolate between
  double t = 0.0;
};

int smpl_index(const std::string& name) {
  const auto& names = Skeleton::joint_names();
  const auto it = std::find(names.begin(), names.end(), name);
  return it == names.end() ? -1 : static_cast<int>(it - names.begin());
}

// Joint name without a namespace such as "mixamorig:" or a path such as "Armature|".
std::string without_namespace(const std::string& name) {
  const size_t cut = name.find_last_of(":|");
  return cut == std::string::npos ? name : name.substr(cut + 1);
}

// Resolves candidates into sources; throws listing the SMPL joints nothing provides.
SkeletonMapping resolve(const BvhClip& clip, const std::array<Candidates, kNumJoints>& candidates,
                        const std::string& name) {
  SkeletonMapping mapping;
  mapping.name = name;
  std::array<bool, kNumJoints> done{};
  for (int s = 0; s < kNumJoints; ++s) {
    const Candidates& c = candidates[s];
    if (!c.joints.empty()) {
      mapping.sources[s] = {SmplSource::Kind::Joint, c.joints.front(), -1, -1, 0.0};
      done[s] = true;
      continue;
    }
    for (int j : c.end_site_of)
      if (clip.joints[j].has_end_site) {
        mapping.sources[s] = {SmplSource::Kind::EndSite, j, -1, -1, 0.0};
        done[s] = true;
        break;
      }
  }
  for (bool progress = true; progress;) {  // interpolations may build on interpolations
    progress = false;
    for (int s = 0; s < kNumJoints; ++s) {
      const Candidates& c = candidates[s];
      if (done[s] || c.from < 0 || !done[c.from] || !done[c.to]) continue;
      mapping.sources[s] = {SmplSource::Kind::Between, -1, c.from, c.to, c.t};
      done[s] = progress = true;
    }
  }
  std::string missing;
  for (int s = 0; s < kNumJoints; ++s)
    if (!done[s]) missing += (missing.empty() ? "" : ", ") + Skeleton::joint_names()[s];
  if (!missing.empty()) {
    std::string joints;
    for (const BvhJoint& j : clip.joints) joints += (joints.empty() ? "" : ", ") + j.name;
    throw std::runtime_error("skeleton mapping '" + name + "' cannot provide the SMPL joints " + missing +
                             " from the BVH joints " + joints +
                             "; choose another preset or add one in native/data/presets");
  }
  return mapping;
}

fs::path data_dir() {
  if (const char* env = std::getenv("MODDM_DATA_DIR"); env && *env) return env;
  return MODDM_DATA_DIR;
}

std::string joint_list() {
  std::string out;
  for (const std::string& n : Skeleton::joint_names()) out += (out.empty() ? "" : ", ") + n;
  return out;
}

// Throws naming the keys of `object` not in `known`.
void only_keys(const nlohmann::json& object, std::initializer_list<const char*> known, const std::string& where) {
  // Not a structured binding: a lambda cannot capture one before C++20 (clang refuses it).
  for (const auto& item : object.items())
    if (std::none_of(known.begin(), known.end(), [&](const char* k) { return item.key() == k; })) {
      std::string list;
      for (const char* k : known) list += (list.empty() ? "" : ", ") + std::string(k);
      throw std::runtime_error(where + ": unknown key '" + item.key() + "' (known: " + list + ")");
    }
}

std::vector<std::string> names_at(const nlohmann::json& entry, const char* key, const std::string& where) {
  if (!entry.contains(key)) return {};
  const nlohmann::json& v = entry.at(key);
  if (!v.is_array() || !std::all_of(v.begin(), v.end(), [](const nlohmann::json& n) { return n.is_string(); }))
    throw std::runtime_error(where + "." + key + " must be a list of names, e.g. [\"Hips\"]");
  return v.get<std::vector<std::string>>();
}

int joint_at(const nlohmann::json& v, const std::string& where) {
  const int s = v.is_string() ? smpl_index(v.get<std::string>()) : -1;
  if (s < 0) throw std::runtime_error(where + " must be one of the joints " + joint_list() + "; got " + v.dump());
  return s;
}

std::string text_at(const nlohmann::json& v, const char* key, const std::string& where) {
  if (!v.contains(key) || !v.at(key).is_string())
    throw std::runtime_error(where + "." + key + " must be a string");
  return v.at(key).get<std::string>();
}

// A BVH joint named `wanted`, compared without case and namespace.
std::optional<int> find_named(const BvhClip& clip, const std::string& wanted) {
  const std::string key = lower(without_namespace(wanted));
  for (size_t j = 0; j < clip.joints.size(); ++j)
    if (lower(without_namespace(clip.joints[j].name)) == key) return static_cast<int>(j);
  return std::nullopt;
}

// ---- automatic mapping by name ----

enum Side { None, Left, Right };

struct NameParts {
  Side side = None;
  std::string base;  // lower-case letters and digits only
};

bool separator(char c) { return c == '_' || c == '.' || c == '-' || c == ' '; }

NameParts split_name(const std::string& raw) {
  std::string s = without_namespace(raw);
  // Rig prefixes followed by a separator: "DEF-", "joint_", "Bip01 ", "mixamorig_", ...
  for (const char* prefix : {"mixamorig", "def", "bip001", "bip01", "joint", "jnt", "bone", "cc_base", "b", "j"}) {
    const std::string p = prefix;
    if (s.size() > p.size() && lower(s.substr(0, p.size())) == p && separator(s[p.size()])) {
      s = s.substr(p.size());
      break;
    }
  }
  while (!s.empty() && separator(s.front())) s.erase(s.begin());
  while (!s.empty() && separator(s.back())) s.pop_back();
  NameParts parts;
  const std::string l = lower(s);
  const bool has_lower = std::any_of(s.begin(), s.end(), [](char c) { return std::islower(static_cast<unsigned char>(c)); });
  auto side_of = [](char c) { return (c == 'l' || c == 'L') ? Left : Right; };
  if (l.rfind("left", 0) == 0) {
    parts.side = Left;
    s = s.substr(4);
  } else if (l.rfind("right", 0) == 0) {
    parts.side = Right;
    s = s.substr(5);
  } else if (s.size() > 1 && (l[0] == 'l' || l[0] == 'r') &&
             (separator(s[1]) || (has_lower && std::isupper(static_cast<unsigned char>(s[1]))))) {
    parts.side = side_of(s[0]);  // "lThigh", "L_Hand", "l thigh"
    s = s.substr(1);
  } else if (l.size() > 5 && l.compare(l.size() - 4, 4, "left") == 0) {
    parts.side = Left;
    s = s.substr(0, s.size() - 4);
  } else if (l.size() > 6 && l.compare(l.size() - 5, 5, "right") == 0) {
    parts.side = Right;
    s = s.substr(0, s.size() - 5);
  } else if (s.size() > 2 && (l.back() == 'l' || l.back() == 'r') &&
             (separator(s[s.size() - 2]) ||
              (std::isupper(static_cast<unsigned char>(s.back())) &&
               std::islower(static_cast<unsigned char>(s[s.size() - 2]))))) {
    parts.side = side_of(s.back());  // "Hand_L", "thigh.L", "HandL"
    s.pop_back();
  }
  for (char c : s)
    if (std::isalnum(static_cast<unsigned char>(c))) parts.base += static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return parts;
}

std::string without_digits(std::string s) {
  while (!s.empty() && std::isdigit(static_cast<unsigned char>(s.back()))) s.pop_back();
  return s;
}

bool one_of(const std::string& s, std::initializer_list<const char*> words) {
  return std::any_of(words.begin(), words.end(), [&](const char* w) { return s == w; });
}

enum Role { Pelvis_, Spine_, Neck_, Head_, Hip_, Knee_, Ankle_, Toe_, Collar_, ShoulderWord_, UpperArm_, Elbow_, Wrist_, NoRole };

Role role_of(const NameParts& p) {
  const std::string b = p.base, nb = without_digits(p.base);
  if (p.side == None) {
    if (one_of(b, {"hips", "hip", "pelvis"})) return Pelvis_;
    if (one_of(nb, {"spine", "chest", "abdomen", "lowerback", "upperback", "torso", "upperchest"})) return Spine_;
    if (nb == "neck") return Neck_;
    if (b == "head") return Head_;
    return NoRole;
  }
  if (one_of(b, {"upleg", "upperleg", "thigh", "hip", "femur"})) return Hip_;
  if (one_of(b, {"leg", "lowerleg", "loleg", "shin", "calf", "knee", "tibia"})) return Knee_;
  if (one_of(b, {"foot", "ankle"})) return Ankle_;
  if (one_of(b, {"toe", "toes", "toebase", "ball", "toe0"})) return Toe_;
  if (one_of(b, {"collar", "clavicle", "clav"})) return Collar_;
  if (b == "shoulder") return ShoulderWord_;
  if (one_of(b, {"arm", "upperarm", "uparm", "shldr", "humerus"})) return UpperArm_;
  if (one_of(b, {"forearm", "lowerarm", "loarm", "elbow"})) return Elbow_;
  if (one_of(b, {"hand", "wrist"})) return Wrist_;
  return NoRole;
}

}  // namespace

std::string SkeletonMapping::describe(const BvhClip& clip) const {
  std::string out;
  for (int s = 0; s < kNumJoints; ++s) {
    const SmplSource& src = sources[s];
    out += Skeleton::joint_names()[s] + " <- ";
    switch (src.kind) {
      case SmplSource::Kind::Joint: out += clip.joints.at(src.joint).name; break;
      case SmplSource::Kind::EndSite: out += "End Site of " + clip.joints.at(src.joint).name; break;
      case SmplSource::Kind::Between:
        out += std::to_string(src.t) + " from " + Skeleton::joint_names()[src.from] + " to " +
               Skeleton::joint_names()[src.to];
        break;
    }
    out += "\n";
  }
  return out;
}

std::vector<std::string> skeleton_presets() {
  std::vector<std::string> names;
  std::error_code error;
  for (const auto& entry : fs::directory_iterator(data_dir() / "presets", error))
    if (entry.path().extension() == ".json") names.push_back(entry.path().stem().string());
  std::sort(names.begin(), names.end());
  return names;
}

SkeletonPreset parse_skeleton_preset(const std::string& text, const std::string& name) {
  const std::string where = "rig preset '" + name + "'";
  nlohmann::json spec;
  try {
    spec = nlohmann::json::parse(text);
  } catch (const nlohmann::json::exception& e) {
    throw std::runtime_error(where + " is not valid JSON: " + e.what());
  }
  if (!spec.is_object()) throw std::runtime_error(where + " must be a JSON object with a \"joints\" object");
  only_keys(spec, {"label", "description", "up", "joints", "followers", "properties"}, where);
  SkeletonPreset preset;
  preset.name = name;
  preset.label = spec.contains("label") ? text_at(spec, "label", where) : name;
  preset.description = spec.contains("description") ? text_at(spec, "description", where) : "";
  if (spec.contains("up")) {
    const std::string up = text_at(spec, "up", where);
    if (up != "y" && up != "z") throw std::runtime_error(where + ": \"up\" must be \"y\" or \"z\"");
    preset.z_up = up == "z";
  }
  if (!spec.contains("joints") || !spec.at("joints").is_object() || spec.at("joints").empty())
    throw std::runtime_error(where + " needs \"joints\": an object from joint names (" + joint_list() +
                             ") to {\"joints\": [bone or BVH joint names]}");
  for (const auto& [smpl_name, entry] : spec.at("joints").items()) {
    const std::string at = where + ": joints." + smpl_name;
    const int s = smpl_index(smpl_name);
    if (s < 0) throw std::runtime_error(where + ": unknown joint '" + smpl_name + "' (joints: " + joint_list() + ")");
    if (!entry.is_object()) throw std::runtime_error(at + " must be an object such as {\"joints\": [\"Hips\"]}");
    only_keys(entry, {"joints", "end_site_of", "between", "t", "head_at"}, at);
    SkeletonPreset::Joint& j = preset.joints[s];
    j.names = names_at(entry, "joints", at);
    j.end_site_of = names_at(entry, "end_site_of", at);
    if (entry.contains("head_at")) j.head_at = text_at(entry, "head_at", at);
    if (entry.contains("between")) {
      const nlohmann::json& between = entry.at("between");
      if (!between.is_array() || between.size() != 2)
        throw std::runtime_error(at + ".between must name two joints, e.g. [\"spine1\", \"spine3\"]");
      j.from = joint_at(between[0], at + ".between[0]");
      j.to = joint_at(between[1], at + ".between[1]");
      if (!entry.contains("t") || !entry.at("t").is_number() || entry.at("t").get<double>() < 0.0 ||
          entry.at("t").get<double>() > 1.0)
        throw std::runtime_error(at + ".t must be a number from 0 to 1 (the fraction along \"between\")");
      j.t = entry.at("t").get<double>();
    } else if (entry.contains("t")) {
      throw std::runtime_error(at + ".t needs \"between\"");
    }
  }
  for (const char* list : {"followers", "properties"}) {
    if (!spec.contains(list)) continue;
    if (!spec.at(list).is_array()) throw std::runtime_error(where + ": \"" + list + "\" must be a list");
    for (size_t i = 0; i < spec.at(list).size(); ++i) {
      const nlohmann::json& item = spec.at(list)[i];
      const std::string at = where + ": " + list + "[" + std::to_string(i) + "]";
      if (!item.is_object()) throw std::runtime_error(at + " must be an object");
      if (std::string(list) == "followers") {
        only_keys(item, {"bone", "turns_with"}, at);
        if (!item.contains("turns_with")) throw std::runtime_error(at + ".turns_with must name a joint");
        preset.followers.push_back({text_at(item, "bone", at), joint_at(item.at("turns_with"), at + ".turns_with")});
      } else {
        only_keys(item, {"bone", "property", "value"}, at);
        if (!item.contains("value") || !item.at("value").is_number())
          throw std::runtime_error(at + ".value must be a number");
        preset.properties.push_back({text_at(item, "bone", at), text_at(item, "property", at), item.at("value").get<double>()});
      }
    }
  }
  return preset;
}

SkeletonPreset read_skeleton_preset(const std::string& name_or_path) {
  const bool is_path = name_or_path.find('/') != std::string::npos || fs::path(name_or_path).extension() == ".json";
  const fs::path path = is_path ? fs::path(name_or_path) : data_dir() / "presets" / (name_or_path + ".json");
  std::ifstream in(path);
  if (!in) {
    if (is_path) throw std::runtime_error("cannot read the rig preset file " + path.string());
    std::string known;
    for (const std::string& p : skeleton_presets()) known += " " + p;
    throw std::runtime_error("unknown skeleton preset '" + name_or_path + "' (no " + path.string() +
                             "); known presets:" + known + ", or auto");
  }
  std::stringstream text;
  text << in.rdbuf();
  return parse_skeleton_preset(text.str(), is_path ? path.string() : name_or_path);
}

SkeletonMapping preset_mapping(const BvhClip& clip, const std::string& preset) {
  const SkeletonPreset spec = read_skeleton_preset(preset);
  std::array<Candidates, kNumJoints> candidates;
  for (int s = 0; s < kNumJoints; ++s) {
    const SkeletonPreset::Joint& entry = spec.joints[s];
    Candidates& c = candidates[s];
    for (const std::string& name : entry.names)
      if (auto j = find_named(clip, name)) c.joints.push_back(*j);
    for (const std::string& name : entry.end_site_of)
      if (auto j = find_named(clip, name)) c.end_site_of.push_back(*j);
    c.from = entry.from;
    c.to = entry.to;
    c.t = entry.t;
  }
  SkeletonMapping mapping = resolve(clip, candidates, preset);
  mapping.z_up = spec.z_up;
  return mapping;
}

SkeletonMapping auto_mapping(const BvhClip& clip) {
  const int n = static_cast<int>(clip.joints.size());
  // First joint (hierarchy order) of each role and side.
  std::array<std::array<int, 3>, NoRole> found;
  for (auto& sides : found) sides.fill(-1);
  for (int j = 0; j < n; ++j) {
    const NameParts parts = split_name(clip.joints[j].name);
    const Role role = role_of(parts);
    if (role != NoRole && found[role][parts.side] < 0) found[role][parts.side] = j;
  }
  std::array<Candidates, kNumJoints> c;
  auto set = [&](int smpl, int joint) {
    if (joint >= 0) c[smpl].joints = {joint};
  };
  auto between = [&](int smpl, int from, int to, double t) {
    c[smpl].from = from;
    c[smpl].to = to;
    c[smpl].t = t;
  };
  for (Side side : {Left, Right}) {
    const bool l = side == Left;
    // "Shoulder" is the collar next to an upper-arm joint, and the upper arm next to a collar.
    int collar = found[Collar_][side], upper = found[UpperArm_][side];
    const int shoulder_word = found[ShoulderWord_][side];
    if (collar < 0 && upper >= 0) collar = shoulder_word;
    else if (upper < 0) upper = shoulder_word;
    set(l ? LeftHip : RightHip, found[Hip_][side]);
    set(l ? LeftKnee : RightKnee, found[Knee_][side]);
    set(l ? LeftAnkle : RightAnkle, found[Ankle_][side]);
    set(l ? LeftFoot : RightFoot, found[Toe_][side]);
    if (found[Ankle_][side] >= 0) c[l ? LeftFoot : RightFoot].end_site_of = {found[Ankle_][side]};
    set(l ? LeftCollar : RightCollar, collar);
    between(l ? LeftCollar : RightCollar, Spine3, l ? LeftShoulder : RightShoulder, 0.5);
    set(l ? LeftShoulder : RightShoulder, upper);
    set(l ? LeftElbow : RightElbow, found[Elbow_][side]);
    set(l ? LeftWrist : RightWrist, found[Wrist_][side]);
  }
  const int pelvis = found[Pelvis_][None], neck = found[Neck_][None], head = found[Head_][None];
  set(Pelvis, pelvis);
  set(Neck, neck);
  set(Head, head);
  if (neck >= 0) c[Head].end_site_of = {neck};
  between(Neck, Spine3, Head, 0.6);
  // Spine: the BVH joints on the path from the pelvis up to the neck (or head), whatever their names.
  const int top = neck >= 0 ? neck : head;
  const int top_smpl = neck >= 0 ? Neck : Head;
  std::vector<int> path;  // strictly between pelvis and top, bottom first
  bool reaches = false;
  if (pelvis >= 0 && top >= 0) {
    for (int j = clip.joints[top].parent; j >= 0; j = clip.joints[j].parent) {
      if (j == pelvis) {
        reaches = true;
        break;
      }
      path.push_back(j);
    }
    std::reverse(path.begin(), path.end());
  }
  if (!reaches) path.clear();
  const int k = static_cast<int>(path.size());
  if (k >= 3) {
    // Spine3 is where the arms branch off when that is on the path, else the last joint below the top.
    int chest = k - 1;
    const int arm = c[LeftCollar].joints.empty() ? (c[LeftShoulder].joints.empty() ? -1 : c[LeftShoulder].joints[0])
                                                 : c[LeftCollar].joints[0];
    if (arm >= 0) {
      const auto it = std::find(path.begin(), path.end(), clip.joints[arm].parent);
      if (it != path.end() && it - path.begin() >= 2) chest = static_cast<int>(it - path.begin());
    }
    set(Spine1, path[0]);
    set(Spine3, path[chest]);
    if (chest >= 2) set(Spine2, path[chest / 2]);
    between(Spine2, Spine1, Spine3, 0.5);
  } else if (k == 2) {
    set(Spine1, path[0]);
    set(Spine3, path[1]);
    between(Spine2, Spine1, Spine3, 0.5);
  } else if (k == 1) {
    set(Spine2, path[0]);
    between(Spine1, Pelvis, Spine2, 0.5);
    between(Spine3, Spine2, top_smpl, 0.3);
  } else {
    // Fractions of HumanML3D's reference spine from the pelvis to the neck.
    between(Spine1, Pelvis, top_smpl, 0.24);
    between(Spine2, Pelvis, top_smpl, 0.5);
    between(Spine3, Pelvis, top_smpl, 0.6);
  }
  return resolve(clip, c, "auto");
}

SkeletonMapping map_skeleton(const BvhClip& clip, const std::string& preset) {
  if (preset != "auto") return preset_mapping(clip, preset);
  for (const std::string& name : skeleton_presets()) {
    try {
      return preset_mapping(clip, name);
    } catch (const std::runtime_error&) {
      // This preset does not fit the rig; try the next.
    }
  }
  return auto_mapping(clip);
}

Joints smpl_joints(const BvhClip& clip, const SkeletonMapping& mapping, const BvhAxes& axes) {
  const bool needs_end_sites = std::any_of(mapping.sources.begin(), mapping.sources.end(),
                                           [](const SmplSource& s) { return s.kind == SmplSource::Kind::EndSite; });
  const Eigen::MatrixXd joints = to_metres_y_up(world_positions(clip), axes);
  const Eigen::MatrixXd ends = needs_end_sites ? to_metres_y_up(world_end_sites(clip), axes) : Eigen::MatrixXd();
  const int n = static_cast<int>(clip.joints.size());
  Joints out(clip.frames, 3 * kNumJoints);
  std::array<bool, kNumJoints> done{};
  for (int s = 0; s < kNumJoints; ++s) {
    const SmplSource& src = mapping.sources[s];
    if (src.kind == SmplSource::Kind::Between) continue;
    if (src.joint < 0 || src.joint >= n)
      throw std::invalid_argument("skeleton mapping '" + mapping.name + "' does not fit this clip's joints");
    out.middleCols<3>(3 * s) = (src.kind == SmplSource::Kind::Joint ? joints : ends).middleCols<3>(3 * src.joint);
    done[s] = true;
  }
  for (bool progress = true; progress;) {
    progress = false;
    for (int s = 0; s < kNumJoints; ++s) {
      const SmplSource& src = mapping.sources[s];
      if (done[s] || src.from < 0 || src.to < 0 || !done[src.from] || !done[src.to]) continue;
      out.middleCols<3>(3 * s) =
          (1.0 - src.t) * out.middleCols<3>(3 * src.from) + src.t * out.middleCols<3>(3 * src.to);
      done[s] = progress = true;
    }
  }
  if (!std::all_of(done.begin(), done.end(), [](bool d) { return d; }))
    throw std::invalid_argument("skeleton mapping '" + mapping.name + "' has circular interpolations");
  return out;
}

Joints resample_joints(const Joints& joints, double source_fps, double target_fps) {
  if (!(source_fps > 0) || !(target_fps > 0)) throw std::invalid_argument("frame rates must be positive");
  const int64_t n = joints.rows();
  if (n == 0) return joints;
  const int64_t out_frames = static_cast<int64_t>(std::floor((n - 1) * target_fps / source_fps + 1e-9)) + 1;
  Joints out(out_frames, joints.cols());
  for (int64_t k = 0; k < out_frames; ++k) {
    const double t = k * source_fps / target_fps;
    const int64_t i = std::min<int64_t>(static_cast<int64_t>(std::floor(t)), n - 1);
    const int64_t j = std::min<int64_t>(i + 1, n - 1);
    const double w = t - static_cast<double>(i);
    out.row(k) = (1.0 - w) * joints.row(i) + w * joints.row(j);
  }
  return out;
}

}  // namespace moddm
