// `moddm train diffusion`: trains the text-conditioned discrete diffusion on top of a model directory's VQ-VAE.
#include <atomic>
#include <cstdio>

#include "cli/command.h"
#include "cli/distributed_flags.h"
#include "cli/token_search_flags.h"
#include "training/train_diffusion.h"

namespace {

int run(const std::vector<std::string>& argv) {
  moddm::cli::Args args(argv, {"resume", "sentence-lexicon"});
  args.allow_only(moddm::cli::with_distributed_flags(moddm::cli::with_token_search_flags(
      {"data", "model", "iterations", "stop-after", "batch", "lr", "warmup", "seed", "threads", "resume", "val-every",
       "checkpoint-every", "log-every", "val-samples", "width", "layers", "heads", "text-width", "text-layers", "steps",
       "dropout", "caption-drop", "aux-weight", "min-word-count", "init-from", "word-dropout", "source-weights", "text-encoder", "sentence-layers", "sentence-lexicon", "caption-balance", "action-balance", "keep", "weight-average"})));
  moddm::TrainDiffusionOptions o;
  o.data_dir = args.require("data");
  o.model_dir = args.require("model");
  o.iterations = args.get_int("iterations", int(o.iterations));
  o.stop_after = args.get_int("stop-after", 0);
  if (o.stop_after < 0) throw std::invalid_argument("--stop-after must be a step >= 0 (0: the end of --iterations)");
  o.batch = args.get_int("batch", int(o.batch));
  o.lr = args.get_double("lr", o.lr);
  o.warmup = args.get_int("warmup", int(o.warmup));
  o.seed = uint64_t(args.get_int("seed", int(o.seed)));
  o.threads = args.get_int("threads", o.threads);
  o.resume = args.has("resume");
  o.init_from = args.get("init-from", "");
  o.text_encoder = args.get("text-encoder", "");
  o.sentence_layers = args.get_int("sentence-layers", int(o.sentence_layers));
  if (o.sentence_layers < 0 || o.sentence_layers > 24)
    throw std::invalid_argument("--sentence-layers must be in [0, 24], got " + std::to_string(o.sentence_layers));
  o.sentence_lexicon = args.has("sentence-lexicon");
  o.source_weights = moddm::parse_source_weights(args.get("source-weights", ""));
  o.token_search = moddm::cli::token_search_flags(args, o.token_search);
  o.distributed = moddm::cli::distributed_flags(args);
  o.val_every = args.get_int("val-every", int(o.val_every));
  o.checkpoint_every = args.get_int("checkpoint-every", int(o.checkpoint_every));
  o.log_every = args.get_int("log-every", int(o.log_every));
  o.val_samples = args.get_int("val-samples", int(o.val_samples));
  o.min_word_count = args.get_int("min-word-count", o.min_word_count);
  o.word_dropout = args.get_double("word-dropout", o.word_dropout);
  if (!(o.word_dropout >= 0.0 && o.word_dropout < 1.0))
    throw std::invalid_argument("--word-dropout must be in [0, 1), got " + std::to_string(o.word_dropout));
  const std::string keep = args.get("keep", "best");
  if (keep != "best" && keep != "last")
    throw std::invalid_argument("--keep is 'best' (the step of lowest validation loss, the default) or 'last', got '" +
                                keep + "'");
  o.keep_last = keep == "last";
  o.caption_balance = args.get_double("caption-balance", o.caption_balance);
  if (!(o.caption_balance >= 0.0 && o.caption_balance <= 2.0))
    throw std::invalid_argument("--caption-balance must be an exponent in [0, 2] (0: off, 0.5: a common choice), got " +
                                std::to_string(o.caption_balance));
  o.action_balance = args.get_double("action-balance", o.action_balance);
  if (!(o.action_balance >= 0.0 && o.action_balance <= 2.0))
    throw std::invalid_argument("--action-balance must be an exponent in [0, 2] (0: off, 0.5: a common choice), got " +
                                std::to_string(o.action_balance));
  o.weight_average = args.get_double("weight-average", o.weight_average);
  if (!(o.weight_average == 0.0 || (o.weight_average > 0.0 && o.weight_average < 1.0)))
    throw std::invalid_argument("--weight-average is a decay in (0, 1), e.g. 0.999, or 0 for none; got " +
                                std::to_string(o.weight_average));
  auto& c = o.config;
  c.denoiser.width = args.get_int("width", int(c.denoiser.width));
  c.denoiser.layers = args.get_int("layers", int(c.denoiser.layers));
  c.denoiser.heads = args.get_int("heads", int(c.denoiser.heads));
  c.denoiser.steps = args.get_int("steps", int(c.denoiser.steps));
  c.text.width = args.get_int("text-width", int(c.text.width));
  c.text.layers = args.get_int("text-layers", int(c.text.layers));
  c.text.heads = c.denoiser.heads;
  c.denoiser.dropout = c.text.dropout = args.get_double("dropout", c.denoiser.dropout);
  c.caption_drop = args.get_double("caption-drop", c.caption_drop);
  c.aux_weight = args.get_double("aux-weight", c.aux_weight);
  if (o.batch <= 0 || o.iterations <= 0 || !(o.lr > 0) || o.warmup < 0)
    throw std::invalid_argument("--iterations, --batch and --lr must be positive and --warmup >= 0");
  o.command_line = "moddm train diffusion";
  for (const auto& a : argv) o.command_line += " " + a;

  std::fprintf(stderr, "moddm train diffusion: data %s -> model %s%s\n", o.data_dir.c_str(), o.model_dir.c_str(),
               moddm::cli::rank_note(o.distributed).c_str());
  std::fprintf(stderr,
               "  iterations %lld  batch %lld  lr %g (warm-up %lld, cosine decay)  seed %llu  threads %d  "
               "val every %lld  checkpoint every %lld%s\n",
               (long long)o.iterations, (long long)o.batch, o.lr, (long long)o.warmup, (unsigned long long)o.seed,
               o.threads, (long long)o.val_every, (long long)o.checkpoint_every, o.resume ? "  (resume)" : "");

  moddm::ProgressBar bar("train diffusion", o.iterations);
  o.progress = [&bar](int64_t done, int64_t, const std::string& status) {
    bar.update(done, status);
    return true;
  };
  o.log = [](const std::string& line) { std::fprintf(stderr, "\n%s\n", line.c_str()); };
  const moddm::cli::InterruptFlag interrupt;
  o.stop = interrupt.flag();
  moddm::TrainDiffusionResult r = moddm::train_diffusion(o);
  if (o.distributed.rank > 0) return r.interrupted ? 130 : 0;  // rank 0 reports for all
  bar.finish(r.interrupted ? "interrupted" : "done");
  std::fprintf(stderr,
               "step %lld, %.0f s of training (%.2f it/s); best validation at step %lld: loss %.5f (vb %.5f, "
               "-log p(x0) %.4f)\nmodel: %s/diffusion.json\n",
               (long long)r.step, r.seconds, r.iterations_per_second, (long long)r.best_step, r.best.loss, r.best.vb,
               r.best.aux, o.model_dir.c_str());
  if (r.interrupted) std::fprintf(stderr, "interrupted: continue with the same command and --resume\n");
  return r.interrupted ? 130 : 0;
}

moddm::cli::RegisterCommand reg("train diffusion",
                                "train the text-to-token diffusion: --data DIR --model DIR (holding a trained vqvae) "
                                "[--iterations N] [--stop-after STEP (stop there; --resume goes on)] [--resume] [--world-size N --rank R "
                                "--master HOST:PORT (data-parallel, docs/DISTRIBUTED.md)] [--word-dropout P (share of caption words read as <unk>; "
                                "0 by default, 0.05-0.1 for a new model)] [--text-encoder DIR (read captions through that frozen sentence encoder, "
                                "e.g. models/text_encoder, instead of learning a vocabulary)] [--sentence-layers N (trainable transformer layers "
                                "over that encoder's features; 0 by default)] [--sentence-lexicon (a trainable offset for each word piece of at "
                                "least --min-word-count training captions; --word-dropout is the share read without it)] [--caption-balance E (draw a caption the less often "
                                "the more training captions mean nearly the same, 1/n^E; 0.5 evens out rare kinds of motion)] "
                                "[--action-balance E (draw the captions of clips whose labels.tsv action is rarer than the "
                                "median one (median/n)^E times as often)] [--keep best|last (the model written: at the "
                                "lowest validation loss, or at the last validation)] [--weight-average D (validate and save a "
                                "moving average of the weights, decay D, e.g. 0.999)] ...",
                                run);

}  // namespace
