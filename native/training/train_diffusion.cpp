#include "training/train_diffusion.h"

#include "text/coverage.h"

#include <ATen/CPUGeneratorImpl.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>

#include "training/training_log.h"
#include "models/diffusion_loss.h"
#include "models/model_file.h"
#include "models/torch_runtime.h"

namespace fs = std::filesystem;

namespace moddm {

namespace {

// MotionDiffusion's word embedding [vocabulary, width], the one tensor that grows with the vocabulary.
constexpr const char* kWordEmbeddingName = "text_encoder.words.weight";

torch::Tensor string_tensor(const std::string& s) {
  auto t = torch::empty({int64_t(s.size())}, torch::kUInt8);
  std::memcpy(t.data_ptr<uint8_t>(), s.data(), s.size());
  return t;
}

std::string tensor_string(const torch::Tensor& t) {
  auto c = t.contiguous();
  return std::string(reinterpret_cast<const char*>(c.data_ptr<uint8_t>()), size_t(c.numel()));
}

std::string format_double(double v, int precision = 6) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*g", precision, v);
  return buf;
}

std::string cache_key(const MotionTokenizer& tokenizer, const TokenSearch& search) {
  return std::to_string(std::hash<std::string>{}(tokenizer.manifest().dump() + search.to_json().dump()));
}

struct Checkpoint {
  int64_t step = 0;
  double seconds = 0;
  double best_loss = INFINITY;
  int64_t best_step = -1;
};

void save_checkpoint(const std::string& path, MotionDiffusion& model, const Vocabulary& vocabulary,
                     const torch::optim::Optimizer& optimizer, const StepSampler& steps, const Checkpoint& c,
                     const torch::Generator& gen, const std::mt19937_64& rng) {
  torch::serialize::OutputArchive archive, weights, optim;
  for (const auto& [name, t] : model_file::module_tensors(*model)) weights.write(name, t.detach());
  optimizer.save(optim);
  archive.write("model", weights);
  archive.write("optimizer", optim);
  archive.write("config", string_tensor(model->config().to_json().dump()));
  archive.write("vocabulary", string_tensor(vocabulary.to_json().dump()));
  archive.write("step", torch::tensor(c.step, torch::kLong));
  archive.write("seconds", torch::tensor(c.seconds, torch::kFloat64));
  archive.write("best_loss", torch::tensor(c.best_loss, torch::kFloat64));
  archive.write("best_step", torch::tensor(c.best_step, torch::kLong));
  archive.write("step_history", const_cast<StepSampler&>(steps).history());
  archive.write("step_counts", const_cast<StepSampler&>(steps).counts());
  archive.write("torch_rng", gen.get_state());
  std::ostringstream os;
  os << rng;
  archive.write("batch_rng", string_tensor(os.str()));
  const std::string tmp = path + ".tmp";
  archive.save_to(tmp);
  fs::rename(tmp, path);
}

void read_checkpoint_header(const std::string& path, DiffusionConfig& config, Vocabulary& vocabulary) {
  try {
    torch::serialize::InputArchive archive;
    archive.load_from(path);
    torch::Tensor t;
    archive.read("config", t);
    config = DiffusionConfig::from_json(nlohmann::json::parse(tensor_string(t)));
    archive.read("vocabulary", t);
    vocabulary = Vocabulary::from_json(nlohmann::json::parse(tensor_string(t)));
  } catch (const c10::Error&) {
    throw std::runtime_error("checkpoint " + path + " is truncated or corrupt; delete it to start afresh");
  }
}

Checkpoint load_checkpoint(const std::string& path, MotionDiffusion& model, torch::optim::Optimizer& optimizer,
                           StepSampler& steps, torch::Generator& gen, std::mt19937_64& rng) {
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
    c.best_loss = read("best_loss").item<double>();
    c.best_step = read("best_step").item<int64_t>();
    steps.history().copy_(read("step_history"));
    steps.counts().copy_(read("step_counts"));
    gen.set_state(read("torch_rng"));
    std::istringstream is(tensor_string(read("batch_rng")));
    is >> rng;
  } catch (const c10::Error& e) {
    throw std::runtime_error("checkpoint " + path + " is truncated or corrupt (" +
                             std::string(e.what_without_backtrace()).substr(0, 160) + "); delete it to start afresh");
  }
  return c;
}

