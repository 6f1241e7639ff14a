// `moddm tokens encode|decode|export`: motion features <-> VQ-VAE tokens, and fp16 model export.
#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

#include "cli/command.h"
#include "cli/token_search_flags.h"
#include "models/torch_runtime.h"
#include "models/vqvae.h"
#include "motion/feature_codec.h"
#include "motion/npy.h"
#include "motion/token_file.h"
#include "eval/tokenizer_validation.h"

namespace fs = std::filesystem;

namespace {

bool ends_with(const std::string& s, const std::string& suffix) {
  return s.size() >= suffix.size() && s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

int encode(const std::vector<std::string>& argv) {
  moddm::cli::Args args(argv);
  args.allow_only(moddm::cli::with_token_search_flags({"model", "threads"}));
  if (args.positional().size() != 2)
    throw std::invalid_argument(
        "usage: moddm tokens encode --model DIR in.npy out.txt|out.json [--search N] [--lookahead L] [--passes P]");
  const moddm::TokenSearch search = moddm::cli::token_search_flags(args);
  moddm::configure_torch_threads(args.get_int("threads", 2));
  auto tokenizer = moddm::MotionTokenizer::load(args.require("model"));
  const std::string& in = args.positional()[0];
  const std::string& out = args.positional()[1];
  moddm::Features features = moddm::features_from_npy(moddm::read_npy(in));
  std::vector<int64_t> tokens = tokenizer.encode(features, search);
  std::ofstream o(out);
  if (!o) throw std::runtime_error("cannot write " + out);
  if (ends_with(out, ".json")) {
    o << nlohmann::json{{"tokens", tokens},
                        {"frames", tokens.size() * tokenizer.config().frames_per_token()},
                        {"codebook_size", tokenizer.codebook_size()}}
             .dump()
      << "\n";
  } else {
    for (size_t i = 0; i < tokens.size(); ++i) o << (i ? " " : "") << tokens[i];
    o << "\n";
  }
  std::fprintf(stderr, "%lld frames -> %zu tokens -> %s\n", static_cast<long long>(features.rows()),
               tokens.size(), out.c_str());
  return 0;
}

int decode(const std::vector<std::string>& argv) {
  moddm::cli::Args args(argv);
  args.allow_only({"model", "joints", "threads"});
  if (args.positional().size() != 2)
    throw std::invalid_argument("usage: moddm tokens decode --model DIR tokens.txt|json out.npy [--joints j.npy]");
  moddm::configure_torch_threads(args.get_int("threads", 2));
  auto tokenizer = moddm::MotionTokenizer::load(args.require("model"));
  std::vector<int64_t> tokens = moddm::read_token_file(args.positional()[0]);
  for (int64_t t : tokens)
    if (t < 0 || t >= tokenizer.codebook_size())
      throw std::runtime_error("token " + std::to_string(t) + " is outside the model's codebook [0, " +
                               std::to_string(tokenizer.codebook_size()) + ")");
  moddm::Features features = tokenizer.decode(tokens);
  moddm::write_npy(args.positional()[1], moddm::features_to_npy(features));
  if (args.has("joints"))
    moddm::write_npy(args.get("joints", ""), moddm::joints_to_npy(moddm::features_to_joints(features)));
  std::fprintf(stderr, "%zu tokens -> %lld frames -> %s\n", tokens.size(), static_cast<long long>(features.rows()),
               args.positional()[1].c_str());
  return 0;
}

// Copies a model, optionally with fp16 weights; with --data, reports the validation MPJPE of both.
int export_model(const std::vector<std::string>& argv) {
  moddm::cli::Args args(argv, {"half"});
  args.allow_only({"model", "out", "half", "data", "threads"});
  moddm::configure_torch_threads(args.get_int("threads", 2));
  const std::string src = args.require("model"), dst = args.require("out");
  if (fs::weakly_canonical(src) == fs::weakly_canonical(dst))
    throw std::invalid_argument("--out must differ from --model");
  auto tokenizer = moddm::MotionTokenizer::load(src);
  const bool half = args.has("half");
  nlohmann::json summary = tokenizer.manifest().value("training", nlohmann::json::object());
  moddm::save_vqvae(dst, tokenizer.model(), tokenizer.mean(), tokenizer.std(), summary, half);
  std::fprintf(stderr, "wrote %s (%s weights, %.1f MB)\n", dst.c_str(), half ? "float16" : "float32",
               fs::file_size(fs::path(dst) / moddm::kVqWeights) / 1e6);
  if (args.has("data")) {
    moddm::MotionDatasetOptions options;
    options.captions = false;
    auto val = moddm::MotionDataset::load(args.get("data", ""), "val", options);
    val.set_normalisation(tokenizer.mean(), tokenizer.std());
    auto exported = moddm::MotionTokenizer::load(dst);
    auto a = moddm::validate_vq(tokenizer.model(), val), b = moddm::validate_vq(exported.model(), val);
    std::fprintf(stderr, "validation MPJPE: original %.3f mm, exported %.3f mm (change %+.3f mm)\n", a.mpjpe_mm,
                 b.mpjpe_mm, b.mpjpe_mm - a.mpjpe_mm);
  }
  return 0;
}

// Reconstruction figures of a tokenizer on one split of a prepared dataset (the test split by default).
int evaluate(const std::vector<std::string>& argv) {
  moddm::cli::Args args(argv);
  args.allow_only(moddm::cli::with_token_search_flags(
      {"model", "data", "split", "max-clips", "threads", "per-clip", "json"}));
  moddm::configure_torch_threads(args.get_int("threads", 2));
  const int64_t worst_clips = args.get_int("per-clip", 0);
  if (worst_clips < 0) throw std::invalid_argument("--per-clip takes how many of the worst clips to list (0 or more)");
  auto tokenizer = moddm::MotionTokenizer::load(args.require("model"));
  moddm::MotionDatasetOptions options;
  options.captions = false;
  const std::string split = args.get("split", "test");
  auto data = moddm::MotionDataset::load(args.require("data"), split, options);
  // The tokenizer's own normalisation, whatever data it is measured on (another set's Mean/Std would feed it
  // inputs it was never trained on).
  data.set_normalisation(tokenizer.mean(), tokenizer.std());
  const moddm::TokenSearch search = moddm::cli::token_search_flags(args);
  const auto v = moddm::validate_vq(tokenizer.model(), data, args.get_int("max-clips", 0), search);
  std::printf("encoding: %s\n",
              search.candidates == 1
                  ? "nearest code"
                  : ("search of " + std::to_string(search.candidates) + " codes per token, lookahead " +
                     std::to_string(search.lookahead) + " tokens, " + std::to_string(search.passes) + " pass(es)")
                        .c_str());
  std::printf("%s split: %lld clips, %lld frames\nreconstruction %.4f\nMPJPE %.1f mm (global positions)\n"
              "MPJPE %.1f mm (root-aligned per frame)\ncodebook usage %.1f %%\nperplexity %.1f\n",
              split.c_str(), static_cast<long long>(v.clips), static_cast<long long>(v.frames), v.reconstruction,
              v.mpjpe_mm, v.root_aligned_mpjpe_mm, 100 * v.usage, v.perplexity);
  const auto by_source = v.root_aligned_mpjpe_mm_by_source();
  if (by_source.size() > 1)
    for (const auto& [source, mm] : by_source)
      std::printf("  source %s: %.1f mm root-aligned\n", source.empty() ? "(none)" : source.c_str(), mm);
  if (worst_clips > 0) {
    auto clips = v.per_clip;
    std::sort(clips.begin(), clips.end(), [](const auto& a, const auto& b) {
      return a.root_aligned_mpjpe_mm > b.root_aligned_mpjpe_mm;
    });
    clips.resize(std::min<size_t>(clips.size(), worst_clips));
    std::printf("worst clips (root-aligned MPJPE):\n%-24s %-10s %7s %12s %10s\n", "clip", "source", "frames",
                "root-aligned", "global");
    for (const auto& c : clips)
      std::printf("%-24s %-10s %7lld %9.1f mm %7.1f mm\n", c.id.c_str(), c.source.c_str(),
                  static_cast<long long>(c.frames), c.root_aligned_mpjpe_mm, c.mpjpe_mm);
  }
  if (args.has("json")) {
    nlohmann::json out = v.to_json();
    out["split"] = split;
    out["clips_detail"] = nlohmann::json::array();
    for (const auto& c : v.per_clip) out["clips_detail"].push_back(c.to_json());
    std::ofstream file(args.get("json", ""));
    file << out.dump(1) << "\n";
    if (!file) throw std::runtime_error("could not write " + args.get("json", "") + ": check the folder exists and is writable");
  }
  return 0;
}

moddm::cli::RegisterCommand reg_evaluate("tokens evaluate",
                                         "reconstruction MPJPE and codebook usage on a split: --model M --data D "
                                         "[--split test] [--max-clips N] [--per-clip N (list the N worst clips)] [--json FILE (every "
                                         "clip's figures)] [--search N] [--lookahead L] [--passes P]",
                                         evaluate);
moddm::cli::RegisterCommand reg_encode("tokens encode", "motion features (.npy) -> tokens (.txt/.json)", encode);
moddm::cli::RegisterCommand reg_decode("tokens decode", "tokens -> features (.npy) [--joints joints.npy]", decode);
moddm::cli::RegisterCommand reg_export("tokens export", "copy a tokenizer model, --half for fp16 weights",
                                       export_model);

}  // namespace
