#include <cstdio>

#include "cli/command.h"
#include "dataset/dataset_prepare.h"

namespace {

int run_prepare(const std::vector<std::string>& raw) {
  moddm::cli::Args args(raw, {"no-mirror"});
  args.allow_only({"captions", "preset", "no-mirror", "captions-per-clip", "val", "test", "seed", "threads"});
  if (args.positional().size() < 2) {
    std::fprintf(stderr,
                 "usage: moddm prepare [NAME=]SRC [[NAME=]SRC ...] OUT [--captions FILE.csv|.tsv] [--preset NAME|auto]\n"
                 "                     [--no-mirror]\n"
                 "                     [--captions-per-clip N] [--val 0.05] [--test 0.15] [--seed N] [--threads N]\n"
                 "SRC: a folder of .bvh files with Bandai-Namco labels (.json + cfg/), or with a captions file\n"
                 "     (columns: file, caption[, start_s, end_s], or named in a header, with an optional split);\n"
                 "     a files.tsv beside it gives each file's format (bvh, or amc with its ASF skeleton) and\n"
                 "     frame rate (file_fps), as in the CMU set. OUT: the dataset folder to write.\n"
                 "Several sources merge into one set: clip ids are kept (a clash is an error), labels.tsv's dataset\n"
                 "column names each clip's source (NAME, or the folder's name), every source keeps its own split\n"
                 "rule, and Mean/Std cover the merged training split. --captions applies to one source only.\n");
    return 2;
  }
  moddm::PrepareOptions options;
  const auto& positional = args.positional();
  for (size_t i = 0; i + 1 < positional.size(); ++i) options.sources.push_back(moddm::parse_prepare_source(positional[i]));
  options.source_dir = options.sources.front().dir;
  options.output_dir = positional.back();
  options.captions_file = args.get("captions", "");
  options.skeleton_preset = args.get("preset", "auto");
  options.mirror = !args.has("no-mirror");
  options.captions_per_clip = args.get_int("captions-per-clip", options.captions_per_clip);
  options.val_fraction = args.get_double("val", options.val_fraction);
  options.test_fraction = args.get_double("test", options.test_fraction);
  options.seed = static_cast<uint64_t>(args.get_int("seed", 0));
  options.threads = args.get_int("threads", options.threads);
  moddm::ProgressBar bar("prepare", 0);
  const moddm::PrepareSummary summary = moddm::prepare_dataset(options, bar.callback());
  bar.finish();
  std::printf("%s", summary.to_text().c_str());
  return 0;
}

const moddm::cli::RegisterCommand reg("prepare", "prepare a HumanML3D-layout dataset from BVH motion capture",
                                      run_prepare);

}  // namespace
