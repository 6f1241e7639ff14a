#include <cstdio>
#include <filesystem>

#include "cli/command.h"
#include "models/motion_generator.h"
#include "models/vqvae.h"

namespace fs = std::filesystem;

namespace {

// Copies the two stages of a trained model directory without its checkpoints and token caches, optionally
// with float16 weights: what `models/default` ships.
int export_model(const std::vector<std::string>& argv) {
  moddm::cli::Args args(argv, {"half"});
  args.allow_only({"model", "out", "half", "guidance", "truncation"});
  const std::string src = args.require("model"), dst = args.require("out");
  if (fs::exists(dst) && fs::weakly_canonical(src) == fs::weakly_canonical(dst))
    throw std::invalid_argument("--out must differ from --model");
  const bool half = args.has("half");
  auto tokenizer = moddm::MotionTokenizer::load(src);
  moddm::Vocabulary vocabulary;
  nlohmann::json manifest;
  auto diffusion = moddm::load_diffusion(src, vocabulary, manifest);
  // Validated before anything is written, so that a bad value leaves no half-exported directory.
  diffusion->set_sampling_defaults(args.get_double("guidance", diffusion->config().default_guidance),
                                   args.get_double("truncation", diffusion->config().default_truncation));
  moddm::save_vqvae(dst, tokenizer.model(), tokenizer.mean(), tokenizer.std(),
                    tokenizer.manifest().value("training", nlohmann::json::object()), half);
  moddm::save_diffusion(dst, diffusion, vocabulary, manifest.value("training", nlohmann::json::object()), half);
  // Loading the copy checks that both stages fit together.
  moddm::MotionGenerator::load(dst);
  uintmax_t bytes = 0;
  for (const auto& entry : fs::directory_iterator(dst))
    if (entry.is_regular_file()) bytes += entry.file_size();
  std::printf("wrote %s (%s weights, %.1f MB; default guidance %g, truncation %g)\n", dst.c_str(),
              half ? "float16" : "float32", bytes / 1e6, diffusion->config().default_guidance,
              diffusion->config().default_truncation);
  return 0;
}

const moddm::cli::RegisterCommand reg("model export",
                                      "copy a trained model (both stages) without training files: --model SRC "
                                      "--out DST [--half] [--guidance s] [--truncation r] (the model's sampling defaults)",
                                      export_model);

}  // namespace
