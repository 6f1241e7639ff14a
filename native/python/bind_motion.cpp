// Python access to the skeleton definition and the HumanML3D feature codec.
#include <pybind11/numpy.h>
#include <pybind11/stl.h>

#include <optional>

#include "motion/feature_codec.h"
#include "motion/ground_placement.h"
#include "motion/motion_file.h"
#include "motion/skeleton.h"
#include "python/module.h"

namespace py = pybind11;

namespace moddm::python {
namespace {

// float32 or float64, any strides: pybind11 casts to a C-contiguous float64 copy.
using InputArray = py::array_t<double, py::array::c_style | py::array::forcecast>;

// Copies under the GIL so the codec can run without it.
NpyArray to_npy(const InputArray& array) {
  NpyArray out;
  out.shape.assign(array.shape(), array.shape() + array.ndim());
  out.data.assign(array.data(), array.data() + array.size());
  return out;
}

py::array_t<float> to_float32(const Eigen::Ref<const Features>& values, std::vector<py::ssize_t> shape) {
  py::array_t<float> out(shape);
  float* dst = out.mutable_data();
  for (Eigen::Index i = 0; i < values.size(); ++i) dst[i] = static_cast<float>(values.data()[i]);
  return out;
}

std::vector<py::ssize_t> joints_shape(const Joints& joints) { return {joints.rows(), kNumJoints, 3}; }

}  // namespace

static RegisterBindings reg([](py::module_& m) {
  m.attr("JOINT_NAMES") = py::cast(std::vector<std::string>(Skeleton::joint_names().begin(), Skeleton::joint_names().end()));
  m.attr("PARENTS") = py::cast(std::vector<int>(Skeleton::parents().begin(), Skeleton::parents().end()));
  m.attr("KINEMATIC_CHAINS") = py::cast(Skeleton::kinematic_chains());
  {
    py::array_t<double> rest({kNumJoints, 3});
    const auto positions = Skeleton::reference_rest_positions();
    for (int j = 0; j < kNumJoints; ++j)
      for (int k = 0; k < 3; ++k) rest.mutable_at(j, k) = positions[j][k];
    m.attr("REFERENCE_REST_POSITIONS") = rest;
  }
  m.attr("FPS") = kFps;
  m.attr("FRAMES_PER_TOKEN") = kFramesPerToken;
  m.attr("FEATURE_DIM") = kFeatureDim;
  m.attr("MIN_FRAMES") = kMinFrames;
  m.attr("MAX_FRAMES") = kMaxFrames;
  m.attr("SPLICE_BLEND_FRAMES") = kSpliceBlendFrames;
  py::dict layout;
  layout["root_rot_vel"] = py::make_tuple(FeatureLayout::kRootRotVel, FeatureLayout::kRootLinVel);
  layout["root_lin_vel"] = py::make_tuple(FeatureLayout::kRootLinVel, FeatureLayout::kRootHeight);
  layout["root_height"] = py::make_tuple(FeatureLayout::kRootHeight, FeatureLayout::kRic);
  layout["ric"] = py::make_tuple(FeatureLayout::kRic, FeatureLayout::kRot6d);
  layout["rot6d"] = py::make_tuple(FeatureLayout::kRot6d, FeatureLayout::kLocalVel);
  layout["local_vel"] = py::make_tuple(FeatureLayout::kLocalVel, FeatureLayout::kFootContact);
  layout["foot_contact"] = py::make_tuple(FeatureLayout::kFootContact, FeatureLayout::kEnd);
  m.attr("FEATURE_LAYOUT") = layout;

  m.def(
      "features_to_joints",
      [](const InputArray& features) {
        const NpyArray input = to_npy(features);
        Joints joints;
        {
          py::gil_scoped_release release;
          joints = features_to_joints(features_from_npy(input));
        }
        return to_float32(joints, joints_shape(joints));
      },
      py::arg("features"),
      "HumanML3D features (N, 263) -> joint positions (N, 22, 3) float32, metres, Y up (recover_from_ric).");
  m.def(
      "joints_to_features",
      [](const InputArray& joints, bool retarget) {
        const NpyArray input = to_npy(joints);
        Features features;
        {
          py::gil_scoped_release release;
          features = joints_to_features(joints_from_npy(input), retarget);
        }
        return to_float32(features, {features.rows(), kFeatureDim});
      },
      py::arg("joints"), py::arg("retarget") = true,
      "Joint positions (T, 22, 3) or (T, 66) -> HumanML3D features (T-1, 263) float32 (process_file; "
      "retarget=False skips the uniform-skeleton step for joints already on the reference skeleton).");
  m.def(
      "mirror_joints",
      [](const InputArray& joints) {
        const NpyArray input = to_npy(joints);
        Joints mirrored;
        {
          py::gil_scoped_release release;
          mirrored = mirror_joints(joints_from_npy(input));
        }
        return to_float32(mirrored, joints_shape(mirrored));
      },
      py::arg("joints"), "Left-right mirror of joint positions (T, 22, 3) -> (T, 22, 3) float32.");
  m.def(
      "splice_motion",
      [](const InputArray& timeline, std::optional<InputArray> before, std::optional<InputArray> after, int blend) {
        const NpyArray input = to_npy(timeline);
        const NpyArray none{{0, kNumJoints, 3}, {}};
        const NpyArray before_input = before ? to_npy(*before) : none, after_input = after ? to_npy(*after) : none;
        Joints spliced;
        {
          py::gil_scoped_release release;
          auto read = [](const NpyArray& a) { return a.data.empty() ? Joints(0, 3 * kNumJoints) : joints_from_npy(a); };
          spliced = splice_motion(joints_from_npy(input), read(before_input), read(after_input), blend);
        }
        return to_float32(spliced, joints_shape(spliced));
      },
      py::arg("timeline"), py::kw_only(), py::arg("before") = py::none(), py::arg("after") = py::none(),
      py::arg("blend") = kSpliceBlendFrames,
      "Generated joints (T, 22, 3) of a whole timeline spliced between the real motion it was generated around: "
      "`before` and `after` (frames, 22, 3), the joints its first and last frames re-encode, are kept exactly "
      "except for `blend` frames next to the new motion, which fade into it; the new frames are turned and "
      "shifted on the ground to continue `before` and lead into `after`. Returns (T, 22, 3) float32.");
  m.def(
      "read_motion_features",
      [](const std::string& path) {
        Features features;
        {
          py::gil_scoped_release release;
          features = read_motion_file(path).features;
        }
        return to_float32(features, {features.rows(), kFeatureDim});
      },
      py::arg("path"),
      "A .npy (features or joints) or .bvh motion file -> raw HumanML3D features (N, 263) float32 at 20 fps.");
});

}  // namespace moddm::python
