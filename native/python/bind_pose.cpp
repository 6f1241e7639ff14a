// Python access to the pose solver and the reference-skeleton BVH writer.
#include <pybind11/numpy.h>
#include <pybind11/stl.h>

#include <optional>
#include <stdexcept>
#include <string>

#include "motion/pose_solver.h"
#include "motion/reference_bvh.h"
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
      [](const std::string& path, const InputArray& joints, double fps) {
        const Joints j = to_joints(joints);
        py::gil_scoped_release release;
        write_reference_bvh(path, j, fps);
      },
      py::arg("path"), py::arg("joints"), py::arg("fps") = double(kFps),
      "Writes joint positions (frames, 22, 3) as a BVH on the reference skeleton (metres, Y up, joints named\n"
      "as JOINT_NAMES). See motion/reference_bvh.h.");
});

}  // namespace moddm::python