double learning_rate(const TrainDiffusionOptions& o, int64_t step) {
  if (step < o.warmup) return o.lr * double(step + 1) / double(o.warmup);
  double progress = double(step - o.warmup) / double(std::max<int64_t>(1, o.iterations - o.warmup));
  progress = std::min(1.0, progress);
  double cosine = 0.5 * (1.0 + std::cos(M_PI * progress));
  return o.lr * (o.final_lr_fraction + (1.0 - o.final_lr_fraction) * cosine);
}

std::vector<std::string> caption_texts(const std::vector<TokenClip>& clips) {
  std::vector<std::string> out;
  for (const auto& c : clips)
    for (const auto& cap : c.captions) out.push_back(cap.text);
  return out;
}

}  // namespace

std::vector<TokenClip> tokenize_dataset(const MotionTokenizer& tokenizer, const MotionDataset& dataset,
                                        const std::string& cache_path, const TokenSearch& search,
                                        const ProgressFn& progress) {
  const std::string key = cache_key(tokenizer, search);
  const int64_t fpt = tokenizer.config().frames_per_token();
  std::vector<TokenClip> clips(dataset.size());
  for (size_t i = 0; i < dataset.size(); ++i) {
    clips[i].id = dataset.clip(i).id;
    clips[i].captions = dataset.clip(i).captions;
  }
  if (!cache_path.empty() && fs::exists(cache_path)) {
    try {
      std::ifstream in(cache_path);
      nlohmann::json j = nlohmann::json::parse(in);
      if (j.value("format", "") == "moddm-token-cache" && j.value("vqvae", "") == key &&
          j["clips"].size() == clips.size()) {
        bool same = true;
        for (size_t i = 0; i < clips.size() && same; ++i) {
          same = j["clips"][i]["id"] == clips[i].id;
          if (same) clips[i].tokens = j["clips"][i]["tokens"].get<std::vector<int64_t>>();
        }
        if (same) return clips;
      }
    } catch (const std::exception&) {
      // A stale or damaged cache is rebuilt below.
    }
  }
  nlohmann::json cache = {{"format", "moddm-token-cache"}, {"vqvae", key}, {"clips", nlohmann::json::array()}};
  for (size_t i = 0; i < dataset.size(); ++i) {
    const int64_t rows = (dataset.clip(i).length / fpt) * fpt;
    if (rows >= fpt) {
      auto raw = dataset.clip_tensor(i).narrow(0, 0, rows).unsqueeze(0);
      auto tok = tokenizer.encode_batch(raw, search).squeeze(0).contiguous();
      clips[i].tokens.assign(tok.data_ptr<int64_t>(), tok.data_ptr<int64_t>() + tok.numel());
    }
    cache["clips"].push_back({{"id", clips[i].id}, {"tokens", clips[i].tokens}});
    report_progress(progress, int64_t(i + 1), int64_t(dataset.size()), "tokenising " + dataset.split());
  }
  if (!cache_path.empty()) model_file::write_text_atomic(cache_path, cache.dump());
  return clips;
}

std::vector<TokenSegment> make_segments(const std::vector<TokenClip>& clips, const Vocabulary& vocabulary,
                                        int64_t fps, int64_t frames_per_token, int64_t min_tokens) {
  std::vector<TokenSegment> out;
  const double tokens_per_second = double(fps) / double(frames_per_token);
  for (size_t i = 0; i < clips.size(); ++i) {
    const int64_t n = int64_t(clips[i].tokens.size());
    for (const auto& cap : clips[i].captions) {
      TokenSegment s;
      s.clip = i;
      s.begin = 0;
      s.end = n;
      if (!cap.whole_clip()) {
        s.begin = std::clamp<int64_t>(std::llround(cap.start_s * tokens_per_second), 0, n);
        s.end = std::clamp<int64_t>(std::llround(cap.end_s * tokens_per_second), s.begin, n);
      }
      if (s.end - s.begin < min_tokens) continue;
      s.word_ids = vocabulary.encode(cap.text, nullptr).ids;
      if (s.word_ids.empty()) continue;
      out.push_back(std::move(s));
    }
  }
  return out;
}

void drop_words(std::vector<std::vector<int64_t>>& word_ids, double share, std::mt19937_64& rng) {
  if (!(share > 0)) return;  // no draw: runs without dropout keep their random stream
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  for (auto& ids : word_ids)
    for (int64_t& id : ids)
      if (unit(rng) < share) id = Vocabulary::kUnknownId;
}

