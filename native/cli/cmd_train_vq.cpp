// `moddm train vq`: trains the motion tokenizer on a prepared dataset directory.
#include <atomic>
#include <cstdio>

#include "cli/command.h"
#include "cli/distributed_flags.h"
#include "cli/token_search_flags.h"
#include "training/train_vq.h"

namespace {

int run(const std::vector<std::string>& argv) {
  moddm::cli::Args args(argv, {"resume", "freeze-encoder"});
  args.allow_only(moddm::cli::with_distributed_flags(moddm::cli::with_token_search_flags(
      {"data", "model", "iterations", "batch", "window", "short-window", "clip-starts", "width", "code-dim", "codes",
       "lr", "warmup", "trajectory-loss", "root-path-loss", "global-joint-loss", "init-from", "freeze-encoder", "seed",
       "threads", "resume", "val-every", "checkpoint-every", "log-every", "val-clips", "source-weights", "distill-from", "distill-weight",
       "distill-replace", "distill-max-error", "distill-generated"})));
  moddm::TrainVqOptions o;
  o.data_dir = args.require("data");
  o.model_dir = args.require("model");
  o.iterations = args.get_int("iterations", static_cast<int>(o.iterations));
  o.batch = args.get_int("batch", static_cast<int>(o.batch));
  o.window = args.get_int("window", static_cast<int>(o.window));
  o.short_window = args.get_int("short-window", static_cast<int>(o.short_window));
  o.clip_start_fraction = args.get_double("clip-starts", o.clip_start_fraction);
  o.config.width = args.get_int("width", static_cast<int>(o.config.width));
  o.config.code_dim = args.get_int("code-dim", static_cast<int>(o.config.code_dim));
  o.config.codebook_size = args.get_int("codes", static_cast<int>(o.config.codebook_size));
  o.config.trajectory_loss_weight = args.get_double("trajectory-loss", o.config.trajectory_loss_weight);
  o.config.root_path_loss_weight = args.get_double("root-path-loss", o.config.root_path_loss_weight);
  o.config.global_joint_loss_weight = args.get_double("global-joint-loss", o.config.global_joint_loss_weight);
  o.init_from = args.get("init-from", "");
  o.source_weights = moddm::parse_source_weights(args.get("source-weights", ""));
  o.freeze_encoder = args.has("freeze-encoder");
  o.distillation.teacher = args.get("distill-from", "");
  o.distillation.weight = args.get_double("distill-weight", o.distillation.weight);
  o.distillation.replace = args.get_double("distill-replace", o.distillation.replace);
  o.distillation.max_teacher_error_mm = args.get_double("distill-max-error", o.distillation.max_teacher_error_mm);
  o.distillation.generated = args.get("distill-generated", "");
  if (!o.distillation.enabled() && (args.has("distill-weight") || args.has("distill-replace") ||
                                    args.has("distill-max-error") || args.has("distill-generated")))
    throw std::invalid_argument("--distill-weight, --distill-replace, --distill-max-error and --distill-generated need "
                                "--distill-from");
  o.distillation.validate();
  o.lr = args.get_double("lr", o.lr);
  o.warmup = args.get_int("warmup", static_cast<int>(o.warmup));
  o.seed = static_cast<uint64_t>(args.get_int("seed", static_cast<int>(o.seed)));
  o.threads = args.get_int("threads", o.threads);
  o.resume = args.has("resume");
  o.val_every = args.get_int("val-every", static_cast<int>(o.val_every));
  o.checkpoint_every = args.get_int("checkpoint-every", static_cast<int>(o.checkpoint_every));
  o.log_every = args.get_int("log-every", static_cast<int>(o.log_every));
  o.max_val_clips = args.get_int("val-clips", 0);
  o.val_search = moddm::cli::token_search_flags(args);
  o.distributed = moddm::cli::distributed_flags(args);
  o.config.validate();
  if (o.batch <= 0 || o.window <= 0 || o.iterations <= 0 || o.lr <= 0)
    throw std::invalid_argument("--iterations, --batch, --window and --lr must be positive");
  if (o.short_window < 0) throw std::invalid_argument("--short-window must be 0 (skip shorter clips) or positive");
  o.command_line = "moddm train vq";
  for (const auto& a : argv) o.command_line += " " + a;

  std::fprintf(stderr, "moddm train vq: data %s -> model %s%s\n", o.data_dir.c_str(), o.model_dir.c_str(),
               moddm::cli::rank_note(o.distributed).c_str());
  std::fprintf(stderr, "  config %s\n", o.config.to_json().dump().c_str());
  std::fprintf(stderr,
               "  iterations %lld  batch %lld x %lld frames  lr %g (warm-up %lld, cosine decay)  seed %llu  "
               "threads %d  val every %lld  checkpoint every %lld%s\n",
               static_cast<long long>(o.iterations), static_cast<long long>(o.batch),
               static_cast<long long>(o.window), o.lr, static_cast<long long>(o.warmup),
               static_cast<unsigned long long>(o.seed), o.threads, static_cast<long long>(o.val_every),
               static_cast<long long>(o.checkpoint_every), o.resume ? "  (resume)" : "");

  moddm::ProgressBar bar("train vq", o.iterations);
  o.progress = [&bar](int64_t done, int64_t, const std::string& status) {
    bar.update(done, status);
    return true;
  };
  o.log = [](const std::string& line) { std::fprintf(stderr, "\n%s\n", line.c_str()); };
  const moddm::cli::InterruptFlag interrupt;
  o.stop = interrupt.flag();
  moddm::TrainVqResult r = moddm::train_vq(o);
  if (o.distributed.rank > 0) return r.interrupted ? 130 : 0;  // rank 0 reports for all
  bar.finish(r.interrupted ? "interrupted" : "done");
  std::fprintf(stderr, "step %lld, %.0f s of training; best validation at step %lld: MPJPE %.1f mm, "
               "reconstruction %.4f, codebook usage %.1f%%, perplexity %.1f\nmodel: %s/vqvae.json\n",
               static_cast<long long>(r.step), r.seconds, static_cast<long long>(r.best_step), r.best.mpjpe_mm,
               r.best.reconstruction, 100 * r.best.usage, r.best.perplexity, o.model_dir.c_str());
  return r.interrupted ? 130 : 0;
}

moddm::cli::RegisterCommand reg("train vq",
                                "train the motion tokenizer (VQ-VAE): --data DIR --model DIR [--iterations N] [--world-size N --rank R "
                                "--master HOST:PORT (data-parallel, docs/DISTRIBUTED.md)] ...",
                                run);

}  // namespace
