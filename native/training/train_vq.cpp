#include "training/train_vq.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <optional>
#include <set>
#include <sstream>
#include <cstring>

#include <ATen/CPUGeneratorImpl.h>

#include "training/training_log.h"
#include "models/model_file.h"
#include "models/torch_runtime.h"
#include "motion/feature_codec.h"

namespace fs = std::filesystem;

namespace moddm {
namespace {

constexpr const char* kCsvHeader =
    "step,seconds,lr,loss,reconstruction,joints,trajectory,root_path,global_joints,commitment,perplexity,val_reconstruction,val_mpjpe_mm,"
    "val_root_aligned_mpjpe_mm,val_usage_pct,val_perplexity";

torch::Tensor string_tensor(const std::string& s) {
  torch::Tensor t = torch::empty({static_cast<int64_t>(s.size())}, torch::kUInt8);
  std::memcpy(t.data_ptr<uint8_t>(), s.data(), s.size());
  return t;
}

std::string tensor_string(const torch::Tensor& t) {
  torch::Tensor c = t.contiguous();
  return std::string(reinterpret_cast<const char*>(c.data_ptr<uint8_t>()), c.numel());
}

struct Checkpoint {
  int64_t step = 0;
  double seconds = 0;
  double best_mpjpe = INFINITY;
  int64_t best_step = -1;
};

void save_checkpoint(const std::string& path, VqVae& model, const torch::optim::Optimizer& optimizer,
                     const WindowSampler& sampler, const Checkpoint& c, const MotionDataset& train) {
  torch::serialize::OutputArchive archive, weights, optim;
  for (const auto& [name, t] : model_file::module_tensors(*model)) weights.write(name, t.detach());
  optimizer.save(optim);
  archive.write("model", weights);
  archive.write("optimizer", optim);
  archive.write("config", string_tensor(model->config().to_json().dump()));
  archive.write("step", torch::tensor(c.step, torch::kLong));
  archive.write("seconds", torch::tensor(c.seconds, torch::kFloat64));
  archive.write("best_mpjpe", torch::tensor(c.best_mpjpe, torch::kFloat64));
  archive.write("best_step", torch::tensor(c.best_step, torch::kLong));
  archive.write("torch_rng", at::detail::getDefaultCPUGenerator().get_state());
  archive.write("sampler_rng", string_tensor(sampler.state()));
  archive.write("freeze_encoder", torch::tensor(model->encoder_frozen()));
  // The normalisation the run trains with (an --init-from model's own may differ from the dataset's).
  archive.write("mean", train.mean());
  archive.write("std", train.std());
  std::string tmp = path + ".tmp";
  archive.save_to(tmp);
  fs::rename(tmp, path);
}

// What the model must be built as before the checkpoint's weights and optimiser state can load into it.
struct CheckpointSetup {
  VqConfig config;
  bool freeze_encoder = false;
  torch::Tensor mean, std;  // undefined in checkpoints written before they were stored: the dataset's
};

CheckpointSetup checkpoint_setup(const std::string& path) {
  try {
    torch::serialize::InputArchive archive;
    archive.load_from(path);
    torch::Tensor config, frozen;
    archive.read("config", config);
    CheckpointSetup setup{VqConfig::from_json(nlohmann::json::parse(tensor_string(config)))};
    if (archive.try_read("freeze_encoder", frozen)) setup.freeze_encoder = frozen.item<bool>();
    torch::Tensor mean, std;
    if (archive.try_read("mean", mean) && archive.try_read("std", std)) setup.mean = mean, setup.std = std;
    return setup;
  } catch (const c10::Error& e) {
    throw std::runtime_error("checkpoint " + path + " is truncated or corrupt; delete it to start afresh");
  }
}

Checkpoint load_checkpoint(const std::string& path, VqVae& model, torch::optim::Optimizer& optimizer,
                           WindowSampler& sampler) {
  Checkpoint c;
  try {
    torch::serialize::InputArchive archive, optim;
    archive.load_from(path);
    model_file::assign_module_tensors(*model, model_file::read_archive_tensors(archive, "model"), path);
    archive.read("optimizer", optim);
    optimizer.load(optim);
    const auto read = [&archive](const char* key) { return model_file::read_archive_tensor(archive, key); };
    c.step = read("step").item<int64_t>();
    c.seconds = read("seconds").item<double>();
    c.best_mpjpe = read("best_mpjpe").item<double>();
    c.best_step = read("best_step").item<int64_t>();
    at::Generator generator = at::detail::getDefaultCPUGenerator();  // a handle sharing the default generator
    generator.set_state(read("torch_rng"));
    sampler.set_state(tensor_string(read("sampler_rng")));
  } catch (const c10::Error& e) {
    throw std::runtime_error("checkpoint " + path + " is truncated or corrupt (" +
                             std::string(e.what_without_backtrace()).substr(0, 160) +
                             "); delete it to start afresh");
  }
  return c;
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

std::string format_double(double v, int precision = 6) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*g", precision, v);
  return buf;
}

}  // namespace

nlohmann::json VqValidation::to_json() const {
  return {{"reconstruction", reconstruction}, {"mpjpe_mm", mpjpe_mm}, {"root_aligned_mpjpe_mm", root_aligned_mpjpe_mm},
          {"codebook_usage", usage},
          {"perplexity", perplexity}, {"clips", clips}, {"frames", frames}};
}

VqValidation validate_vq(VqVae& model, const MotionDataset& val, int64_t max_clips, const TokenSearch& search) {
  torch::NoGradGuard no_grad;
  const bool was_training = model->is_training();
  model->eval();
  const int64_t f = model->config().frames_per_token();
  const int64_t k = model->config().codebook_size;
  torch::Tensor counts = torch::zeros({k}, torch::kLong);
  double recon_sum = 0, joint_error_sum = 0, aligned_error_sum = 0;
  int64_t joint_count = 0;
  VqValidation out;
  size_t n = max_clips > 0 ? std::min<size_t>(val.size(), max_clips) : val.size();
  for (size_t i = 0; i < n; ++i) {
    int64_t rows = val.clip(i).length / f * f;
    if (rows == 0) continue;
    torch::Tensor raw = val.clip_tensor(i).narrow(0, 0, rows);
    torch::Tensor x = val.normalise(raw).unsqueeze(0);
    torch::Tensor tokens = model->encode(x, val.mean(), val.std(), search);
    torch::Tensor recon = model->decode(tokens);
    recon_sum += torch::smooth_l1_loss(recon, x).item<double>() * rows;
    counts += torch::bincount(tokens.view(-1), {}, k);

    torch::Tensor decoded = (recon.squeeze(0) * val.std() + val.mean()).to(torch::kFloat64).contiguous();
    Features decoded_features = Eigen::Map<const Features>(decoded.data_ptr<double>(), rows, kFeatureDim);
    torch::Tensor real = raw.to(torch::kFloat64).contiguous();
    Features real_features = Eigen::Map<const Features>(real.data_ptr<double>(), rows, kFeatureDim);
    Joints a = features_to_joints(decoded_features), b = features_to_joints(real_features);
    for (Eigen::Index r = 0; r < a.rows(); ++r) {
      const Eigen::RowVector3d root_error = a.row(r).segment<3>(0) - b.row(r).segment<3>(0);
      for (int j = 0; j < kNumJoints; ++j) {
        const Eigen::RowVector3d error = a.row(r).segment<3>(3 * j) - b.row(r).segment<3>(3 * j);
        joint_error_sum += error.norm();
        aligned_error_sum += (error - root_error).norm();
        ++joint_count;
      }
    }
    ++out.clips;
    out.frames += rows;
  }
  if (out.frames == 0) throw std::runtime_error("no validation clip has at least " + std::to_string(f) + " frames");
  out.reconstruction = recon_sum / out.frames;
  out.mpjpe_mm = 1000.0 * joint_error_sum / std::max<int64_t>(joint_count, 1);
  out.root_aligned_mpjpe_mm = 1000.0 * aligned_error_sum / std::max<int64_t>(joint_count, 1);
  out.usage = (counts > 0).sum().item<double>() / k;
  torch::Tensor p = counts.to(torch::kFloat64) / counts.sum().item<double>();
  out.perplexity = torch::exp(-(p * torch::log(p + 1e-12)).sum()).item<double>();
  if (was_training) model->train();
  return out;
}

double vq_learning_rate(const TrainVqOptions& o, int64_t step) {
  if (step < o.warmup) return o.lr * (step + 1) / static_cast<double>(o.warmup);
  double span = std::max<int64_t>(o.iterations - o.warmup, 1);
  double progress = std::min(1.0, (step - o.warmup) / span);
  double floor = o.final_lr_fraction;
  return o.lr * (floor + (1.0 - floor) * 0.5 * (1.0 + std::cos(M_PI * progress)));
}

TrainVqResult train_vq(const TrainVqOptions& o) {
  if (o.iterations <= 0 || o.batch <= 0) throw std::invalid_argument("--iterations and --batch must be positive");
  const auto log = [&](const std::string& s) {
    if (o.log) o.log(s);
  };
  configure_torch_threads(o.threads);
  fs::create_directories(o.model_dir);
  const std::string checkpoint_path = (fs::path(o.model_dir) / kVqCheckpoint).string();
  const std::string log_path = (fs::path(o.model_dir) / kVqTrainLog).string();

  VqConfig config = o.config;
  bool freeze = o.freeze_encoder;
  const bool resuming = o.resume && fs::exists(checkpoint_path);
  if (o.resume && !resuming) log("no checkpoint at " + checkpoint_path + "; starting afresh");
  std::optional<MotionTokenizer> initial;
  torch::Tensor keep_mean, keep_std;  // the normalisation to train with, when not the dataset's
  if (resuming) {
    CheckpointSetup setup = checkpoint_setup(checkpoint_path);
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
          format_double((keep_mean - train.mean()).abs().max().item<double>(), 3) + ", std ratio " +
          format_double(torch::maximum(keep_std / train.std(), train.std() / keep_std).max().item<double>(), 3) +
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
      for (const auto& [name, w] : resolve_source_weights(train, o.source_weights)) line << " " << name << " " << format_double(w, 3);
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
  Checkpoint state;
  if (resuming) {
    state = load_checkpoint(checkpoint_path, model, optimizer, sampler);
    log("resumed from " + checkpoint_path + " at step " + std::to_string(state.step));
    truncate_training_log(log_path, state.step);
  } else {
    model_file::write_text_atomic(log_path, std::string(kCsvHeader) + "\n");
  }
  if (state.step >= o.iterations)
    log("checkpoint is at step " + std::to_string(state.step) + " >= --iterations; nothing to train");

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
  TrainVqResult result;
  result.best_step = state.best_step;
  std::ofstream csv(log_path, std::ios::app);
  const auto started = std::chrono::steady_clock::now();
  const double seconds_before = state.seconds;
  const auto elapsed = [&] {
    return seconds_before + std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
  };
  double sum_loss = 0, sum_recon = 0, sum_joints = 0, sum_trajectory = 0, sum_path = 0, sum_global = 0;
  double sum_commit = 0, sum_ppl = 0;
  int64_t sum_n = 0;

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
    if (v.mpjpe_mm < state.best_mpjpe) {
      state.best_mpjpe = v.mpjpe_mm;
      state.best_step = step;
      result.best = v;
      result.best_step = step;
      nlohmann::json s = summary;
      s["iterations"] = step;
      s["seconds"] = elapsed();
      s["validation"] = v.to_json();
      save_vqvae(o.model_dir, model, train.mean(), train.std(), s);
      message += "  (best: saved)";
    }
    log(message);
    return v;
  };

  int64_t step = state.step;
  while (step < o.iterations) {
    if (o.stop && o.stop->load()) {
      result.interrupted = true;
      break;
    }
    const double lr = vq_learning_rate(o, step);
    for (auto& group : optimizer.param_groups())
      static_cast<torch::optim::AdamWOptions&>(group.options()).lr(lr);
    torch::Tensor x = sampler.sample(o.batch);
    auto [recon, loss] = model->forward(x, train.mean(), train.std());
    optimizer.zero_grad();
    loss.total.backward();
    torch::nn::utils::clip_grad_norm_(model->parameters(), o.clip_grad_norm);
    optimizer.step();
    ++step;

    const double l = loss.total.item<double>();
    if (!std::isfinite(l))
      throw std::runtime_error("training diverged (loss " + format_double(l) + ") at step " + std::to_string(step) +
                               "; lower --lr or resume from the last checkpoint");
    sum_loss += l;
    sum_recon += loss.reconstruction.item<double>();
    sum_joints += loss.joints.item<double>();
    sum_trajectory += loss.trajectory.item<double>();
    sum_path += loss.root_path.item<double>();
    sum_global += loss.global_joints.item<double>();
    sum_commit += loss.commitment.item<double>();
    sum_ppl += loss.perplexity.item<double>();
    ++sum_n;

    const bool last = step == o.iterations;
    const bool do_val = (o.val_every > 0 && step % o.val_every == 0) || last;
    const bool do_log = (o.log_every > 0 && step % o.log_every == 0) || do_val;
    if (do_log) {
      std::string row = std::to_string(step) + "," + format_double(elapsed(), 8) + "," + format_double(lr) + "," +
                        format_double(sum_loss / sum_n) + "," + format_double(sum_recon / sum_n) + "," +
                        format_double(sum_joints / sum_n) + "," + format_double(sum_trajectory / sum_n) + "," + format_double(sum_path / sum_n) + "," +
                        format_double(sum_global / sum_n) + "," + format_double(sum_commit / sum_n) + "," +
                        format_double(sum_ppl / sum_n);
      if (do_val) {
        VqValidation v = run_validation(step);
        row += "," + format_double(v.reconstruction) + "," + format_double(v.mpjpe_mm) + "," +
               format_double(v.root_aligned_mpjpe_mm) + "," + format_double(100 * v.usage) + "," + format_double(v.perplexity);
      } else {
        row += ",,,,,";
      }
      csv << row << "\n";
      csv.flush();
      sum_loss = sum_recon = sum_joints = sum_trajectory = sum_path = sum_global = sum_commit = sum_ppl = 0;
      sum_n = 0;
    }
    if ((o.checkpoint_every > 0 && step % o.checkpoint_every == 0) || last) {
      state.step = step;
      state.seconds = elapsed();
      save_checkpoint(checkpoint_path, model, optimizer, sampler, state, train);
    }
    if (o.progress) {
      char status[96];
      std::snprintf(status, sizeof status, "loss %.4f ppl %.0f lr %.1e", l, loss.perplexity.item<double>(), lr);
      if (!o.progress(step, o.iterations, status)) {
        result.interrupted = true;
        break;
      }
    }
  }
  // A model directory always holds a model, even when the run stopped before its first validation; that
  // validation is the best so far, and the checkpoint written next must know it or a resumed run overwrites it.
  if (!fs::exists(fs::path(o.model_dir) / kVqManifest) && step > 0) run_validation(step);
  state.step = step;
  state.seconds = elapsed();
  if (result.interrupted) {
    save_checkpoint(checkpoint_path, model, optimizer, sampler, state, train);
    log("interrupted at step " + std::to_string(step) + "; checkpoint saved to " + checkpoint_path +
        " (continue with --resume)");
  }
  result.step = step;
  result.seconds = state.seconds;
  return result;
}

}  // namespace moddm