TokenBatch make_batch(const std::vector<TokenClip>& clips, const std::vector<const TokenSegment*>& segments,
                      int64_t max_tokens, int64_t mask_index, std::mt19937_64& rng) {
  const int64_t B = int64_t(segments.size());
  std::vector<int64_t> begin(B), len(B);
  int64_t L = 1;
  for (int64_t b = 0; b < B; ++b) {
    const auto& s = *segments[b];
    len[b] = std::min(s.end - s.begin, max_tokens);
    begin[b] = s.begin + (s.end - s.begin > max_tokens
                              ? int64_t(std::uniform_int_distribution<int64_t>(0, s.end - s.begin - max_tokens)(rng))
                              : 0);
    L = std::max(L, len[b]);
  }
  TokenBatch batch;
  batch.tokens = torch::full({B, L}, mask_index, torch::kLong);
  batch.valid = torch::zeros({B, L}, torch::kBool);
  auto tk = batch.tokens.accessor<int64_t, 2>();
  auto vd = batch.valid.accessor<bool, 2>();
  for (int64_t b = 0; b < B; ++b) {
    const auto& tokens = clips[segments[b]->clip].tokens;
    for (int64_t i = 0; i < len[b]; ++i) {
      tk[b][i] = tokens[size_t(begin[b] + i)];
      vd[b][i] = true;
    }
    batch.word_ids.push_back(segments[b]->word_ids);
  }
  return batch;
}

nlohmann::json DiffusionValidation::to_json() const {
  return {{"loss", loss}, {"vb", vb}, {"aux", aux}, {"samples", samples}};
}

DiffusionValidation validate_diffusion(MotionDiffusion& model, const MaskAndReplaceSchedule& schedule,
                                       const std::vector<TokenClip>& clips, const std::vector<TokenSegment>& segments,
                                       int64_t samples, int64_t batch, uint64_t seed) {
  DiffusionValidation v;
  if (segments.empty() || samples <= 0) return v;
  torch::NoGradGuard no_grad;
  const bool was_training = model->is_training();
  model->eval();
  auto gen = at::make_generator<at::CPUGeneratorImpl>(seed);
  std::mt19937_64 rng(seed);
  const int64_t T = schedule.steps();
  double loss = 0, vb = 0, aux = 0;
  for (int64_t start = 0; start < samples; start += batch) {
    const int64_t n = std::min(batch, samples - start);
    std::vector<const TokenSegment*> rows;
    std::vector<int64_t> steps;
    for (int64_t i = 0; i < n; ++i) {
      // Sample k: segment k mod |segments|, step spread evenly over [1, T].
      rows.push_back(&segments[size_t((start + i) % int64_t(segments.size()))]);
      steps.push_back(1 + ((start + i) * 37) % T);
    }
    TokenBatch b = make_batch(clips, rows, model->config().denoiser.max_tokens, schedule.mask_index(), rng);
    auto t = torch::tensor(steps, torch::kLong);
    auto x0 = b.tokens.clamp_max(schedule.num_codes() - 1);
    auto x_t = schedule.q_sample(x0, t, gen);
    auto logits = model->forward(x_t, t, b.valid, model->condition(b.word_ids));
    auto l = diffusion_loss(schedule, x0, x_t, t, logits, b.valid, torch::full({n}, 1.0 / double(T)),
                            model->config().aux_weight);
    const double w_aux = model->config().aux_weight;
    for (int64_t i = 0; i < n; ++i) {
      double vbi = l.vb[i].item<double>(), auxi = l.aux[i].item<double>();
      vb += vbi;
      aux += auxi;
      loss += vbi + w_aux * (2.0 - double(steps[size_t(i)]) / double(T)) * auxi;
    }
  }
  v.samples = samples;
  v.loss = loss / double(samples);
  v.vb = vb / double(samples);
  v.aux = aux / double(samples);
  if (was_training) model->train();
  return v;
}

