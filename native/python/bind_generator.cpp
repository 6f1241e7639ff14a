// Python binding of text-to-motion generation: moddm._moddm.Generator(model_dir).
#include <pybind11/functional.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <cstring>
#include <memory>
#include <variant>

#include "models/motion_generator.h"
#include "models/torch_runtime.h"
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

// [{'prompt', 'captions', 'words': [{'word', 'tag', 'read_as', 'how', 'captions', 'level', 'action', 'severity',
// 'message'}]}] for Python: one entry per clause.
py::list coverage_list(const std::vector<moddm::ClauseCoverage>& clauses) {
  py::list out;
  for (const auto& c : clauses) out.append(to_python(moddm::to_json(c)));
  return out;
}

// The generator with the word mappings and the timeline of its last generation (read by `last_word_mappings`
// and `last_plan`).
struct PyGenerator {
  std::shared_ptr<moddm::MotionGenerator> generator;
  std::vector<moddm::WordMapping> last_mappings;
  std::vector<moddm::ClauseCoverage> last_coverage;
  py::object last_plan;  // a dict after the first generation (a null handle needs no GIL at construction)
  py::object last_tokens;
};

moddm::Features features_from(const FloatArray& a, const char* what) {
  if (a.ndim() != 2)
    throw std::invalid_argument(std::string(what) + " must be (frames, " + std::to_string(moddm::kFeatureDim) +
                                ") features, got an array of " + std::to_string(a.ndim()) + " dimensions");
  moddm::Features f(a.shape(0), a.shape(1));
  for (py::ssize_t i = 0; i < a.size(); ++i) f.data()[i] = a.data()[i];
  moddm::validate_features(f);
  return f;
}

py::dict plan_dict(const moddm::GenerationResult& r) {
  py::list segments;
  for (const auto& s : r.segments) {
    py::dict d;
    d["prompt"] = s.prompt;
    d["first_frame"] = s.first_token * r.frames_per_token;
    d["frames"] = s.tokens * r.frames_per_token;
    d["piece_frames"] = s.piece_tokens * r.frames_per_token;
    segments.append(d);
  }
  py::dict plan;
  plan["segments"] = segments;
  plan["new_frames"] = py::make_tuple(r.new_begin(), r.new_end());
  plan["before_frames"] = r.before_tokens * r.frames_per_token;
  plan["after_frames"] = r.after_tokens * r.frames_per_token;
  plan["tokens"] = r.tokens.size(1);
  return plan;
}

// `seconds` as Python gives it: a duration, or "auto" for each clause's length from the text (the request's
// default seconds stay the share of a clause the repertoire has no length for).
void set_seconds(moddm::GenerationRequest& req, const std::variant<double, std::string>& seconds) {
  if (const double* s = std::get_if<double>(&seconds)) {
    req.seconds = *s;
  } else if (std::get<std::string>(seconds) == "auto") {
    req.lengths_from_text = true;
  } else {
    throw py::value_error("seconds is a duration or \"auto\" (each clause as long as the training clips near it), "
                          "got '" + std::get<std::string>(seconds) + "'");
  }
}

