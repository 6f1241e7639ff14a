// Python access to the pose solver, the foot cleanup, the rig-pose stage and the reference-skeleton BVH writer.
#include <pybind11/numpy.h>
#include <pybind11/stl.h>

#include <optional>
#include <stdexcept>
#include <string>

#include "motion/foot_contacts.h"
#include "motion/pose_solver.h"
#include "motion/reference_bvh.h"
#include "motion/rig_pose.h"
#include "motion/skeleton_map.h"
#include "python/module.h"

namespace py = pybind11;

namespace moddm::python {
namespace {

using InputArray = py::array_t<double, py::array::c_style | py::array::forcecast>;
using Rest = std::array<Eigen::Vector3d, kNumJoints>;

void expect_shape(const InputArray& a, const std::vector<py::ssize_t>& shape, const std::string& what) {
  bool ok = a.ndim() == static_cast<py::ssize_t>(shape.size());
  for (size_t i = 0; ok && i < shape.size(); ++i) ok = shape[i] < 0 || a.shape(i) == shape[i];
  if (ok) return;
  std::string got;
  for (py::ssize_t i = 0; i < a.ndim(); ++i) got += (i ? ", " : "") + std::to_string(a.shape(i));
  throw std::invalid_argument(what + " has shape (" + got + ")");
}

// Copied under the GIL so the solver can run without it.
Joints to_joints(const InputArray& a) {
  expect_shape(a, {-1, kNumJoints, 3}, "joints: expected (frames, 22, 3) in metres, Y up; the array");
  Joints j(a.shape(0), 3 * kNumJoints);
  std::copy(a.data(), a.data() + a.size(), j.data());
  return j;
}

Rest to_rest(const std::optional<InputArray>& a) {
  if (!a) return Skeleton::reference_rest_positions();
  expect_shape(*a, {kNumJoints, 3}, "rest positions: expected (22, 3) in metres; the array");
  Rest rest;
  for (int j = 0; j < kNumJoints; ++j) rest[j] = Eigen::Vector3d(a->at(j, 0), a->at(j, 1), a->at(j, 2));
  return rest;
}

std::optional<FootContacts> to_contacts(const std::optional<InputArray>& a, py::ssize_t frames) {
  if (!a) return std::nullopt;
  expect_shape(*a, {frames, 4}, "foot contacts: expected (frames, 4) L_ankle, L_foot, R_ankle, R_foot per joint frame; the array");
  FootContacts c(frames, 4);
  std::copy(a->data(), a->data() + a->size(), c.data());
  return c;
}

py::array_t<double> joints_array(const Joints& joints) {
  py::array_t<double> out({joints.rows(), py::ssize_t(kNumJoints), py::ssize_t(3)});
  std::copy(joints.data(), joints.data() + joints.size(), out.mutable_data());
  return out;
}

py::array_t<double> matrix_array(const Eigen::MatrixXd& m) {
  py::array_t<double> out({m.rows(), m.cols()});
  auto o = out.mutable_unchecked<2>();
  for (Eigen::Index r = 0; r < m.rows(); ++r)
    for (Eigen::Index c = 0; c < m.cols(); ++c) o(r, c) = m(r, c);
  return out;
}

template <int R, int C>
Eigen::Matrix<double, R, C> fixed(const InputArray& a, const std::string& what) {
  expect_shape(a, {R, C}, what + ": expected (" + std::to_string(R) + ", " + std::to_string(C) + "); the array");
  Eigen::Matrix<double, R, C> m;
  for (int r = 0; r < R; ++r)
    for (int c = 0; c < C; ++c) m(r, c) = a.at(r, c);
  return m;
}

// bones: a list of dicts {joint, ancestor, head (3,), frame (3, 3), connected, floating (optional)}; feet: [left,
// right], each a list of (joint, point (3,)).
RigSpec to_rig_spec(const py::list& bones, const InputArray& world, const InputArray& reference_to_world,
                    const py::list& feet, const py::list& followers) {
  RigSpec spec;
  for (const auto& item : bones) {
    const auto d = item.cast<py::dict>();
    RigBone b;
    b.joint = d["joint"].cast<int>();
    b.ancestor = d["ancestor"].is_none() ? -1 : d["ancestor"].cast<int>();
    const InputArray head = d["head"].cast<InputArray>();
    expect_shape(head, {3}, "bone head: expected (3,); the array");
    b.head = Eigen::Vector3d(head.at(0), head.at(1), head.at(2));
    b.frame = fixed<3, 3>(d["frame"].cast<InputArray>(), "bone frame");
    b.connected = d["connected"].cast<bool>();
    b.floating = d.contains("floating") && d["floating"].cast<bool>();
    spec.bones.push_back(b);
  }
  for (const auto& item : followers) {
    const auto d = item.cast<py::dict>();
    RigFollower f;
    f.turns_with = d["turns_with"].cast<int>();
    f.ancestor = d["ancestor"].is_none() ? -1 : d["ancestor"].cast<int>();
    f.frame = fixed<3, 3>(d["frame"].cast<InputArray>(), "follower frame");
    spec.followers.push_back(f);
  }
  spec.world = fixed<4, 4>(world, "world matrix");
  spec.reference_to_world = fixed<3, 3>(reference_to_world, "reference_to_world");
  if (feet.size() != 2) throw std::invalid_argument("feet: expected [left points, right points]");
  for (int side = 0; side < 2; ++side)
    for (const auto& item : feet[side].cast<py::list>()) {
      const auto pair = item.cast<py::tuple>();
      const InputArray point = pair[1].cast<InputArray>();
      expect_shape(point, {3}, "foot point: expected (3,); the array");
      spec.feet[side].emplace_back(pair[0].cast<int>(), Eigen::Vector3d(point.at(0), point.at(1), point.at(2)));
    }
  return spec;
}

py::dict preset_dict(const SkeletonPreset& p) {
  py::dict joints, head_at;
  for (int j = 0; j < kNumJoints; ++j) {
    if (!p.joints[j].names.empty()) joints[py::str(Skeleton::joint_names()[j])] = p.joints[j].names;
    if (!p.joints[j].head_at.empty()) head_at[py::str(Skeleton::joint_names()[j])] = p.joints[j].head_at;
  }
  py::list followers, properties;
  for (const auto& f : p.followers) {
    py::dict d;
    d["bone"] = f.bone;
    d["turns_with"] = Skeleton::joint_names()[f.turns_with];
    followers.append(d);
  }
  for (const auto& q : p.properties) {
    py::dict d;
    d["bone"] = q.bone;
    d["property"] = q.name;
    d["value"] = q.value;
    properties.append(d);
  }
  py::dict out;
  out["name"] = p.name;
  out["label"] = p.label;
  out["description"] = p.description;
  out["joints"] = joints;
  out["head_at"] = head_at;
  out["followers"] = followers;
  out["properties"] = properties;
  return out;
}

}  // namespace

static RegisterBindings reg([](py::module_& m) {
  m.def(
      "solve_pose",
      [](const InputArray& joints, const std::optional<InputArray>& rest_positions) {
        const Joints j = to_joints(joints);
        const Rest rest = to_rest(rest_positions);
        PoseSequence pose;
        {
          py::gil_scoped_release release;
          pose = solve_pose(j, rest);
        }
        const py::ssize_t frames = pose.frames();
        py::array_t<double> root({frames, py::ssize_t(3)}), quats({frames, py::ssize_t(kNumJoints), py::ssize_t(4)});
        auto r = root.mutable_unchecked<2>();
        auto q = quats.mutable_unchecked<3>();
        for (py::ssize_t t = 0; t < frames; ++t) {
          for (int k = 0; k < 3; ++k) r(t, k) = pose.root_translation(t, k);
          for (int b = 0; b < kNumJoints; ++b) {
            const auto& x = pose.local_rotations[t][b];
            q(t, b, 0) = x.w();
            q(t, b, 1) = x.x();
            q(t, b, 2) = x.y();
            q(t, b, 3) = x.z();
          }
        }
        return py::make_tuple(root, quats);
      },
      py::arg("joints"), py::arg("rest_positions") = py::none(),
      "Local bone rotations from joint positions (frames, 22, 3): returns (root_translation (frames, 3),\n"
      "local_quaternions (frames, 22, 4) as w, x, y, z). Entry j turns the bone parent(j) -> j relative to\n"
      "its parent bone, entry 0 is the pelvis orientation; identity is the rest pose (default the\n"
      "reference skeleton, or rest_positions (22, 3)). See motion/pose_solver.h.");
  m.def(
      "forward_kinematics",
      [](const InputArray& root, const InputArray& quats, const std::optional<InputArray>& rest_positions) {
        expect_shape(quats, {-1, kNumJoints, 4}, "local quaternions: expected (frames, 22, 4) as w, x, y, z; the array");
        const py::ssize_t frames = quats.shape(0);
        expect_shape(root, {frames, 3}, "root translation: expected (frames, 3) matching the quaternions; the array");
        const Rest rest = to_rest(rest_positions);
        PoseSequence pose;
        pose.root_translation.resize(frames, 3);
        pose.local_rotations.resize(frames);
        auto r = root.unchecked<2>();
        auto q = quats.unchecked<3>();
        for (py::ssize_t t = 0; t < frames; ++t) {
          for (int k = 0; k < 3; ++k) pose.root_translation(t, k) = r(t, k);
          for (int b = 0; b < kNumJoints; ++b)
            pose.local_rotations[t][b] = Eigen::Quaterniond(q(t, b, 0), q(t, b, 1), q(t, b, 2), q(t, b, 3)).normalized();
        }
        Joints joints;
        {
          py::gil_scoped_release release;
          joints = forward_kinematics(pose, rest);
        }
        py::array_t<double> out({frames, py::ssize_t(kNumJoints), py::ssize_t(3)});
        std::copy(joints.data(), joints.data() + joints.size(), out.mutable_data());
        return out;
      },
      py::arg("root_translation"), py::arg("local_quaternions"), py::arg("rest_positions") = py::none(),
      "Joint positions (frames, 22, 3) of a pose from solve_pose on a rest skeleton (default the reference).");
  m.def(
      "write_reference_bvh",
      [](const std::string& path, const InputArray& joints, double fps, const std::optional<InputArray>& contacts,
         bool pin) {
        const Joints j = to_joints(joints);
        RigPoseOptions options;
        options.contacts = to_contacts(contacts, j.rows());
        options.pin_feet = pin;
        py::gil_scoped_release release;
        write_reference_bvh(path, j, fps, options);
      },
      py::arg("path"), py::arg("joints"), py::arg("fps") = double(kFps), py::arg("contacts") = py::none(),
      py::arg("pin_feet") = false,
      "Writes joint positions (frames, 22, 3) as a BVH on the reference skeleton (metres, Y up, joints named\n"
      "as JOINT_NAMES), posed as the add-on keys the reference armature; pin_feet with contacts (frames, 4)\n"
      "applies the foot cleanup first. See motion/reference_bvh.h.");
  m.def(
      "pin_feet",
      [](const InputArray& joints, const InputArray& contacts) {
        const Joints j = to_joints(joints);
        const FootContacts c = *to_contacts(contacts, j.rows());
        Joints out;
        {
          py::gil_scoped_release release;
          out = pin_feet(j, c);
        }
        return joints_array(out);
      },
      py::arg("joints"), py::arg("contacts"),
      "The foot cleanup: joints (frames, 22, 3) with planted feet held where they landed (contacts (frames, 4)\n"
      "L_ankle, L_foot, R_ankle, R_foot, planted above 0.5), knees re-solved by two-bone IK. See\n"
      "motion/foot_contacts.h.");
  m.def(
      "rig_presets", [] {
        py::list out;
        for (const std::string& name : skeleton_presets()) out.append(preset_dict(read_skeleton_preset(name)));
        return out;
      },
      "The rig presets of native/data/presets (one schema for BVH skeletons and armatures): dicts of name,\n"
      "label, description, joints {joint name: [bone names, in order of preference]}, head_at {joint name:\n"
      "bone}, followers [{bone,\n"
      "turns_with}], properties [{bone, property, value}]. See motion/skeleton_map.h.");
  m.def(
      "read_rig_preset", [](const std::string& path) { return preset_dict(read_skeleton_preset(path)); },
      py::arg("path"),
      "A user's rig preset file (.json, the schema of native/data/presets/README.md), validated: a dict as\n"
      "rig_presets() gives, or RuntimeError naming what is wrong.");
  m.attr("FOOT_MAX_HOLD") = FootCleanup::kMaxHold;
  m.attr("FOOT_MAX_TURN") = FootCleanup::kMaxTurn;
  m.attr("SETTLE_LIMIT") = RigPoseOptions::kSettleLimit;

  py::class_<Rig>(m, "Rig",
                  "A rig whose bones play skeleton joints, for the rig-pose stage (motion/rig_pose.h).\n"
                  "Rig(bones, world, reference_to_world, feet): bones a list of dicts {joint, ancestor (joint or\n"
                  "None), head (3,), frame (3, 3) rest axes as columns, connected, floating (optional: hangs from bones\n"
                  "at rest, as an IK foot under the root)}, armature space; world (4, 4)\n"
                  "armature -> world; reference_to_world (3, 3) reference axes (Y up, facing +Z) -> world axes;\n"
                  "feet [left, right], each a list of (joint carrying it, armature-space point); followers: bones\n"
                  "that play no joint but turn with one, dicts {turns_with (joint), ancestor (joint or None), frame}.")
      .def(py::init([](const py::list& bones, const InputArray& world, const InputArray& reference_to_world,
                       const py::list& feet, const py::list& followers) {
             return Rig(to_rig_spec(bones, world, reference_to_world, feet, followers));
           }),
           py::arg("bones"), py::arg("world"), py::arg("reference_to_world"), py::arg("feet"),
           py::arg("followers") = py::list())
      .def_static("reference", &Rig::reference, "The reference skeleton as a rig (what the reference BVH is posed on).")
      .def_property_readonly("scale", &Rig::scale)
      .def_property_readonly("exact", &Rig::exact)
      .def_property_readonly("floor", &Rig::floor)
      .def_property_readonly("located", [](const Rig& r) {
        std::vector<bool> out;
        for (size_t k = 0; k < r.spec().bones.size(); ++k) out.push_back(r.located(static_cast<int>(k)));
        return out;
      })
      .def_property_readonly("solve_rest", [](const Rig& r) {
        py::array_t<double> out({py::ssize_t(kNumJoints), py::ssize_t(3)});
        auto o = out.mutable_unchecked<2>();
        for (int j = 0; j < kNumJoints; ++j)
          for (int k = 0; k < 3; ++k) o(j, k) = r.solve_rest()[j][k];
        return out;
      })
      .def(
          "pose",
          [](const Rig& rig, const InputArray& joints, const std::optional<InputArray>& contacts, bool pin,
             bool feet_on_floor) {
            const Joints j = to_joints(joints);
            RigPoseOptions options;
            options.contacts = to_contacts(contacts, j.rows());
            options.pin_feet = pin;
            options.feet_on_floor = feet_on_floor;
            RigPose pose;
            {
              py::gil_scoped_release release;
              pose = rig.pose(j, options);
            }
            py::list rotations, locations;
            for (size_t k = 0; k < pose.rotations.size(); ++k) {
              rotations.append(matrix_array(pose.rotations[k]));
              locations.append(pose.locations[k] ? py::object(matrix_array(*pose.locations[k])) : py::object(py::none()));
            }
            py::list followers;
            for (const auto& q : pose.follower_rotations) followers.append(matrix_array(q));
            py::dict out;
            out["rotations"] = rotations;
            out["follower_rotations"] = followers;
            out["locations"] = locations;
            out["offset"] = py::make_tuple(pose.offset.x(), pose.offset.y(), pose.offset.z());
            out["joints"] = joints_array(pose.joints);
            return out;
          },
          py::arg("joints"), py::arg("contacts") = py::none(), py::arg("pin_feet") = false,
          py::arg("feet_on_floor") = false,
          "The rig's pose for joints (frames, 22, 3): a dict of rotations (per bone, (frames, 4) w x y z in the\n"
          "bone's rest frame), follower_rotations (per follower, the same), locations (per bone, (frames, 3) or None), offset (world offset of the keyed\n"
          "motion) and joints (as posed, after the foot cleanup).");
});

}  // namespace moddm::python
