#include "training/trainer.h"

#include <cstdio>
#include <cstring>
#include <filesystem>
#include <sstream>
#include <stdexcept>

#include "models/model_file.h"

namespace fs = std::filesystem;

namespace moddm {

double LearningRateSchedule::at(int64_t step) const {
  if (step < warmup) return lr * static_cast<double>(step + 1) / static_cast<double>(warmup);
  const double span = static_cast<double>(std::max<int64_t>(iterations - warmup, 1));
  const double progress = std::min(1.0, static_cast<double>(step - warmup) / span);
  return lr * (final_fraction + (1.0 - final_fraction) * 0.5 * (1.0 + std::cos(M_PI * progress)));
}

torch::Tensor string_tensor(const std::string& s) {
  torch::Tensor t = torch::empty({static_cast<int64_t>(s.size())}, torch::kUInt8);
  std::memcpy(t.data_ptr<uint8_t>(), s.data(), s.size());
  return t;
}

std::string tensor_string(const torch::Tensor& t) {
  torch::Tensor c = t.contiguous();
  return std::string(reinterpret_cast<const char*>(c.data_ptr<uint8_t>()), static_cast<size_t>(c.numel()));
}

torch::Tensor rng_tensor(const std::mt19937_64& rng) {
  std::ostringstream os;
  os << rng;
  return string_tensor(os.str());
}

void set_rng(std::mt19937_64& rng, const torch::Tensor& state) {
  std::istringstream is(tensor_string(state));
  is >> rng;
}

CheckpointFile::CheckpointFile(std::string path, std::string best_key)
    : path_(std::move(path)), best_key_(std::move(best_key)) {}

void CheckpointFile::save(const torch::nn::Module& model, const torch::optim::Optimizer& optimizer,
                          const TrainingState& state, const Writer& extra) const {
  torch::serialize::OutputArchive archive, weights, optim;
  for (const auto& [name, t] : model_file::module_tensors(model)) weights.write(name, t.detach());
  optimizer.save(optim);
  archive.write("model", weights);
  archive.write("optimizer", optim);
  archive.write("step", torch::tensor(state.step, torch::kLong));
  archive.write("seconds", torch::tensor(state.seconds, torch::kFloat64));
  archive.write(best_key_, torch::tensor(state.best, torch::kFloat64));
  archive.write("best_step", torch::tensor(state.best_step, torch::kLong));
  if (extra) extra(archive);
  const std::string tmp = path_ + ".tmp";
  archive.save_to(tmp);
  fs::rename(tmp, path_);
}

void CheckpointFile::read(const Reader& read) const {
  try {
    torch::serialize::InputArchive archive;
    archive.load_from(path_);
    read(archive);
  } catch (const c10::Error& e) {
    throw std::runtime_error("checkpoint " + path_ + " is truncated or corrupt (" +
                             std::string(e.what_without_backtrace()).substr(0, 160) + "); delete it to start afresh");
  }
}

TrainingState CheckpointFile::load(torch::nn::Module& model, torch::optim::Optimizer& optimizer,
                                   const Reader& extra) const {
  TrainingState state;
  read([&](torch::serialize::InputArchive& archive) {
    model_file::assign_module_tensors(model, model_file::read_archive_tensors(archive, "model"), path_);
    torch::serialize::InputArchive optim;
    archive.read("optimizer", optim);
    optimizer.load(optim);
    const auto value = [&](const std::string& key) { return model_file::read_archive_tensor(archive, key); };
    state.step = value("step").item<int64_t>();
    state.seconds = value("seconds").item<double>();
    state.best = value(best_key_).item<double>();
    state.best_step = value("best_step").item<int64_t>();
    if (extra) extra(archive);
  });
  return state;
}

ParameterAverage::ParameterAverage(const torch::nn::Module& model, double decay) : decay_(decay) {
  if (!(decay > 0 && decay < 1)) throw std::invalid_argument("the weight average's decay must be in (0, 1), got " + format_figure(decay));
  const torch::NoGradGuard no_grad;
  for (const auto& p : model.named_parameters()) {
    names_.push_back(p.key());
    averages_.push_back(p.value().detach().clone());
  }
}

void ParameterAverage::update(const torch::nn::Module& model) {
  const double d = std::min(decay_, double(1 + updates_) / double(10 + updates_));
  const torch::NoGradGuard no_grad;
  const auto params = model.named_parameters();
  if (params.size() != names_.size()) throw std::logic_error("ParameterAverage::update: another model");
  for (size_t i = 0; i < names_.size(); ++i) averages_[i].mul_(d).add_(params[names_[i]].detach(), 1.0 - d);
  ++updates_;
}

void ParameterAverage::with_averages(torch::nn::Module& model, const std::function<void()>& use) const {
  struct Swap {  // puts the trained parameters back however `use` ends
    std::vector<torch::Tensor> params, trained;
    ~Swap() {
      const torch::NoGradGuard no_grad;
      for (size_t i = 0; i < params.size(); ++i) params[i].copy_(trained[i]);
    }
  } swap;
  const auto params = model.named_parameters();
  const torch::NoGradGuard no_grad;
  for (size_t i = 0; i < names_.size(); ++i) {
    swap.params.push_back(params[names_[i]]);
    swap.trained.push_back(swap.params.back().detach().clone());
    swap.params.back().copy_(averages_[i]);
  }
  use();
}

void ParameterAverage::write(torch::serialize::OutputArchive& archive) const {
  torch::serialize::OutputArchive averages;
  for (size_t i = 0; i < names_.size(); ++i) averages.write(names_[i], averages_[i]);
  archive.write("average", averages);
  archive.write("average_updates", torch::tensor(updates_, torch::kLong));
}

bool ParameterAverage::read(torch::serialize::InputArchive& archive, const std::string& path) {
  torch::Tensor count;
  if (!archive.try_read("average_updates", count)) return false;
  const model_file::TensorMap averages = model_file::read_archive_tensors(archive, "average");
  for (size_t i = 0; i < names_.size(); ++i) {
    const auto it = averages.find(names_[i]);
    if (it == averages.end() || !it->second.sizes().equals(averages_[i].sizes()))
      throw std::runtime_error("checkpoint " + path + ": its weight average does not match the model (" + names_[i] +
                               "); delete the checkpoint to start afresh");
    averages_[i].copy_(it->second);
  }
  updates_ = count.item<int64_t>();
  return true;
}

std::string format_figure(double v, int precision) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*g", precision, v);
  return buf;
}

