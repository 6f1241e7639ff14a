// `moddm eval`: the metric suite (R-precision, FID, MM-Dist, Diversity, MultiModality, classifier accuracy and
// physical figures) over real, reconstructed and generated test motions; Markdown table and JSON.
#include <cstdio>
#include <fstream>
#include <memory>
#include <sstream>

#include "cli/command.h"
#include "cli/token_search_flags.h"
#include "eval/evaluation.h"

namespace {

std::vector<std::string> split_list(const std::string& s) {
  std::vector<std::string> out;
  std::stringstream ss(s);
  std::string item;
  while (std::getline(ss, item, ','))
    if (!item.empty()) out.push_back(item);
  return out;
}

int run(const std::vector<std::string>& argv) {
  moddm::cli::Args args(argv);
  args.allow_only(moddm::cli::with_token_search_flags(
      {"data", "model", "evaluator", "json", "markdown", "repeats", "rows", "guidance-sweep", "texts", "guidance",
       "truncation", "seed", "threads", "pool", "mm-texts", "mm-generations", "mm-pairs", "diversity-pairs",
       "model-t200", "model-t50", "split", "pieces"}));
  moddm::EvalOptions o;
  o.data_dir = args.require("data");
  o.evaluator_dir = args.require("evaluator");
  o.model_dir = args.get("model", "");
  o.model_t200_dir = args.get("model-t200", "");
  o.model_t50_dir = args.get("model-t50", "");
  o.split = args.get("split", o.split);
  o.recon_search = moddm::cli::token_search_flags(args, o.recon_search);
  if (args.has("rows")) o.rows = split_list(args.get("rows", ""));
  for (const std::string& s : split_list(args.get("guidance-sweep", ""))) {
    try {
      o.guidance_sweep.push_back(std::stod(s));
    } catch (const std::logic_error&) {
      throw std::invalid_argument("--guidance-sweep expects numbers separated by commas, got '" + s + "'");
    }
  }
  o.texts = args.get_int("texts", static_cast<int>(o.texts));
  o.repeats = args.get_int("repeats", o.repeats);
  if (args.has("guidance")) o.guidance = args.get_double("guidance", 0);
  if (args.has("truncation")) o.truncation = args.get_double("truncation", 1);
  const std::string pieces = args.get("pieces", "off");
  if (pieces != "on" && pieces != "off") throw std::invalid_argument("--pieces takes on or off, got " + pieces);
  o.pieces = pieces == "on";
  o.seed = static_cast<uint64_t>(args.get_int("seed", static_cast<int>(o.seed)));
  o.threads = args.get_int("threads", o.threads);
  o.pool = args.get_int("pool", o.pool);
  o.mm_texts = args.get_int("mm-texts", static_cast<int>(o.mm_texts));
  o.mm_generations = args.get_int("mm-generations", static_cast<int>(o.mm_generations));
  o.mm_pairs = args.get_int("mm-pairs", o.mm_pairs);
  o.diversity_pairs = args.get_int("diversity-pairs", o.diversity_pairs);

  std::fprintf(stderr, "moddm eval: %s split, %lld texts, %d repeats, pools of %d, seed %llu\n", o.split.c_str(),
               static_cast<long long>(o.texts), o.repeats, o.pool, static_cast<unsigned long long>(o.seed));
  std::unique_ptr<moddm::ProgressBar> bar;
  auto progress = [&bar](int64_t done, int64_t total, const std::string& status) {
    if (!bar) bar = std::make_unique<moddm::ProgressBar>("eval", total);
    bar->update(done, status);
    return true;
  };
  auto log = [](const std::string& line) { std::fprintf(stderr, "%s\n", line.c_str()); };
  moddm::EvalReport report = moddm::run_evaluation(o, progress, log);
  if (bar) bar->finish();
  std::string markdown = report.to_markdown();
  std::printf("%s", markdown.c_str());
  if (args.has("json")) {
    std::ofstream out(args.get("json", ""));
    if (!out) throw std::runtime_error("cannot write " + args.get("json", ""));
    out << report.to_json().dump(2) << "\n";
  }
  if (args.has("markdown")) {
    std::ofstream out(args.get("markdown", ""));
    if (!out) throw std::runtime_error("cannot write " + args.get("markdown", ""));
    out << markdown;
  }
  return 0;
}

moddm::cli::RegisterCommand reg("eval",
                                "evaluate a model: --data DIR --model MODEL_DIR --evaluator EVAL_DIR [--json out.json] "
                                "[--split test|val] [--repeats 20] "
                                "[--rows real,recon,moddm,noguide,t200,t50,fast25,continued] "
                                "[--guidance-sweep 1,2,3,4,5,6 (with --split val)] [--guidance S] [--texts N] "
                                "[--mm-texts N] [--pieces on|off (long clauses in pieces, as moddm generate --pieces on; default off)] "
                                "[--search 1 (recon row: nearest-code encoding) --lookahead L --passes P]",
                                run);

}  // namespace
