// Python binding of the pretrained sentence encoder: moddm._moddm.SentenceEncoder(model_dir), and the writer of
// named tensors that scripts/fetch_text_encoder.py converts the downloaded weights with.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <cstring>

#include "models/model_file.h"
#include "models/sentence_encoder.h"
#include "python/module.h"

namespace py = pybind11;

namespace {

py::array_t<float> to_numpy(const torch::Tensor& t) {
  const torch::Tensor c = t.to(torch::kFloat32).contiguous();
  py::array_t<float> out(std::vector<py::ssize_t>(c.sizes().begin(), c.sizes().end()));
  std::memcpy(out.mutable_data(), c.data_ptr<float>(), c.numel() * sizeof(float));
  return out;
}

// float16 and float32 arrays keep their dtype; other dtypes are refused.
torch::Tensor from_numpy(const std::string& name, const py::array& array) {
  const py::array c = py::array::ensure(array, py::array::c_style);  // a C-contiguous copy when it is not one
  const bool floating = c.dtype().kind() == 'f';
  torch::ScalarType type;
  if (floating && c.itemsize() == 2)
    type = torch::kFloat16;
  else if (floating && c.itemsize() == 4)
    type = torch::kFloat32;
  else
    throw std::invalid_argument("tensor '" + name + "' must be float16 or float32, not " +
                                std::string(py::str(c.dtype())));
  std::vector<int64_t> shape(c.shape(), c.shape() + c.ndim());
  return torch::from_blob(const_cast<void*>(c.data()), shape, type).clone();
}

}  // namespace

static moddm::python::RegisterBindings reg([](py::module_& m) {
  py::class_<moddm::SentenceEncoder, std::shared_ptr<moddm::SentenceEncoder>>(
      m, "SentenceEncoder", "Frozen pretrained sentence encoder (all-MiniLM-L6-v2) with its WordPiece tokenizer")
      .def(py::init([](const std::string& dir) {
             py::gil_scoped_release release;
             return moddm::SentenceEncoder::load(dir);
           }),
           py::arg("model_dir"))
      .def(
          "encode",
          [](const moddm::SentenceEncoder& e, const std::vector<std::string>& sentences) {
            moddm::SentenceFeatures f;
            {
              py::gil_scoped_release release;
              f = e.encode(sentences);
            }
            return to_numpy(f.sentences);
          },
          py::arg("sentences"), "sentences -> (N, width) float32 embeddings of unit length")
      .def(
          "token_features",
          [](const moddm::SentenceEncoder& e, const std::string& sentence) {
            moddm::SentenceFeatures f;
            {
              py::gil_scoped_release release;
              f = e.encode({sentence});
            }
            return to_numpy(f.tokens[0]);
          },
          py::arg("sentence"), "sentence -> (tokens, width) float32 last-layer features, [CLS] and [SEP] included")
      .def("token_ids", &moddm::SentenceEncoder::token_ids, py::arg("sentence"),
           "[CLS] word-piece ids [SEP], cut to the encoder's max_tokens")
      .def(
          "tokenize", [](const moddm::SentenceEncoder& e, const std::string& text) { return e.tokenizer().tokenize(text); },
          py::arg("text"), "the word pieces of text, without [CLS]/[SEP]")
      .def_property_readonly("width", [](const moddm::SentenceEncoder& e) { return e.config().width; })
      .def_property_readonly("max_tokens", [](const moddm::SentenceEncoder& e) { return e.config().max_tokens; });

  m.def(
      "write_weight_archive",
      [](const std::string& path, const py::dict& arrays) {
        moddm::model_file::TensorMap tensors;
        for (const auto& [name, array] : arrays) {
          const std::string key = py::str(name);
          const py::array a = py::array::ensure(array);
          if (!a) throw std::invalid_argument("tensor '" + key + "' is not an array");
          tensors[key] = from_numpy(key, a);
        }
        py::gil_scoped_release release;
        moddm::model_file::save_tensors(path, tensors);
      },
      py::arg("path"), py::arg("arrays"),
      "Writes {name: float16 or float32 array} as a weight archive that model directories use (atomically)");
});