std::unique_ptr<std::ofstream> open_training_log(const std::string& path, const std::string& header, bool resuming,
                                                 int64_t step, const Distributed& ranks) {
  if (!ranks.is_main()) return nullptr;
  std::string kept = header + "\n";
  if (resuming) {
    std::ifstream in(path);
    std::string line;
    while (std::getline(in, line))
      if (!line.empty() && line.rfind("step,", 0) != 0 && std::stoll(line.substr(0, line.find(','))) <= step)
        kept += line + "\n";
  }
  model_file::write_text_atomic(path, kept);
  return std::make_unique<std::ofstream>(path, std::ios::app);
}

Trainer::Trainer(TrainerOptions options, const LearningRateSchedule& schedule, torch::optim::Optimizer& optimizer,
                 TrainingState& state, const Distributed& ranks, std::ofstream* csv)
    : options_(std::move(options)), schedule_(schedule), optimizer_(optimizer), state_(state), ranks_(ranks),
      csv_(csv), started_(std::chrono::steady_clock::now()), seconds_before_(state.seconds) {}

double Trainer::elapsed() const {
  return seconds_before_ + std::chrono::duration<double>(std::chrono::steady_clock::now() - started_).count();
}

void Trainer::log(const std::string& line) const {
  if (options_.log && ranks_.is_main()) options_.log(line);
}

bool Trainer::improves(int64_t step, double score) {
  if (!(score < state_.best)) return false;
  state_.best = score;
  state_.best_step = step;
  return true;
}

int64_t Trainer::last_step() const {
  return options_.stop_after > 0 ? std::min(options_.stop_after, options_.iterations) : options_.iterations;
}

bool Trainer::run(const Hooks& hooks) {
  const auto due = [](int64_t every, int64_t step) { return every > 0 && step % every == 0; };
  const auto checkpoint = [&](int64_t step) {
    state_.step = step;
    state_.seconds = elapsed();
    if (hooks.save_checkpoint && ranks_.is_main()) hooks.save_checkpoint();
  };
  std::vector<double> sums;
  int64_t summed = 0, window_steps = 0;
  auto window_start = std::chrono::steady_clock::now();
  bool interrupted = false, cancelled = false;
  int64_t step = state_.step;
  const int64_t last = last_step();
  while (step < last) {
    if (ranks_.any(cancelled || (options_.stop && options_.stop->load()))) {
      interrupted = true;
      break;
    }
    const double lr = schedule_.at(step);
    for (auto& group : optimizer_.param_groups())
      static_cast<torch::optim::AdamWOptions&>(group.options()).lr(lr);
    const std::vector<double> figures = ranks_.sum(hooks.step(step, lr));
    ++step;
    ++window_steps;
    if (!std::isfinite(figures.at(0)))
      throw std::runtime_error("training diverged (loss " + format_figure(figures[0]) + ") at step " +
                               std::to_string(step) + "; lower --lr or resume from the last checkpoint");
    if (sums.empty()) sums.assign(figures.size(), 0.0);
    for (size_t i = 0; i < figures.size(); ++i) sums[i] += figures[i];
    ++summed;
    const std::string status = hooks.status ? hooks.status(figures, lr) : std::string();

    const bool validating = due(options_.val_every, step) || step == options_.iterations;
    if (hooks.row && (due(options_.log_every, step) || validating)) {
      const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - window_start).count();
      Hooks::Row row{step, lr, sums, validating, seconds > 0 ? static_cast<double>(window_steps) / seconds : 0.0};
      for (double& m : row.means) m /= static_cast<double>(summed);
      const std::string line = hooks.row(row);
      if (csv_) *csv_ << line << "\n" << std::flush;
      sums.assign(sums.size(), 0.0);
      summed = window_steps = 0;
      window_start = std::chrono::steady_clock::now();
    }
    if (due(options_.checkpoint_every, step) && step < last) checkpoint(step);
    if (options_.progress && ranks_.is_main() && !options_.progress(step, options_.iterations, status))
      cancelled = true;
  }
  if (hooks.finish) hooks.finish(step, interrupted);
  checkpoint(step);
  if (interrupted && hooks.save_checkpoint)
    log("interrupted at step " + std::to_string(step) + "; checkpoint saved (continue with --resume)");
  return interrupted;
}

}  // namespace moddm