TrainDiffusionResult train_diffusion(const TrainDiffusionOptions& o) {
  auto log = [&](const std::string& line) {
    if (o.log) o.log(line);
  };
  if (o.iterations <= 0 || o.batch <= 0 || !(o.lr > 0))
    throw std::invalid_argument("iterations, batch and lr must be positive");
  configure_torch_threads(o.threads);
  MotionTokenizer tokenizer = MotionTokenizer::load(o.model_dir);
  const int64_t fpt = tokenizer.config().frames_per_token();

  MotionDatasetOptions dopts;
  dopts.min_frames = fpt;
  MotionDataset train_set = MotionDataset::load(o.data_dir, "train", dopts);
  // Checked before the clips are tokenized, so that a misspelt source name fails at once.
  const std::map<std::string, double> source_weights =
      o.source_weights.empty() ? std::map<std::string, double>{} : resolve_source_weights(train_set, o.source_weights);
  const bool has_val = fs::exists(fs::path(o.data_dir) / "val.txt");
  std::vector<TokenClip> train_clips = tokenize_dataset(
      tokenizer, train_set, (fs::path(o.model_dir) / "tokens_train.json").string(), o.token_search, o.progress ? [&](int64_t d, int64_t n, const std::string& s) { return o.progress(0, o.iterations, s + " " + std::to_string(d) + "/" + std::to_string(n)); } : ProgressFn{});
  std::vector<TokenClip> val_clips;
  if (has_val) {
    MotionDataset val_set = MotionDataset::load(o.data_dir, "val", dopts);
    val_clips =
        tokenize_dataset(tokenizer, val_set, (fs::path(o.model_dir) / "tokens_val.json").string(), o.token_search);
  } else {
    log("no " + (fs::path(o.data_dir) / "val.txt").string() + ": training without validation");
  }

  const std::string checkpoint_path = (fs::path(o.model_dir) / kDiffusionCheckpoint).string();
  const std::string log_path = (fs::path(o.model_dir) / kDiffusionTrainLog).string();
  const bool resuming = o.resume && fs::exists(checkpoint_path);
  if (o.resume && !resuming) log("no checkpoint at " + checkpoint_path + "; starting afresh");

  DiffusionConfig config = o.config;
  Vocabulary vocabulary;
  MotionDiffusion initial{nullptr};
  if (resuming) {
    read_checkpoint_header(checkpoint_path, config, vocabulary);
  } else if (!o.init_from.empty()) {
    nlohmann::json manifest;
    initial = load_diffusion(o.init_from, vocabulary, manifest);
    // Its architecture, vocabulary and sampling defaults; the training settings asked for now.
    config = initial->config();
    config.caption_drop = o.config.caption_drop;
    config.aux_weight = o.config.aux_weight;
    // Words of the new captions that the initial model lacks get fresh embeddings; the rest keep theirs.
    const int64_t initial_words = vocabulary.size();
    vocabulary = vocabulary.extended(caption_texts(train_clips), o.min_word_count);
    config.text.vocab_size = vocabulary.size();
    if (vocabulary.size() > initial_words)
      log(std::to_string(vocabulary.size() - initial_words) + " words added to the vocabulary of " + o.init_from);
    if (config.frames_per_token != fpt)
      throw std::invalid_argument("--init-from " + o.init_from + " was trained on " +
                                  std::to_string(config.frames_per_token) + " frames per token, the VQ-VAE of " +
                                  o.model_dir + " has " + std::to_string(fpt));
  } else {
    vocabulary = Vocabulary::build(caption_texts(train_clips), o.min_word_count);
    config.text.vocab_size = vocabulary.size();
    config.denoiser.num_codes = tokenizer.codebook_size();
    config.denoiser.context_width = config.text.width;
    config.frames_per_token = fpt;
  }
  config.validate();
  if (config.denoiser.num_codes != tokenizer.codebook_size())
    throw std::runtime_error((initial ? "--init-from " + o.init_from : "checkpoint " + checkpoint_path) +
                             " was trained on a VQ-VAE of " + std::to_string(config.denoiser.num_codes) +
                             " codes, " + o.model_dir + " has " + std::to_string(tokenizer.codebook_size()) +
                             (initial ? "" : "; delete the checkpoint to start afresh"));
  const int64_t min_train_tokens = 4;  // shorter clips teach little; generation starts at config.min_tokens
  auto train_segments = make_segments(train_clips, vocabulary, config.fps, fpt, min_train_tokens);
  auto val_segments = make_segments(val_clips, vocabulary, config.fps, fpt, min_train_tokens);
  if (train_segments.empty())
    throw std::runtime_error(o.data_dir + ": no captioned training clip has at least " +
                             std::to_string(min_train_tokens * fpt) + " frames");
  log("vocabulary " + std::to_string(vocabulary.size()) + " words; " + std::to_string(train_segments.size()) +
      " training captions over " + std::to_string(train_clips.size()) + " clips, " +
      std::to_string(val_segments.size()) + " validation captions");

  // Training captions holding each vocabulary word, for the coverage report of generation.
  nlohmann::json word_counts = [&] {
    std::vector<std::vector<int64_t>> ids;
    for (const TokenSegment& s : train_segments) ids.push_back(s.word_ids);
    CaptionWordCounts counts = count_caption_words(ids, vocabulary);
    counts.source = "moddm train diffusion";
    return counts.to_json();
  }();

  torch::manual_seed(o.seed);
  MotionDiffusion model(config);
  if (initial) {
    auto tensors = model_file::module_tensors(*initial);
    auto& words = tensors.at(kWordEmbeddingName);
    auto grown = model_file::module_tensors(*model).at(kWordEmbeddingName).detach().clone();
    grown.narrow(0, 0, words.size(0)).copy_(words);
    words = grown;
    model_file::assign_module_tensors(*model, tensors, o.init_from);
    log("initialised from " + o.init_from);
  }
  MaskAndReplaceSchedule schedule(config.denoiser.num_codes, config.denoiser.steps);
  StepSampler step_sampler(config.denoiser.steps);
  torch::optim::AdamW optimizer(model->parameters(), torch::optim::AdamWOptions(o.lr).betas({0.9, 0.96}).weight_decay(o.weight_decay));
  auto gen = at::make_generator<at::CPUGeneratorImpl>(o.seed);
  std::mt19937_64 rng(o.seed);
  Checkpoint state;
  if (resuming) {
    state = load_checkpoint(checkpoint_path, model, optimizer, step_sampler, gen, rng);
    log("resumed from " + checkpoint_path + " at step " + std::to_string(state.step));
    truncate_training_log(log_path, state.step);
  } else {
    fs::create_directories(o.model_dir);
    std::ofstream(log_path, std::ios::trunc) << "step,lr,loss,vb,aux,val_loss,val_vb,val_aux,iterations_per_second\n";
  }
  std::ofstream csv(log_path, std::ios::app);
  const auto num_params = [&] {
    int64_t n = 0;
    for (const auto& p : model->parameters()) n += p.numel();
    return n;
  }();
  log("model: " + std::to_string(num_params) + " parameters; config " + config.to_json().dump());

  TrainDiffusionResult result;
  result.best_step = state.best_step;
  const auto started = std::chrono::steady_clock::now();
  const double seconds_before = state.seconds;
  const int64_t first_step = state.step;
  auto elapsed = [&] {
    return seconds_before + std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
  };
  auto summary = [&](int64_t step) {
    nlohmann::json s = {{"data_dir", o.data_dir},
                        {"step", step},
                        {"iterations", o.iterations},
                        {"batch", o.batch},
                        {"lr", o.lr},
                        {"seed", o.seed},
                        {"init_from", o.init_from.empty() ? nlohmann::json() : nlohmann::json(fs::absolute(o.init_from).string())},
                        {"threads", o.threads},
                        {"token_search", o.token_search.to_json()},
                        {"seconds", elapsed()},
                        {"train_clips", train_clips.size()},
                        {"train_captions", train_segments.size()},
                        {"val_captions", val_segments.size()},
                        {"word_dropout", o.word_dropout},
                        {"word_counts", word_counts},
                        {"best_step", state.best_step},
                        {"best_validation", result.best.to_json()},
                        {"last_train_loss", result.last_train_loss},
                        {"parameters", num_params},
                        {"command_line", o.command_line}};
    return s;
  };
  auto run_validation = [&](int64_t step) {
    if (val_segments.empty()) return;
    DiffusionValidation v = validate_diffusion(model, schedule, val_clips, val_segments, o.val_samples, o.batch, o.seed + 7);
    result.last = v;
    if (v.loss < state.best_loss) {
      state.best_loss = v.loss;
      state.best_step = step;
      result.best = v;
      result.best_step = step;
      save_diffusion(o.model_dir, model, vocabulary, summary(step));
    }
    log("step " + std::to_string(step) + ": validation loss " + format_double(v.loss, 5) + " (vb " +
        format_double(v.vb, 5) + ", -log p(x0) " + format_double(v.aux, 5) + "); best at step " +
        std::to_string(state.best_step));
  };

  model->train();
  std::uniform_int_distribution<size_t> pick(0, train_segments.size() - 1);
  // With source weights a caption is drawn by its source's share instead; the plain draw keeps older runs' stream.
  std::discrete_distribution<size_t> pick_weighted;
  if (!source_weights.empty()) {
    std::vector<std::string> segment_sources;
    for (const TokenSegment& segment : train_segments) segment_sources.push_back(train_set.clip(segment.clip).source);
    const std::vector<double> weights = source_item_weights(segment_sources, source_weights);
    pick_weighted = std::discrete_distribution<size_t>(weights.begin(), weights.end());
    std::string line = "source weights of the training captions:";
    for (const auto& [name, w] : source_weights) line += " " + name + " " + format_double(w, 3);
    log(line);
  }
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  double run_loss = 0, run_vb = 0, run_aux = 0;
  int64_t run_n = 0;
  auto window_start = std::chrono::steady_clock::now();
  int64_t window_steps = 0;
  double ips = 0;
  int64_t step = state.step;
  const int64_t last_step = o.stop_after > 0 ? std::min(o.stop_after, o.iterations) : o.iterations;
  while (step < last_step) {
    if (o.stop && o.stop->load()) {
      result.interrupted = true;
      break;
    }
    const double lr = learning_rate(o, step);
    for (auto& group : optimizer.param_groups()) static_cast<torch::optim::AdamWOptions&>(group.options()).lr(lr);
    std::vector<const TokenSegment*> rows;
    std::vector<bool> drop;
    for (int64_t b = 0; b < o.batch; ++b) {
      rows.push_back(&train_segments[source_weights.empty() ? pick(rng) : pick_weighted(rng)]);
      drop.push_back(unit(rng) < config.caption_drop);
    }
    TokenBatch batch = make_batch(train_clips, rows, config.denoiser.max_tokens, schedule.mask_index(), rng);
    drop_words(batch.word_ids, o.word_dropout, rng);  // no draw at 0: earlier runs reproduce
    auto [t, p_t] = step_sampler.sample(o.batch, gen);
    auto x0 = batch.tokens.clamp_max(schedule.num_codes() - 1);
    auto x_t = schedule.q_sample(x0, t, gen);
    auto logits = model->forward(x_t, t, batch.valid, model->condition(batch.word_ids, drop));
    DiffusionLoss l = diffusion_loss(schedule, x0, x_t, t, logits, batch.valid, p_t, config.aux_weight);
    optimizer.zero_grad();
    l.loss.backward();
    if (o.clip_grad_norm > 0) torch::nn::utils::clip_grad_norm_(model->parameters(), o.clip_grad_norm);
    optimizer.step();
    step_sampler.update(t, l.vb);
    const double loss = l.loss.item<double>();
    if (!std::isfinite(loss))
      throw std::runtime_error("training diverged at step " + std::to_string(step) +
                               " (non-finite loss); lower --lr or resume from the last checkpoint");
    ++step;
    ++window_steps;
    run_loss += loss;
    run_vb += l.vb.mean().item<double>();
    run_aux += l.aux.mean().item<double>();
    ++run_n;
    result.last_train_loss = loss;
    const bool val_now = o.val_every > 0 && step % o.val_every == 0;
    if (step % o.log_every == 0 || step == o.iterations || val_now) {
      double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - window_start).count();
      ips = secs > 0 ? double(window_steps) / secs : 0;
      if (val_now || step == o.iterations) run_validation(step);
      csv << step << "," << format_double(lr) << "," << format_double(run_loss / run_n) << ","
          << format_double(run_vb / run_n) << "," << format_double(run_aux / run_n) << ","
          << (val_now || step == o.iterations ? format_double(result.last.loss) : "") << ","
          << (val_now || step == o.iterations ? format_double(result.last.vb) : "") << ","
          << (val_now || step == o.iterations ? format_double(result.last.aux) : "") << "," << format_double(ips, 4)
          << "\n";
      csv.flush();
      run_loss = run_vb = run_aux = 0;
      run_n = 0;
      window_start = std::chrono::steady_clock::now();
      window_steps = 0;
    }
    if (o.checkpoint_every > 0 && step % o.checkpoint_every == 0 && step < o.iterations) {
      state.step = step;
      state.seconds = elapsed();
      save_checkpoint(checkpoint_path, model, vocabulary, optimizer, step_sampler, state, gen, rng);
    }
    if (o.progress) {
      char status[96];
      std::snprintf(status, sizeof status, "loss %.4f lr %.2g", loss, lr);
      if (!o.progress(step, o.iterations, status)) {
        result.interrupted = true;
        break;
      }
    }
  }
  state.step = step;
  state.seconds = elapsed();
  save_checkpoint(checkpoint_path, model, vocabulary, optimizer, step_sampler, state, gen, rng);
  if (val_segments.empty() && !result.interrupted) save_diffusion(o.model_dir, model, vocabulary, summary(step));
  result.step = step;
  result.seconds = state.seconds;
  result.best_step = state.best_step;
  const double trained = state.seconds - seconds_before;
  result.iterations_per_second = trained > 0 ? double(step - first_step) / trained : 0;
  return result;
}

}  // namespace moddm
