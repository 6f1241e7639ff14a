// `moddm generate "a person walks forward" --seconds 6 --out walk.bvh`: text-to-motion with a trained model.
#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "cli/command.h"
#include "models/motion_generator.h"
#include "models/torch_runtime.h"
#include "motion/feature_codec.h"
#include "motion/ground_placement.h"
#include "motion/motion_file.h"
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

// "a person walks forward: 4; waves with the right hand: 2.5" -> segments.
std::vector<moddm::Segment> parse_segments(const std::string& text) {
  std::vector<moddm::Segment> out;
  std::stringstream list(text);
  for (std::string item; std::getline(list, item, ';');) {
    if (item.find_first_not_of(" \t") == std::string::npos) continue;
    const size_t colon = item.rfind(':');
    char* end = nullptr;
    const double seconds = colon == std::string::npos ? 0.0 : std::strtod(item.c_str() + colon + 1, &end);
    if (colon == std::string::npos || end == item.c_str() + colon + 1 ||
        std::string(end).find_first_not_of(" \t") != std::string::npos)
      throw std::invalid_argument("--segments takes \"caption: seconds; caption: seconds ...\", got \"" + item + "\"");
    out.push_back({item.substr(0, colon), seconds});
  }
  if (out.empty()) throw std::invalid_argument("--segments lists no segment");
  return out;
}

// `--between A B` takes two values, which the flag parser does not: they are taken out first.
std::pair<std::vector<std::string>, std::vector<std::string>> take_between(const std::vector<std::string>& argv) {
  std::vector<std::string> rest, between;
  for (size_t i = 0; i < argv.size(); ++i) {
    if (argv[i] != "--between") {
      rest.push_back(argv[i]);
      continue;
    }
    if (i + 2 >= argv.size() || argv[i + 1].rfind("--", 0) == 0 || argv[i + 2].rfind("--", 0) == 0)
      throw std::invalid_argument("--between takes two motion files: --between a.npy b.bvh --seconds S");
    between = {argv[i + 1], argv[i + 2]};
    i += 2;
  }
  return {rest, between};
}

