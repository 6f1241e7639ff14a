// Python access to a prepared data set through the layer that training and evaluation read it with (dataset/):
// moddm._moddm.Dataset(dir, split), for scripts such as those in bench/.
#include <pybind11/numpy.h>
#include <pybind11/stl.h>

#include <cstring>
#include <optional>
#include <unordered_map>

#include "dataset/dataset_files.h"
#include "dataset/motion_dataset.h"
#include "python/module.h"

namespace py = pybind11;

namespace moddm::python {
namespace {

// A split in memory; labels.tsv is read when labels are first asked for.
struct Dataset {
  MotionDataset data;
  std::optional<std::unordered_map<std::string, ClipLabels>> labels;

  size_t index(int64_t i) const {
    const int64_t n = static_cast<int64_t>(data.size());
    if (i < -n || i >= n)
      throw py::index_error("clip " + std::to_string(i) + " of a split of " + std::to_string(n) + " clips");
    return static_cast<size_t>(i < 0 ? i + n : i);
  }
};

py::array_t<float> to_numpy(const torch::Tensor& tensor) {
  const torch::Tensor t = tensor.contiguous();
  py::array_t<float> out(std::vector<py::ssize_t>(t.sizes().begin(), t.sizes().end()));
  std::memcpy(out.mutable_data(), t.data_ptr<float>(), t.numel() * sizeof(float));
  return out;
}

}  // namespace

static RegisterBindings reg([](py::module_& m) {
  m.def("read_split_ids", &read_split_ids, py::arg("dir"), py::arg("split"),
        "the clip ids of DIR/<split>.txt, in order, without reading the clips");
  py::class_<Dataset>(m, "Dataset",
                      "A split of a prepared data set (`moddm prepare`, HumanML3D layout), read and checked as the "
                      "training and evaluation commands read it; clips by index, in the split file's order")
      .def(py::init([](const std::string& dir, const std::string& split, bool captions) {
             MotionDatasetOptions options;
             options.captions = captions;
             py::gil_scoped_release release;
             return Dataset{MotionDataset::load(dir, split, options), std::nullopt};
           }),
           py::arg("dir"), py::arg("split") = "train", py::kw_only(), py::arg("captions") = true,
           "captions=False leaves texts/ unread")
      .def_property_readonly("dir", [](const Dataset& d) { return d.data.dir(); })
      .def_property_readonly("split", [](const Dataset& d) { return d.data.split(); })
      .def("__len__", [](const Dataset& d) { return d.data.size(); })
      .def_property_readonly("ids",
                             [](const Dataset& d) {
                               std::vector<std::string> ids;
                               for (const auto& clip : d.data.clips()) ids.push_back(clip.id);
                               return ids;
                             })
      .def(
          "features", [](const Dataset& d, int64_t i) { return to_numpy(d.data.clip_tensor(d.index(i))); },
          py::arg("i"), "(frames, 263) float32 raw features of clip i (new_joint_vecs/)")
      .def(
          "joints",
          [](const Dataset& d, int64_t i) {
            const Joints joints = read_clip_joints(d.data.dir(), d.data.clip(d.index(i)).id);
            return to_numpy(torch::from_blob(const_cast<double*>(joints.data()), {joints.rows(), kNumJoints, 3},
                                             torch::kFloat64)
                                .to(torch::kFloat32));
          },
          py::arg("i"), "(frames + 1, 22, 3) float32 joint positions of clip i (new_joints/), metres, Y up")
      .def(
          "captions",
          [](const Dataset& d, int64_t i) {
            py::list out;
            for (const Caption& c : d.data.clip(d.index(i)).captions)
              out.append(py::dict(py::arg("text") = c.text, py::arg("tokens") = c.tagged_tokens,
                                  py::arg("start") = c.start_s, py::arg("end") = c.end_s));
            return out;
          },
          py::arg("i"), "captions of clip i (texts/): dicts of text, tokens (word/POS), start and end in seconds "
                        "(0 and 0: the whole clip)")
      .def(
          "source", [](const Dataset& d, int64_t i) { return d.data.clip(d.index(i)).source; }, py::arg("i"),
          "labels.tsv's dataset column for clip i ('' when the set names no sources)")
      .def(
          "labels",
          [](Dataset& d, int64_t i) -> std::optional<py::dict> {
            if (!d.labels) d.labels = read_clip_labels(d.data.dir());
            const ClipLabels* l = find_clip_labels(*d.labels, d.data.clip(d.index(i)).id);
            if (!l) return std::nullopt;
            return py::dict(py::arg("content") = l->action, py::arg("style") = l->style);
          },
          py::arg("i"), "labels.tsv's content and style of clip i (a mirrored M-clip without a row: its source's), "
                        "or None")
      .def_property_readonly("mean", [](const Dataset& d) { return to_numpy(d.data.mean()); }, "Mean.npy, (263,)")
      .def_property_readonly("std", [](const Dataset& d) { return to_numpy(d.data.std()); }, "Std.npy, (263,)");
});

}  // namespace moddm::python