py::array_t<float> generate(PyGenerator& self, const std::string& prompt, const std::variant<double, std::string>& seconds,
                            std::optional<std::vector<std::pair<std::string, double>>> segments,
                            std::optional<FloatArray> before, std::optional<FloatArray> after, uint64_t seed,
                            int64_t count, std::optional<int64_t> steps, std::optional<double> guidance,
                            std::optional<double> truncation, std::optional<double> context, bool pieces,
                            std::optional<py::function> progress) {
  moddm::GenerationRequest req;
  req.prompt = prompt;
  req.pieces = pieces;
  set_seconds(req, seconds);
  req.count = count;
  if (segments)
    for (const auto& [text, secs] : *segments) req.segments.push_back({text, secs});
  req.sampling = self.generator->default_sampling();
  req.sampling.seed = seed;
  if (steps) req.sampling.steps = *steps;
  if (guidance) req.sampling.guidance = *guidance;
  if (truncation) req.sampling.truncation = *truncation;
  if (context) req.context_seconds = *context;
  std::optional<moddm::Features> before_features, after_features;
  if (before) before_features = features_from(*before, "before");
  if (after) after_features = features_from(*after, "after");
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
    if (before_features) req.before = self.generator->encode_motion(*before_features, /*keep_end=*/true);
    if (after_features) req.after = self.generator->encode_motion(*after_features, /*keep_end=*/false);
    result = self.generator->generate(req, fn);
  }
  self.last_mappings = result.word_mappings;
  self.last_coverage = result.coverage;
  self.last_plan = plan_dict(result);
  auto tokens = result.tokens.contiguous();
  py::array_t<int64_t> token_array({tokens.size(0), tokens.size(1)});
  std::memcpy(token_array.mutable_data(), tokens.data_ptr<int64_t>(), size_t(tokens.numel()) * sizeof(int64_t));
  self.last_tokens = token_array;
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
      .def(py::init([](const std::string& dir, int threads) {
             if (threads < 0) throw py::value_error("threads is how many cores generation uses (0: all of them)");
             py::gil_scoped_release release;
             moddm::configure_generation_threads(threads);
             return PyGenerator{moddm::MotionGenerator::load(dir), {}, {}, {}};
           }),
           py::arg("model_dir"), py::kw_only(), py::arg("threads") = 0,
           "threads: cores generation uses, a setting of the whole process (0: every core). LibTorch keeps one "
           "thread and BLAS gets the cores: more LibTorch threads beside BLAS's spin on the same cores.")
      .def("generate", &generate, py::arg("prompt") = "", py::kw_only(), py::arg("seconds") = 6.0,
           py::arg("segments") = py::none(), py::arg("before") = py::none(), py::arg("after") = py::none(),
           py::arg("seed") = 0, py::arg("count") = 1, py::arg("steps") = py::none(), py::arg("guidance") = py::none(),
           py::arg("truncation") = py::none(), py::arg("context") = py::none(), py::arg("pieces") = false,
           py::arg("progress") = py::none(),
           "Samples `count` motions: float32 (count, frames, 263) raw features at 20 fps of the whole timeline.\n"
           "prompt: the caption (\"\" = unconditional); clauses joined by then, and then, after that, afterwards, "
           "before or ';' become segments in that order, sharing `seconds` (the new motion's length, any length "
           "up to info['limits']['max_seconds']), or each as long as the training clips near it with seconds=\"auto\" (a "
           "model that reads sentences; a clause outside its repertoire gets a share of 6 s). segments: [(caption, seconds), ...] instead of prompt and "
           "seconds. before: (frames, 263) features the new motion continues; after: features it leads into "
           "(in-betweening); both are encoded into tokens, kept, and returned decoded around the new motion "
           "(last_plan says where). steps: sampling steps (default: all of the model's T); guidance: "
           "classifier-free guidance scale (default: the model's; 1 = none); truncation: keep the top codes up "
           "to this cumulative probability (default: the model's; 1 = off); context: seconds of neighbouring "
           "motion each sampling window sees (default info['limits']['context_seconds']). pieces: sample a clause "
           "longer than the training clips near it in pieces no longer than them, each continuing the last (a "
           "model that reads sentences; default False: windows as long as the model allows). progress(done, total) "
           "returning False raises moddm.Cancelled. Bad durations, segments or features raise ValueError.")
      .def(
          "joints",
          [](const PyGenerator&, FloatArray features) {
            moddm::Joints j = moddm::features_to_joints(features_from(features, "features"));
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
                               limits["max_seconds"] = moddm::kMaxTimelineSeconds;
                               limits["window_seconds"] = c.max_seconds();  // longer motion takes several windows
                               limits["context_seconds"] = moddm::kDefaultContextSeconds;
                               limits["min_tokens"] = c.min_tokens;
                               limits["max_tokens"] = c.denoiser.max_tokens;
                               limits["frames_per_token"] = c.frames_per_token;
                               // What the text encoder reads of one caption: words of the model's vocabulary, or
                               // the sentence encoder's tokens ([CLS] and [SEP] included).
                               limits["max_words"] = c.sentence ? c.sentence->max_tokens : c.text.max_words;
                               d["limits"] = limits;
                               d["reads_sentences"] = c.sentence.has_value();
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
      .def_property_readonly(
          "last_coverage", [](const PyGenerator& g) { return coverage_list(g.last_coverage); },
          "how well the model knows the content words of the last prompt, per segment: [{'prompt', 'captions', "
          "'words': [{'word', 'tag', 'read_as', 'how', 'captions' (training captions with read_as), 'level' "
          "('common', 'rare': fewer than 10 captions, 'unseen'), 'action' (the clause's main verb), 'severity' "
          "('warning', 'note', ''), 'message'}]}]")
      .def_property_readonly(
          "last_plan", [](const PyGenerator& g) { return g.last_plan ? g.last_plan : py::none(); },
          "the timeline of the last generation: {'segments': [{'prompt', 'first_frame', 'frames', 'piece_frames' "
          "(sampled in pieces of at most that many frames; 0: none)}], 'new_frames': "
          "(begin, end), 'before_frames', 'after_frames', 'tokens'}")
      .def_property_readonly(
          "last_tokens", [](const PyGenerator& g) { return g.last_tokens ? g.last_tokens : py::none(); },
          "the codes of the last generation's whole timeline: int64 (count, tokens)")
      .def("clauses", [](const PyGenerator& g, const std::string& prompt, const std::variant<double, std::string>& seconds) {
        moddm::GenerationRequest req;
        req.prompt = prompt;
        set_seconds(req, seconds);
        py::list out;
        for (const auto& s : g.generator->plan_segments(req))
          out.append(py::make_tuple(s.prompt, double(s.tokens * g.generator->config().frames_per_token) /
                                                   double(g.generator->config().fps)));
        return out;
      }, py::arg("prompt"), py::arg("seconds") = 6.0,
      "the segments [(caption, seconds)] a prompt is generated as: its clauses in time order sharing `seconds`, or "
      "each as long as the text asks (seconds=\"auto\")")
      .def("word_mappings", [](const PyGenerator& g, const std::string& prompt) {
        return mapping_list(g.generator->encode_prompt(prompt).mappings);
      }, py::arg("prompt"), "how the model would read the words of `prompt` it does not know")
      .def("encode_prompt", [](const PyGenerator& g, const std::string& prompt) {
        return g.generator->encode_prompt(prompt).ids;
      }, py::arg("prompt"), "the word ids the text encoder reads for one caption (no clause splitting)")
      .def("sentence_token_ids", [](const PyGenerator& g, const std::string& caption) {
        return g.generator->sentence_token_ids(caption);
      }, py::arg("caption"), "the sentence encoder's token ids of one caption, uncut (empty for a model with its own vocabulary)")
      .def("coverage", [](const PyGenerator& g, const std::string& prompt) {
        return coverage_list(g.generator->coverage(prompt));
      }, py::arg("prompt"), "how well the model knows the content words of each clause of `prompt` (as last_coverage)")
      .def_property_readonly("word_counts", [](const PyGenerator& g) {
        return to_python(g.generator->word_counts().to_json());
      }, "training captions per vocabulary word stored in the model: {'captions', 'source', 'words'}");
});
