#include "training/train_vq.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iomanip>
#include <optional>
#include <sstream>

#include <ATen/CPUGeneratorImpl.h>

#include "models/model_file.h"
#include "models/torch_runtime.h"
#include "training/trainer.h"

namespace fs = std::filesystem;

namespace moddm {
namespace {

constexpr const char* kCsvHeader =
    "step,seconds,lr,loss,reconstruction,joints,trajectory,root_path,global_joints,commitment,perplexity,distillation,distilled_share,val_reconstruction,val_mpjpe_mm,"
    "val_root_aligned_mpjpe_mm,val_usage_pct,val_perplexity";

// What the model must be built as before the checkpoint's weights and optimiser state can load into it.
struct CheckpointSetup {
  VqConfig config;
  bool freeze_encoder = false;
  torch::Tensor mean, std;  // undefined in checkpoints written before they were stored: the dataset's
};

CheckpointSetup checkpoint_setup(const CheckpointFile& file) {
  CheckpointSetup setup;
  file.read([&](torch::serialize::InputArchive& archive) {
    torch::Tensor config, frozen, mean, std;
    archive.read("config", config);
    setup.config = VqConfig::from_json(nlohmann::json::parse(tensor_string(config)));
    if (archive.try_read("freeze_encoder", frozen)) setup.freeze_encoder = frozen.item<bool>();
    if (archive.try_read("mean", mean) && archive.try_read("std", std)) setup.mean = mean, setup.std = std;
  });
  return setup;
}

// The trained model's architecture with the losses asked for now.
VqConfig with_architecture_of(const VqConfig& trained, const VqConfig& requested) {
  VqConfig c = trained;
  c.commitment_beta = requested.commitment_beta;
  c.joint_loss_weight = requested.joint_loss_weight;
  c.trajectory_loss_weight = requested.trajectory_loss_weight;
  c.root_path_loss_weight = requested.root_path_loss_weight;
  c.global_joint_loss_weight = requested.global_joint_loss_weight;
  return c;
}

}  // namespace

TrainVqResult train_vq(const TrainVqOptions& o) {
  if (o.iterations <= 0 || o.batch <= 0) throw std::invalid_argument("--iterations and --batch must be positive");
  o.distributed.check_batch(o.batch);  // refused before the rendezvous
  const Distributed ranks(o.distributed);
  const auto log = [&](const std::string& s) {
    if (o.log && ranks.is_main()) o.log(s);
  };
  configure_torch_threads(o.threads);
  fs::create_directories(o.model_dir);
  const CheckpointFile checkpoint((fs::path(o.model_dir) / kVqCheckpoint).string(), "best_mpjpe");
  const std::string log_path = (fs::path(o.model_dir) / kVqTrainLog).string();

  VqConfig config = o.config;
  bool freeze = o.freeze_encoder;
  const bool resuming = o.resume && fs::exists(checkpoint.path());
  if (o.resume && !resuming) log("no checkpoint at " + checkpoint.path() + "; starting afresh");
  std::optional<MotionTokenizer> initial;
  torch::Tensor keep_mean, keep_std;  // the normalisation to train with, when not the dataset's
  if (resuming) {
    CheckpointSetup setup = checkpoint_setup(checkpoint);
    config = setup.config;
    freeze = setup.freeze_encoder;
    keep_mean = setup.mean;
    keep_std = setup.std;
  } else if (!o.init_from.empty()) {
    initial = MotionTokenizer::load(o.init_from);
    config = with_architecture_of(initial->config(), o.config);
  }
  if (freeze && !resuming && !initial)
    throw std::invalid_argument("--freeze-encoder needs --init-from: a fresh encoder has nothing to keep");
  if (o.window % config.frames_per_token() != 0 || o.short_window % config.frames_per_token() != 0)
    throw std::invalid_argument("--window and --short-window must be multiples of " +
                                std::to_string(config.frames_per_token()));

  MotionDatasetOptions train_options;
  train_options.captions = false;
  train_options.min_frames = config.frames_per_token();
  MotionDataset train = MotionDataset::load(o.data_dir, "train", train_options);
  MotionDataset val = MotionDataset::load(o.data_dir, "val", train_options);
  if (initial) {
    keep_mean = initial->mean();
    keep_std = initial->std();
    const auto same = [](const torch::Tensor& a, const torch::Tensor& b) { return torch::allclose(a, b, 1e-5, 1e-7); };
    if (!same(keep_mean, train.mean()) || !same(keep_std, train.std()))
      log("note: " + o.data_dir + "/Mean.npy and Std.npy differ from " + o.init_from +
          "'s normalisation; training keeps the model's (largest difference: mean " +
          format_figure((keep_mean - train.mean()).abs().max().item<double>(), 3) + ", std ratio " +
          format_figure(torch::maximum(keep_std / train.std(), train.std() / keep_std).max().item<double>(), 3) +
          "), so its codes keep their meaning");
  }
  if (keep_mean.defined()) {
    train.set_normalisation(keep_mean, keep_std);
    val.set_normalisation(keep_mean, keep_std);
  }

  torch::manual_seed(o.seed);
  VqVae model(config);
  if (initial) {
    model_file::assign_module_tensors(*model, model_file::module_tensors(*initial->model()), o.init_from);
    log("initialised from " + o.init_from);
  }
  if (freeze) model->freeze_encoder();
  model->train();
  std::optional<DecoderDistillation> distillation;
  if (o.distillation.enabled()) {
    distillation.emplace(o.distillation, *model, train.mean(), train.std());
    log("distilling " + o.distillation.teacher + "'s decoding of windows it reconstructs within " +
        format_figure(o.distillation.max_teacher_error_mm, 3) + " mm");
  }
  std::vector<torch::Tensor> trained;
  for (const auto& p : model->parameters())
    if (p.requires_grad()) trained.push_back(p);
  torch::optim::AdamW optimizer(trained, torch::optim::AdamWOptions(o.lr).weight_decay(o.weight_decay));
  // A short window as long as the window leaves no clip for short batches.
  const int64_t short_window = std::min(o.short_window, o.window);
  WindowSampler sampler(train, o.window, o.seed, short_window, o.clip_start_fraction, o.source_weights);
  {
    std::ostringstream line;
    if (!o.source_weights.empty()) {
      line << "  source weights:";
      for (const auto& [name, w] : resolve_source_weights(train, o.source_weights)) line << " " << name << " " << format_figure(w, 3);
      log(line.str());
      line.str("");
    }
    line << std::fixed << std::setprecision(1) << "  windows: " << sampler.eligible_clips() << " clips of >= "
         << o.window << " rows; " << sampler.short_clips() << " shorter clips in "
         << 100.0 * sampler.short_batch_fraction() << "% of the batches (" << short_window << " rows)";
    if (sampler.skipped_clips() > 0)
      line << "; " << sampler.skipped_clips() << " clips (" << 100.0 * sampler.skipped_frame_fraction()
           << "% of the frames) too short for either and never sampled";
    log(line.str());
  }
  TrainingState state;
  const auto write_extra = [&](torch::serialize::OutputArchive& archive) {
    archive.write("config", string_tensor(model->config().to_json().dump()));
    archive.write("torch_rng", at::detail::getDefaultCPUGenerator().get_state());
    archive.write("sampler_rng", string_tensor(sampler.state()));
    archive.write("freeze_encoder", torch::tensor(model->encoder_frozen()));
    // The normalisation the run trains with (an --init-from model's own may differ from the dataset's).
    archive.write("mean", train.mean());
    archive.write("std", train.std());
  };
  if (resuming) {
    state = checkpoint.load(*model, optimizer, [&](torch::serialize::InputArchive& archive) {
      at::Generator generator = at::detail::getDefaultCPUGenerator();  // a handle sharing the default generator
      generator.set_state(model_file::read_archive_tensor(archive, "torch_rng"));
      sampler.set_state(tensor_string(model_file::read_archive_tensor(archive, "sampler_rng")));
    });
    log("resumed from " + checkpoint.path() + " at step " + std::to_string(state.step));
  }
  const auto csv = open_training_log(log_path, kCsvHeader, resuming, state.step, ranks);
  if (state.step >= o.iterations)
    log("checkpoint is at step " + std::to_string(state.step) + " >= --iterations; nothing to train");
  if (ranks.world_size() > 1) {
    model->quantizer()->set_shards(std::shared_ptr<const BatchShards>(&ranks, [](const BatchShards*) {}));
    log("data-parallel: " + std::to_string(ranks.world_size()) + " ranks, " + std::to_string(o.batch / ranks.world_size()) +
        " rows of each batch of " + std::to_string(o.batch) + " per rank");
  }

  nlohmann::json summary = {{"data_dir", fs::absolute(o.data_dir).string()},
                            {"train_clips", train.size()},
                            {"train_frames", train.total_frames()},
                            {"val_clips", val.size()},
                            {"command_line", o.command_line},
                            {"batch", o.batch},
                            {"window", o.window},
                            {"short_window", short_window},
                            {"clip_start_fraction", o.clip_start_fraction},
                            {"val_search", o.val_search.to_json()},
                            {"lr", o.lr},
                            {"seed", o.seed},
                            {"init_from", o.init_from.empty() ? nlohmann::json() : nlohmann::json(fs::absolute(o.init_from).string())},
                            {"freeze_encoder", freeze}};
  if (!o.source_weights.empty()) summary["source_weights"] = resolve_source_weights(train, o.source_weights);
  if (o.distillation.enabled()) summary["distillation"] = o.distillation.to_json();
  TrainVqResult result;
  result.best_step = state.best_step;
  TrainerOptions to = trainer_options(o);
  Trainer trainer(to, {o.lr, o.warmup, o.iterations, o.final_lr_fraction}, optimizer, state, ranks, csv.get());

  // Every rank validates (the same clips, the same result), so that none waits on rank 0 past the timeout.
  const auto run_validation = [&](int64_t step) {
    VqValidation v = validate_vq(model, val, o.max_val_clips, o.val_search);
    result.last = v;
    char line[256];
    std::snprintf(line, sizeof line,
                  "step %lld val: reconstruction %.4f  MPJPE %.1f mm (root-aligned %.1f mm)  codebook usage %.1f%%  "
                  "perplexity %.1f",
                  static_cast<long long>(step), v.reconstruction, v.mpjpe_mm, v.root_aligned_mpjpe_mm, 100 * v.usage,
                  v.perplexity);
    std::string message = line;
    const auto by_source = v.root_aligned_mpjpe_mm_by_source();
    if (by_source.size() > 1) {
      message += "  root-aligned by source:";
      for (const auto& [source, mm] : by_source) {
        std::snprintf(line, sizeof line, " %s %.1f mm", source.empty() ? "(none)" : source.c_str(), mm);
        message += line;
      }
    }
    if (trainer.improves(step, v.mpjpe_mm)) {
      result.best = v;
      result.best_step = step;
      nlohmann::json s = summary;
      s["iterations"] = step;
      s["seconds"] = trainer.elapsed();
      s["validation"] = v.to_json();
      if (ranks.is_main()) save_vqvae(o.model_dir, model, train.mean(), train.std(), s);
      message += "  (best: saved)";
    }
    log(message);
    return v;
  };

  Trainer::Hooks hooks;
  hooks.step = [&](int64_t, double) {
    torch::Tensor x = ranks.shard_rows(sampler.sample(o.batch));
    auto [recon, loss] = model->forward(x, train.mean(), train.std());
    DistillationLoss distilled{torch::zeros({}), 0.0};
    if (distillation) distilled = distillation->loss(*model, x, loss.tokens);
    optimizer.zero_grad();
    (loss.total + o.distillation.weight * distilled.loss).backward();
    ranks.average_gradients(trained);
    torch::nn::utils::clip_grad_norm_(model->parameters(), o.clip_grad_norm);
    optimizer.step();
    // Each rank's mean over its equal share: its part of the whole batch's mean.
    const double share = 1.0 / ranks.world_size();
    std::vector<double> figures;
    for (const torch::Tensor* t : {&loss.total, &loss.reconstruction, &loss.joints, &loss.trajectory, &loss.root_path,
                                   &loss.global_joints, &loss.commitment, &loss.perplexity})
      figures.push_back(t->item<double>() * share);
    figures.push_back(distilled.loss.item<double>() * share);
    figures.push_back(distilled.distilled_share * share);
    return figures;
  };
  hooks.status = [](const std::vector<double>& f, double lr) {
    char status[96];
    std::snprintf(status, sizeof status, "loss %.4f ppl %.0f lr %.1e", f[0], f[7], lr);
    return std::string(status);
  };
  hooks.row = [&](const Trainer::Hooks::Row& r) {
    std::string row = std::to_string(r.step) + "," + format_figure(trainer.elapsed(), 8) + "," + format_figure(r.lr);
    for (double m : r.means) row += "," + format_figure(m);
    if (r.validating) {
      VqValidation v = run_validation(r.step);
      row += "," + format_figure(v.reconstruction) + "," + format_figure(v.mpjpe_mm) + "," +
             format_figure(v.root_aligned_mpjpe_mm) + "," + format_figure(100 * v.usage) + "," + format_figure(v.perplexity);
    } else {
      row += ",,,,,";
    }
    return row;
  };
  hooks.save_checkpoint = [&] { checkpoint.save(*model, optimizer, trainer.state(), write_extra); };
  // A model directory always holds a model, even when the run stopped before its first validation; that
  // validation is the best so far, and the checkpoint written next must know it or a resumed run overwrites it.
  hooks.finish = [&](int64_t step, bool) {
    if (!fs::exists(fs::path(o.model_dir) / kVqManifest) && step > 0) run_validation(step);
  };
  result.interrupted = trainer.run(hooks);
  result.codebook = model->quantizer()->codebook().clone();
  result.step = state.step;
  result.seconds = state.seconds;
  return result;
}

}  // namespace moddm
