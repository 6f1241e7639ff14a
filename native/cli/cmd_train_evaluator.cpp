// `moddm train evaluator`: trains the metric suite's text and motion encoders (and the action/style classifier)
// on a dataset's training split.
#include <cstdio>

#include "cli/command.h"
#include "cli/distributed_flags.h"
#include "training/train_evaluator.h"

namespace {

int run(const std::vector<std::string>& argv) {
  moddm::cli::Args args(argv);
  args.allow_only(
      moddm::cli::with_distributed_flags({"data", "out", "seed", "iterations", "batch", "lr", "threads", "embed-dim"}));
  moddm::EvaluatorTrainOptions o;
  o.data_dir = args.require("data");
  o.out_dir = args.require("out");
  o.seed = static_cast<uint64_t>(args.get_int("seed", static_cast<int>(o.seed)));
  o.iterations = args.get_int("iterations", static_cast<int>(o.iterations));
  o.batch = args.get_int("batch", static_cast<int>(o.batch));
  o.learning_rate = args.get_double("lr", o.learning_rate);
  o.threads = args.get_int("threads", o.threads);
  o.config.embed_dim = args.get_int("embed-dim", static_cast<int>(o.config.embed_dim));
  if (o.learning_rate <= 0) throw std::invalid_argument("--lr must be positive");
  o.distributed = moddm::cli::distributed_flags(args);
  std::fprintf(stderr, "moddm train evaluator: data %s -> %s  iterations %lld  batch %lld  seed %llu  threads %d%s\n",
               o.data_dir.c_str(), o.out_dir.c_str(), static_cast<long long>(o.iterations),
               static_cast<long long>(o.batch), static_cast<unsigned long long>(o.seed), o.threads,
               moddm::cli::rank_note(o.distributed).c_str());
  moddm::ProgressBar bar("train evaluator", o.iterations);
  moddm::EvaluatorTrainSummary s = moddm::train_evaluator(o, bar.callback());
  if (o.distributed.rank > 0) return 0;  // rank 0 reports for all
  bar.finish();
  std::printf("evaluator written to %s\n", o.out_dir.c_str());
  std::printf("  loss %.4f -> %.4f over %lld iterations (%.1f s)\n", s.first_loss, s.final_loss,
              static_cast<long long>(s.iterations), s.seconds);
  std::printf("  validation: R-precision top-1 %.3f top-3 %.3f, action accuracy %.3f, style accuracy %.3f\n",
              s.val_r_precision_top1, s.val_r_precision_top3, s.val_action_accuracy, s.val_style_accuracy);
  return 0;
}

moddm::cli::RegisterCommand reg("train evaluator",
                                "train the evaluation encoders: --data DIR --out EVAL_DIR [--seed S] [--iterations N] "
                                "[--threads T]",
                                run);

}  // namespace
