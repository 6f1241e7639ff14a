// Python binding of the motion tokenizer: moddm._moddm.VqVae(model_dir).
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include "models/vqvae.h"
#include "python/module.h"

namespace py = pybind11;

namespace {

using FloatArray = py::array_t<float, py::array::c_style | py::array::forcecast>;
using TokenArray = py::array_t<int64_t, py::array::c_style | py::array::forcecast>;

py::dict config_dict(const moddm::VqConfig& c) {
  py::dict d;
  const nlohmann::json j = c.to_json();
  for (const auto& [key, value] : j.items()) {
    if (value.is_number_integer())
      d[py::str(key)] = value.get<int64_t>();
    else
      d[py::str(key)] = value.get<double>();
  }
  return d;
}

}  // namespace

static moddm::python::RegisterBindings reg([](py::module_& m) {
  py::class_<moddm::MotionTokenizer>(m, "VqVae", "Motion tokenizer: raw HumanML3D features <-> VQ-VAE tokens")
      .def(py::init([](const std::string& dir) {
             py::gil_scoped_release release;
             return moddm::MotionTokenizer::load(dir);
           }),
           py::arg("model_dir"))
      .def(
          "encode",
          [](const moddm::MotionTokenizer& t, FloatArray features, int64_t search, int64_t lookahead,
             int64_t passes) {
            if (features.ndim() != 2 || features.shape(1) != t.config().input_dim)
              throw std::invalid_argument("features must be (N, " + std::to_string(t.config().input_dim) + ")");
            torch::Tensor raw = torch::from_blob(const_cast<float*>(features.data()),
                                                 {1, features.shape(0), features.shape(1)}, torch::kFloat32);
            const int64_t f = t.config().frames_per_token();
            const int64_t rows = features.shape(0) / f * f;
            if (rows == 0) throw std::invalid_argument("need at least " + std::to_string(f) + " feature rows");
            torch::Tensor tokens;
            {
              py::gil_scoped_release release;
              tokens = t.encode_batch(raw.narrow(1, 0, rows), {search, lookahead, passes}).squeeze(0).contiguous();
            }
            TokenArray out(tokens.size(0));
            std::memcpy(out.mutable_data(), tokens.data_ptr<int64_t>(), tokens.numel() * sizeof(int64_t));
            return out;
          },
          py::arg("features"), py::arg("search") = moddm::TokenSearch{}.candidates,
          py::arg("lookahead") = moddm::TokenSearch{}.lookahead, py::arg("passes") = moddm::TokenSearch{}.passes,
          "(N, 263) raw features -> (N // 4,) int64 tokens (N cropped to a multiple of 4). search: candidate codes "
          "tried per token against the decoded global joints (1: nearest code); lookahead: tokens decoded ahead; "
          "passes: rounds over the clip")
      .def(
          "decode",
          [](const moddm::MotionTokenizer& t, TokenArray tokens) {
            if (tokens.ndim() != 1 || tokens.shape(0) == 0) throw std::invalid_argument("tokens must be (n,), n > 0");
            torch::Tensor in = torch::from_blob(const_cast<int64_t*>(tokens.data()), {1, tokens.shape(0)},
                                                torch::kLong);
            torch::Tensor out;
            {
              py::gil_scoped_release release;
              out = t.decode_batch(in).squeeze(0).contiguous();
            }
            FloatArray result({out.size(0), out.size(1)});
            std::memcpy(result.mutable_data(), out.data_ptr<float>(), out.numel() * sizeof(float));
            return result;
          },
          py::arg("tokens"), "(n,) tokens -> (4n, 263) float32 raw features")
      .def_property_readonly("config", [](const moddm::MotionTokenizer& t) { return config_dict(t.config()); })
      .def_property_readonly("codebook_size", &moddm::MotionTokenizer::codebook_size);
});
