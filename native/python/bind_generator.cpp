// Python binding of text-to-motion generation: moddm._moddm.Generator(model_dir).
#include <pybind11/functional.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <cstring>
#include <memory>

#include "models/motion_generator.h"
#include "motion/feature_codec.h"
#include "python/module.h"

namespace py = pybind11;

namespace {

using FloatArray = py::array_t<float, py::array::c_style | py::array::forcecast>;

py::object to_python(const nlohmann::json& j) { return py::module_::import("json").attr("loads")(j.dump()); }

// [{'word', 'mapped_to', 'how'}] for Python.
py::list mapping_list(const std::vector<moddm::WordMapping>& mappings) {
  py::list out;
  for (const auto& w : mappings) {
    py::dict d;
    d["word"] = w.word;
    d["mapped_to"] = w.mapped_to;
    d["how"] = w.how;
    out.append(d);
  }
  return out;
}

// The generator with the word mappings of its last prompt (read by `last_word_mappings`).
struct PyGenerator {
  std::shared_ptr<moddm::MotionGenerator> generator;
  std::vector<moddm::WordMapping> last_mappings;
};

py::array_t<float> generate(PyGenerator& self, const std::string& prompt, double seconds, std::optional<int64_t> steps,
                            std::optional<double> guidance, uint64_t seed, int64_t count,
                            std::optional<double> truncation, std::optional<py::function> progress) {
  moddm::GenerationRequest req;
  req.prompt = prompt;
  req.seconds = seconds;
  req.count = count;
  req.sampling = self.generator->default_sampling();
  req.sampling.seed = seed;
  if (steps) req.sampling.steps = *steps;
  if (guidance) req.sampling.guidance = *guidance;
  if (truncation) req.sampling.truncation = *truncation;
  moddm::ProgressFn fn;
  if (progress) {
    fn = [cb = *progress](int64_t done, int64_t total, const std::string&) {
      py::gil_scoped_acquire gil;  // the sampler runs without the GIL; only the callback needs it
      py::object r = cb(done, total);
      return r.is_none() || r.cast<bool>();
    };
  }
  moddm::GenerationResult result;
  {
    py::gil_scoped_release release;
    result = self.generator->generate(req, fn);
  }
  self.last_mappings = result.word_mappings;
  auto f = result.features.contiguous();
  py::array_t<float> out({f.size(0), f.size(1), f.size(2)});
  std::memcpy(out.mutable_data(), f.data_ptr<float>(), size_t(f.numel()) * sizeof(float));
  return out;
}

}  // namespace

static moddm::python::RegisterBindings reg([](py::module_& m) {
  py::register_exception<moddm::Cancelled>(m, "Cancelled", PyExc_RuntimeError);
  py::class_<PyGenerator>(m, "Generator",
                          "Text-to-motion with a trained model directory (vqvae.json + diffusion.json)")
      .def(py::init([](const std::string& dir) {
             py::gil_scoped_release release;
             return PyGenerator{moddm::MotionGenerator::load(dir), {}};
           }),
           py::arg("model_dir"))
      .def("generate", &generate, py::arg("prompt"), py::arg("seconds"), py::arg("steps") = py::none(),
           py::arg("guidance") = py::none(), py::arg("seed") = 0, py::arg("count") = 1,
           py::arg("truncation") = py::none(), py::arg("progress") = py::none(),
           "Samples `count` motions for `prompt` (\"\" = unconditional): float32 (count, frames, 263) raw features "
           "at 20 fps. steps: sampling steps (default: all of the model's T; fewer jump with a stride); guidance: "
           "classifier-free guidance scale (default: the model's default_guidance; 1 = no guidance); truncation: "
           "keep the top codes up to this cumulative probability (default: the model's default_truncation; 1 = "
           "off). progress(done, total) returning False raises "
           "moddm.Cancelled. Durations outside info['limits'] raise ValueError.")
      .def(
          "joints",
          [](const PyGenerator&, FloatArray features) {
            if (features.ndim() != 2) throw std::invalid_argument("features must be (frames, 263)");
            moddm::Features f(features.shape(0), features.shape(1));
            for (py::ssize_t i = 0; i < features.size(); ++i) f.data()[i] = features.data()[i];
            moddm::Joints j = moddm::features_to_joints(f);
            py::array_t<float> out({py::ssize_t(j.rows()), py::ssize_t(moddm::kNumJoints), py::ssize_t(3)});
            for (Eigen::Index i = 0; i < j.size(); ++i) out.mutable_data()[i] = float(j.data()[i]);
            return out;
          },
          py::arg("features"), "(frames, 263) features -> (frames, 22, 3) joint positions, metres, Y up")
      .def_property_readonly("vocabulary",
                             [](const PyGenerator& g) {
                               std::vector<std::string> words;
                               for (int64_t i = 0; i < g.generator->vocabulary().size(); ++i)
                                 words.push_back(g.generator->vocabulary().word(i));
                               return words;
                             })
      .def_property_readonly("info",
                             [](const PyGenerator& g) {
                               const auto& c = g.generator->config();
                               py::dict d;
                               d["model_dir"] = g.generator->directory();
                               d["config"] = to_python(c.to_json());
                               d["training"] = to_python(g.generator->manifest().value("training", nlohmann::json::object()));
                               d["fps"] = c.fps;
                               d["steps"] = c.denoiser.steps;
                               d["codebook_size"] = c.denoiser.num_codes;
                               py::dict limits;
                               limits["min_seconds"] = c.min_seconds();
                               limits["max_seconds"] = c.max_seconds();
                               limits["min_tokens"] = c.min_tokens;
                               limits["max_tokens"] = c.denoiser.max_tokens;
                               limits["frames_per_token"] = c.frames_per_token;
                               d["limits"] = limits;
                               const moddm::SamplingOptions defaults = g.generator->default_sampling();
                               py::dict sampling;
                               sampling["guidance"] = defaults.guidance;
                               sampling["truncation"] = defaults.truncation;
                               d["sampling"] = sampling;  // what generate() uses when not told otherwise
                               return d;
                             })
      .def_property_readonly(
          "last_word_mappings",
          [](const PyGenerator& g) {
            return mapping_list(g.last_mappings);
          },
          "words of the last prompt that were not in the vocabulary: [{'word', 'mapped_to', 'how'}]")
      .def("word_mappings", [](const PyGenerator& g, const std::string& prompt) {
        return mapping_list(g.generator->encode_prompt(prompt).mappings);
      }, py::arg("prompt"), "how the model would read the words of `prompt` it does not know");
});
