// `moddm generate "a person walks forward" --seconds 6 --out walk.bvh`: text-to-motion with a trained model.
#include <cstdio>
#include <filesystem>
#include <fstream>

#include "cli/command.h"
#include "models/motion_generator.h"
#include "models/torch_runtime.h"
#include "motion/feature_codec.h"
#include "motion/npy.h"
#include "motion/reference_bvh.h"

namespace fs = std::filesystem;

namespace {

moddm::Features to_features(const torch::Tensor& rows) {
  auto c = rows.to(torch::kFloat64).contiguous();
  return Eigen::Map<const moddm::Features>(c.data_ptr<double>(), c.size(0), c.size(1));
}

// walk.bvh -> walk_3.bvh when several variations are written.
std::string numbered(const fs::path& out, int64_t i, int64_t count) {
  if (count == 1) return out.string();
  return (out.parent_path() / (out.stem().string() + "_" + std::to_string(i + 1) + out.extension().string())).string();
}

int run(const std::vector<std::string>& argv) {
  moddm::cli::Args args(argv);
  args.allow_only({"seconds", "seed", "out", "model", "steps", "guidance", "count", "truncation", "threads"});
  if (args.positional().size() != 1)
    throw std::invalid_argument("give one prompt in quotes, e.g. moddm generate \"a person walks forward\" --out walk.bvh "
                                "(an empty prompt \"\" generates unconditionally)");
  const fs::path out = args.require("out");
  const std::string ext = out.extension().string();
  if (ext != ".bvh" && ext != ".npy" && ext != ".json")
    throw std::invalid_argument("--out must end in .bvh (reference skeleton), .npy (features) or .json, got " + out.string());
  const std::string model_dir = args.get("model", moddm::default_model_dir());
  moddm::configure_torch_threads(std::max(1, args.get_int("threads", 1)));
  auto generator = moddm::MotionGenerator::load(model_dir);

  moddm::GenerationRequest req;
  req.prompt = args.positional()[0];
  req.seconds = args.get_double("seconds", req.seconds);
  req.count = args.get_int("count", 1);
  req.sampling = generator->default_sampling();
  req.sampling.steps = args.get_int("steps", 0);
  req.sampling.guidance = args.get_double("guidance", req.sampling.guidance);
  req.sampling.truncation = args.get_double("truncation", req.sampling.truncation);
  req.sampling.seed = uint64_t(args.get_int("seed", 0));
  req.seconds = double(generator->tokens_for_seconds(req.seconds) * generator->config().frames_per_token) /
                double(generator->config().fps);  // validated and rounded to whole tokens
  for (const auto& m : generator->encode_prompt(req.prompt).mappings)
    std::fprintf(stderr, "word \"%s\" is not in the model's vocabulary: read as \"%s\" (%s)\n", m.word.c_str(),
                 m.mapped_to.c_str(), m.how.c_str());
  const int64_t steps = int64_t(moddm::sampling_steps(generator->schedule().steps(), req.sampling.steps).size());
  moddm::ProgressBar bar("generate", steps);
  auto result = generator->generate(req, bar.callback());
  bar.finish();

  const int64_t fps = generator->config().fps;
  if (!out.parent_path().empty()) fs::create_directories(out.parent_path());
  for (int64_t i = 0; i < req.count; ++i) {
    const std::string path = numbered(out, i, req.count);
    moddm::Features features = to_features(result.features[i]);
    if (ext == ".npy") {
      auto f = result.features[i].contiguous();
      moddm::write_npy(path, {f.size(0), f.size(1)}, f.data_ptr<float>());
    } else {
      moddm::Joints joints = moddm::features_to_joints(features);
      if (ext == ".bvh") {
        moddm::write_reference_bvh(path, joints, double(fps));
      } else {
        nlohmann::json j = {{"prompt", req.prompt},
                            {"seconds", req.seconds},
                            {"fps", fps},
                            {"seed", req.sampling.seed},
                            {"variation", i + 1},
                            {"guidance", req.sampling.guidance},
                            {"steps", steps},
                            {"truncation", req.sampling.truncation},
                            {"model", model_dir},
                            {"tokens", std::vector<int64_t>(result.tokens[i].data_ptr<int64_t>(),
                                                            result.tokens[i].data_ptr<int64_t>() + result.tokens.size(1))},
                            {"features", nlohmann::json::array()},
                            {"joints", nlohmann::json::array()}};
        for (Eigen::Index r = 0; r < features.rows(); ++r)
          j["features"].push_back(std::vector<double>(features.row(r).data(), features.row(r).data() + features.cols()));
        for (Eigen::Index r = 0; r < joints.rows(); ++r)
          j["joints"].push_back(std::vector<double>(joints.row(r).data(), joints.row(r).data() + joints.cols()));
        std::ofstream(path) << j.dump();
      }
    }
    std::fprintf(stderr, "wrote %s (%lld frames, %.1f s at %lld fps)\n", path.c_str(),
                 (long long)result.features.size(1), req.seconds, (long long)fps);
  }
  return 0;
}

moddm::cli::RegisterCommand reg("generate",
                                "text to motion: \"PROMPT\" --out FILE.bvh|.npy|.json [--seconds 6] [--seed 0] "
                                "[--count N] [--steps N] [--guidance s (1 = none; default: the model's)] [--truncation r] [--model DIR]",
                                run);

}  // namespace