int run(const std::vector<std::string>& all_args) {
  auto [argv, between] = take_between(all_args);
  moddm::cli::Args args(argv);
  args.allow_only({"seconds", "seed", "out", "model", "steps", "guidance", "count", "truncation", "threads",
                   "segments", "continue", "between", "context", "foot-cleanup", "pieces"});
  const bool has_segments = args.has("segments");
  if (args.positional().size() != (has_segments ? 0u : 1u))
    throw std::invalid_argument(has_segments ? "give either a prompt or --segments, not both"
                                             : "give one prompt in quotes, e.g. moddm generate \"a person walks forward\" "
                                               "--out walk.bvh (an empty prompt \"\" generates unconditionally)");
  if (!between.empty() && args.has("continue"))
    throw std::invalid_argument("--continue and --between exclude each other (--between A B continues A into B)");
  const fs::path out = args.require("out");
  const std::string ext = out.extension().string();
  if (ext != ".bvh" && ext != ".npy" && ext != ".json")
    throw std::invalid_argument("--out must end in .bvh (reference skeleton), .npy (features) or .json, got " + out.string());
  // The BVH's pose is the one the add-on keys onto its reference armature, the foot cleanup on by default as there.
  const std::string cleanup = args.get("foot-cleanup", "on");
  if (cleanup != "on" && cleanup != "off")
    throw std::invalid_argument("--foot-cleanup takes on or off, got " + cleanup);
  const std::string model_dir = args.get("model", moddm::default_model_dir());
  const int threads = args.get_int("threads", 0);
  if (threads < 0) throw std::invalid_argument("--threads takes how many cores to use (0, the default: all of them)");
  moddm::configure_generation_threads(threads);
  auto generator = moddm::MotionGenerator::load(model_dir);

  moddm::GenerationRequest req;
  if (has_segments) req.segments = parse_segments(args.get("segments", ""));
  else req.prompt = args.positional()[0];
  if (!has_segments && req.prompt.find_first_not_of(" \t\r\n") == std::string::npos)
    std::fprintf(stderr, "warning: the prompt is empty, so the motion is unconditional (whatever the model makes "
                         "without text); describe the motion to guide it\n");
  if (args.get("seconds", "") == "auto")
    req.lengths_from_text = true;
  else
    req.seconds = args.get_double("seconds", req.seconds);
  req.count = args.get_int("count", 1);
  req.context_seconds = args.get_double("context", req.context_seconds);
  const std::string pieces = args.get("pieces", "off");
  if (pieces != "on" && pieces != "off") throw std::invalid_argument("--pieces takes on or off, got " + pieces);
  req.pieces = pieces == "on";
  req.sampling = generator->default_sampling();
  req.sampling.steps = args.get_int("steps", 0);
  req.sampling.guidance = args.get_double("guidance", req.sampling.guidance);
  req.sampling.truncation = args.get_double("truncation", req.sampling.truncation);
  req.sampling.seed = uint64_t(args.get_int("seed", 0));
  const std::string continue_from = args.has("continue") ? args.get("continue", "") : (between.empty() ? "" : between[0]);
  // The given motion as the reference joints the output is placed on: where its file puts it.
  moddm::Joints before_joints(0, 3 * moddm::kNumJoints), after_joints(0, 3 * moddm::kNumJoints);
  const int64_t frames_per_token = generator->config().frames_per_token;
  bool before_placed = true;
  if (!continue_from.empty()) {
    const moddm::MotionFile given = moddm::read_motion_file(continue_from);
    before_placed = given.placed;
    req.before = generator->encode_motion(given.features, /*keep_end=*/true);
    before_joints = given.joints.bottomRows(int64_t(req.before.size()) * frames_per_token);
  }
  if (!between.empty()) {
    const moddm::MotionFile given = moddm::read_motion_file(between[1]);
    req.after = generator->encode_motion(given.features, /*keep_end=*/false);
    // Only joint positions in both files say where the second motion stands relative to the first.
    if (given.placed && before_placed) after_joints = given.joints.topRows(int64_t(req.after.size()) * frames_per_token);
  }
  const auto segments = generator->plan_segments(req);
  const auto windows = generator->plan_windows(req, segments);  // validates the timeline before any sampling
  const double seconds_per_token = double(generator->config().frames_per_token) / double(generator->config().fps);
  for (size_t k = 0; k < segments.size(); ++k) {
    const auto& s = segments[k];
    if (segments.size() > 1)
      std::fprintf(stderr, "segment %.1f s: \"%s\"\n", double(s.tokens) * seconds_per_token, s.prompt.c_str());
    const auto pieces_of = std::count_if(windows.begin(), windows.end(), [&](const auto& w) { return w.segment == k; });
    if (s.piece_tokens > 0)
      std::fprintf(stderr, "\"%s\": %.1f s, longer than the training clips near it (%.1f s), is sampled in %d pieces, "
                           "each continuing the last\n",
                   s.prompt.c_str(), double(s.tokens) * seconds_per_token, double(s.piece_tokens) * seconds_per_token,
                   int(pieces_of));
  }
  std::vector<moddm::ClauseCoverage> coverage;
  for (size_t k = 0; k < segments.size(); ++k) {
    const auto& s = segments[k];
    for (const auto& m : generator->encode_prompt(s.prompt).mappings)
      std::fprintf(stderr, "word \"%s\" is not in the model's vocabulary: read as \"%s\" (%s)\n", m.word.c_str(),
                   m.mapped_to.c_str(), m.how.c_str());
    // What the model never or rarely saw in training, per clause.
    coverage.push_back(generator->clause_coverage(s.prompt));
    const std::string where = segments.size() > 1 ? " (segment " + std::to_string(k + 1) + ")" : "";
    for (const auto& w : coverage.back().words)
      if (!w.message.empty()) std::fprintf(stderr, "%s%s: %s\n", w.severity.c_str(), where.c_str(), w.message.c_str());
    if (const auto& r = coverage.back().repertoire; r && r->outside)
      std::fprintf(stderr, "warning%s: %s\n", where.c_str(), r->message.c_str());
  }
  const int64_t steps = int64_t(moddm::sampling_steps(generator->schedule().steps(), req.sampling.steps).size());
  moddm::ProgressBar bar("generate", steps * int64_t(windows.size()));
  auto result = generator->generate(req, bar.callback());
  bar.finish();
  const double seconds = double(result.tokens.size(1)) * seconds_per_token;
  if (result.before_tokens + result.after_tokens > 0)
    std::fprintf(stderr, "new motion: frames %lld to %lld of %lld (the rest is the given motion, re-encoded)\n",
                 (long long)result.new_begin(), (long long)result.new_end(), (long long)result.features.size(1));

  const int64_t fps = generator->config().fps;
  if (!out.parent_path().empty()) fs::create_directories(out.parent_path());
  for (int64_t i = 0; i < req.count; ++i) {
    const std::string path = numbered(out, i, req.count);
    moddm::Features features = to_features(result.features[i]);
    if (ext == ".npy") {
      auto f = result.features[i].contiguous();
      moddm::write_npy(path, {f.size(0), f.size(1)}, f.data_ptr<float>());
    } else {
      const moddm::Joints joints = moddm::splice_motion(moddm::features_to_joints(features), before_joints, after_joints);
      if (ext == ".bvh") {
        moddm::RigPoseOptions options;
        // Only the new frames are cleaned up, as in the add-on: given motion stays as it was.
        options.contacts = moddm::FootContacts::Zero(features.rows(), 4);
        const int64_t begin = result.new_begin(), count = result.new_end() - begin;
        options.contacts->middleRows(begin, count) = features.block(begin, moddm::FeatureLayout::kFootContact, count, 4);
        options.pin_feet = cleanup == "on";
        moddm::write_reference_bvh(path, joints, double(fps), options);
      } else {
        nlohmann::json segment_list = nlohmann::json::array();
        for (const auto& seg : result.segments)
          segment_list.push_back({{"prompt", seg.prompt},
                                  {"first_frame", seg.first_token * result.frames_per_token},
                                  {"frames", seg.tokens * result.frames_per_token},
                                  {"piece_frames", seg.piece_tokens * result.frames_per_token}});
        nlohmann::json coverage_list = nlohmann::json::array();
        for (const auto& c : coverage) coverage_list.push_back(moddm::to_json(c));
        nlohmann::json j = {{"prompt", req.prompt},
                            {"segments", segment_list},
                            {"coverage", coverage_list},
                            {"new_frames", {result.new_begin(), result.new_end()}},
                            {"seconds", seconds},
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
                 (long long)result.features.size(1), seconds, (long long)fps);
  }
  return 0;
}

moddm::cli::RegisterCommand reg("generate",
                                "text to motion: \"PROMPT\" --out FILE.bvh|.npy|.json [--seconds 6 | --seconds auto (each clause as long "
                                "as the training clips near it; models that read sentences)] [--seed 0] [--count N] "
                                "[--steps N] [--guidance s (1 = none; default: the model's)] [--truncation r] "
                                "[--model DIR] [--threads N (cores to use; default all)]; a prompt chaining clauses (then, and then, after that, afterwards, "
                                "before, ;) is generated clause by clause, or give [--segments \"caption: s; caption: "
                                "s\"]; [--continue clip.npy|.bvh] continues a motion, [--between a b] fills the "
                                "--seconds between two; [--context s] given motion each window sees (default 0.4); "
                                "[--foot-cleanup on|off] holds planted feet in the BVH as the add-on does (default on); "
                                "[--pieces on|off] samples a clause longer than the training clips near it in pieces "
                                "no longer than them (default off; models that read sentences)",
                                run);

}  // namespace
