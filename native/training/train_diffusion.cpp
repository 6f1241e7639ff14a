#include "training/train_diffusion.h"

#include "text/coverage.h"

#include <ATen/CPUGeneratorImpl.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <numeric>
#include <optional>
#include <set>
#include <sstream>
#include <stdexcept>

#include "models/diffusion_loss.h"
#include "models/model_file.h"
#include "models/torch_runtime.h"
#include "training/trainer.h"

namespace fs = std::filesystem;

namespace moddm {

namespace {

// MotionDiffusion's word embedding [vocabulary, width], the one tensor that grows with the vocabulary.
constexpr const char* kWordEmbeddingName = "text_encoder.words.weight";

std::string cache_key(const MotionTokenizer& tokenizer, const TokenSearch& search) {
  return std::to_string(std::hash<std::string>{}(tokenizer.manifest().dump() + search.to_json().dump()));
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
                                        const ProgressFn& progress, bool write_cache) {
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
  if (!cache_path.empty() && write_cache) model_file::write_text_atomic(cache_path, cache.dump());
  return clips;
}

std::vector<TokenSegment> make_segments(const std::vector<TokenClip>& clips, const Vocabulary& vocabulary,
                                        int64_t fps, int64_t frames_per_token, int64_t min_tokens,
                                        const CaptionFeatureTable* captions) {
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
      if (captions) {
        s.caption_row = captions->find(cap.text);
        if (s.caption_row < 0) continue;
      } else {
        s.word_ids = vocabulary.encode(cap.text, nullptr).ids;
        if (s.word_ids.empty()) continue;
      }
      out.push_back(std::move(s));
    }
  }
  return out;
}

std::vector<double> caption_rarity_weights(const std::vector<TokenSegment>& segments,
                                           const CaptionFeatureTable& captions, double exponent) {
  if (!(exponent >= 0)) throw std::invalid_argument("caption balance exponent must be >= 0");
  if (exponent == 0 || segments.empty()) return std::vector<double>(segments.size(), 1.0);
  // Counted over distinct captions, weighted by how many segments hold each: a few thousand rows, not segments².
  std::map<int64_t, int64_t> position;  // caption row -> its place among the distinct captions
  std::vector<torch::Tensor> embeddings;
  std::vector<float> holders;  // segments holding each distinct caption
  for (const TokenSegment& s : segments) {
    if (s.caption_row < 0 || size_t(s.caption_row) >= captions.size())
      throw std::invalid_argument("caption_rarity_weights: a segment without an encoded caption");
    const auto [it, added] = position.emplace(s.caption_row, int64_t(embeddings.size()));
    if (added) {
      embeddings.push_back(captions[size_t(s.caption_row)].sentence.to(torch::kFloat));
      holders.push_back(0);
    }
    ++holders[size_t(it->second)];
  }
  const torch::NoGradGuard no_grad;
  const torch::Tensor e = torch::nn::functional::normalize(torch::stack(embeddings),
                                                           torch::nn::functional::NormalizeFuncOptions().dim(1));
  const torch::Tensor held = torch::tensor(holders);
  torch::Tensor near_count = torch::empty({e.size(0)});
  constexpr int64_t kChunk = 1024;
  for (int64_t start = 0; start < e.size(0); start += kChunk) {
    const int64_t n = std::min(kChunk, e.size(0) - start);
    const torch::Tensor near = (e.narrow(0, start, n).matmul(e.t()) >= kNearCaptionCosine).to(torch::kFloat);
    near_count.narrow(0, start, n).copy_(near.matmul(held));
  }
  std::vector<double> weights;
  weights.reserve(segments.size());
  for (const TokenSegment& s : segments)
    weights.push_back(std::pow(near_count[position.at(s.caption_row)].item<double>(), -exponent));
  return weights;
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
    batch.caption_rows.push_back(segments[b]->caption_row);
  }
  return batch;
}

TextCondition TokenBatch::condition(MotionDiffusion& model, const CaptionFeatureTable* captions, size_t begin,
                                    size_t end, const std::vector<bool>& drop) const {
  if (!model->reads_sentences())
    return model->condition(std::vector<std::vector<int64_t>>(word_ids.begin() + long(begin), word_ids.begin() + long(end)), drop);
  if (!captions) throw std::logic_error("a model that reads sentences needs the captions' encoded features");
  std::vector<const CaptionFeatures*> rows;
  for (size_t b = begin; b < end; ++b) rows.push_back(caption_rows[b] < 0 ? nullptr : &(*captions)[size_t(caption_rows[b])]);
  return model->condition_sentences(rows, drop);
}

Repertoire build_repertoire(const std::vector<TokenClip>& train, const std::vector<double>& train_seconds,
                            const std::vector<TokenClip>& val, const CaptionFeatureTable& captions,
                            const std::function<void(const std::string&)>& log, double min_similarity,
                            int64_t min_support) {
  if (train_seconds.size() != train.size()) throw std::invalid_argument("repertoire: needs one length per training clip");
  std::vector<std::string> texts, recordings;
  std::vector<double> seconds;
  for (size_t i = 0; i < train.size(); ++i)
    for (const Caption& caption : train[i].captions) {
      texts.push_back(caption.text);
      recordings.push_back(recording_of_clip(train[i].id));
      const double clip = train_seconds[i];
      seconds.push_back(caption.whole_clip() ? clip : std::clamp(caption.end_s, 0.0, clip) - std::clamp(caption.start_s, 0.0, clip));
    }
  Repertoire repertoire = Repertoire::build(texts, recordings, seconds, captions, min_similarity, min_support);
  std::set<std::string> val_texts;
  for (const TokenClip& clip : val)
    for (const Caption& caption : clip.captions) val_texts.insert(caption.text);
  std::vector<torch::Tensor> sentences;
  for (const std::string& text : val_texts)
    if (const int64_t row = captions.find(text); row >= 0) sentences.push_back(captions[size_t(row)].sentence);
  if (log && !sentences.empty())
    log("repertoire: " + std::to_string(repertoire.size()) + " training captions; " +
        format_figure(100.0 * repertoire.outside_share(torch::stack(sentences)), 3) + " % of the " +
        std::to_string(sentences.size()) + " distinct validation captions fall outside it (fewer than " +
        std::to_string(min_support) + " recordings at similarity " + format_figure(min_similarity, 3) + ")");
  return repertoire;
}

nlohmann::json DiffusionValidation::to_json() const {
  return {{"loss", loss}, {"vb", vb}, {"aux", aux}, {"samples", samples}};
}

DiffusionValidation validate_diffusion(MotionDiffusion& model, const MaskAndReplaceSchedule& schedule,
                                       const std::vector<TokenClip>& clips, const std::vector<TokenSegment>& segments,
                                       int64_t samples, int64_t batch, uint64_t seed,
                                       const CaptionFeatureTable* captions) {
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
    auto logits = model->forward(x_t, t, b.valid, b.condition(model, captions, 0, size_t(n)));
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
  if (o.iterations <= 0 || o.batch <= 0 || !(o.lr > 0))
    throw std::invalid_argument("iterations, batch and lr must be positive");
  if ((o.sentence_layers > 0 || o.sentence_lexicon) && o.text_encoder.empty())
    throw std::invalid_argument(std::string(o.sentence_layers > 0 ? "--sentence-layers" : "--sentence-lexicon") +
                                " goes with --text-encoder DIR for a new model (it reads that encoder's features); a "
                                "checkpoint or --init-from model keeps the condition it has");
  o.distributed.check_batch(o.batch);  // refused before the rendezvous
  const Distributed ranks(o.distributed);
  auto log = [&](const std::string& line) {
    if (o.log && ranks.is_main()) o.log(line);
  };
  configure_torch_threads(o.threads);
  MotionTokenizer tokenizer = MotionTokenizer::load(o.model_dir);
  const int64_t fpt = tokenizer.config().frames_per_token();

  MotionDatasetOptions dopts;
  dopts.min_frames = fpt;
  MotionDataset train_set = MotionDataset::load(o.data_dir, "train", dopts);
  // Checked before the clips are tokenized, so that a misspelt source name fails at once.
  const std::map<std::string, double> source_weights =
      o.source_weights.empty() ? std::map<std::string, double>{} : resolve_source_weights(train_set, o.source_weights);
  const auto clip_labels = o.action_balance > 0 ? read_clip_labels(o.data_dir)
                                                : std::unordered_map<std::string, ClipLabels>{};
  if (o.action_balance > 0 && std::none_of(train_set.clips().begin(), train_set.clips().end(), [&](const MotionClip& c) {
        const ClipLabels* l = find_clip_labels(clip_labels, c.id);
        return l && !l->action.empty();
      }))
    throw std::invalid_argument("--action-balance needs action labels: no training clip of " + o.data_dir +
                                " has one in labels.tsv's content column");
  const bool has_val = fs::exists(fs::path(o.data_dir) / "val.txt");
  // Rank 0 alone writes the token caches; the others read them when they are up to date.
  std::vector<TokenClip> train_clips = tokenize_dataset(
      tokenizer, train_set, (fs::path(o.model_dir) / "tokens_train.json").string(), o.token_search, o.progress && ranks.is_main() ? [&](int64_t d, int64_t n, const std::string& s) { return o.progress(0, o.iterations, s + " " + std::to_string(d) + "/" + std::to_string(n)); } : ProgressFn{}, ranks.is_main());
  std::vector<TokenClip> val_clips;
  if (has_val) {
    MotionDataset val_set = MotionDataset::load(o.data_dir, "val", dopts);
    val_clips = tokenize_dataset(tokenizer, val_set, (fs::path(o.model_dir) / "tokens_val.json").string(),
                                 o.token_search, {}, ranks.is_main());
  } else {
    log("no " + (fs::path(o.data_dir) / "val.txt").string() + ": training without validation");
  }

  const CheckpointFile checkpoint((fs::path(o.model_dir) / kDiffusionCheckpoint).string(), "best_loss");
  const std::string log_path = (fs::path(o.model_dir) / kDiffusionTrainLog).string();
  const bool resuming = o.resume && fs::exists(checkpoint.path());
  if (o.resume && !resuming) log("no checkpoint at " + checkpoint.path() + "; starting afresh");

  DiffusionConfig config = o.config;
  Vocabulary vocabulary;
  MotionDiffusion initial{nullptr};
  if (resuming) {
    checkpoint.read([&](torch::serialize::InputArchive& archive) {
      torch::Tensor t;
      archive.read("config", t);
      config = DiffusionConfig::from_json(nlohmann::json::parse(tensor_string(t)));
      archive.read("vocabulary", t);
      vocabulary = Vocabulary::from_json(nlohmann::json::parse(tensor_string(t)));
    });
  } else if (!o.init_from.empty()) {
    nlohmann::json manifest;
    initial = load_diffusion(o.init_from, vocabulary, manifest);
    // Its architecture, vocabulary and sampling defaults; the training settings asked for now.
    config = initial->config();
    config.caption_drop = o.config.caption_drop;
    config.aux_weight = o.config.aux_weight;
    // Words of the new captions that the initial model lacks get fresh embeddings; the rest keep theirs.
    const int64_t initial_words = vocabulary.size();
    if (!config.sentence) {
      vocabulary = vocabulary.extended(caption_texts(train_clips), o.min_word_count);
      config.text.vocab_size = vocabulary.size();
    }
    if (vocabulary.size() > initial_words)
      log(std::to_string(vocabulary.size() - initial_words) + " words added to the vocabulary of " + o.init_from);
    if (config.frames_per_token != fpt)
      throw std::invalid_argument("--init-from " + o.init_from + " was trained on " +
                                  std::to_string(config.frames_per_token) + " frames per token, the VQ-VAE of " +
                                  o.model_dir + " has " + std::to_string(fpt));
  } else if (!o.text_encoder.empty()) {
    vocabulary = Vocabulary::build({});  // the special tokens alone: captions are read by the encoder
    config.sentence = SentenceConditionConfig{};
    const auto encoder = SentenceEncoder::load(o.text_encoder);
    config.sentence->describe_encoder(*encoder);
    if (o.sentence_lexicon) {
      config.sentence->lexicon = caption_lexicon(*encoder, caption_texts(train_clips), o.min_word_count);
      config.sentence->lexicon_dropout = o.word_dropout;
      log("lexicon: " + std::to_string(config.sentence->lexicon.size()) + " word pieces of at least " +
          std::to_string(o.min_word_count) + " training captions");
    }
    config.sentence->width = config.denoiser.width;
    config.sentence->layers = o.sentence_layers;
    config.sentence->heads = config.denoiser.heads;
    config.sentence->dropout = config.denoiser.dropout;
    config.denoiser.num_codes = tokenizer.codebook_size();
    config.denoiser.context_width = config.sentence->width;
    config.frames_per_token = fpt;
  } else {
    vocabulary = Vocabulary::build(caption_texts(train_clips), o.min_word_count);
    config.text.vocab_size = vocabulary.size();
    config.denoiser.num_codes = tokenizer.codebook_size();
    config.denoiser.context_width = config.text.width;
    config.frames_per_token = fpt;
  }
  config.validate();
  if (o.caption_balance > 0 && !config.sentence)
    throw std::invalid_argument("--caption-balance needs a model that reads sentences (--text-encoder, or --init-from "
                                "or a checkpoint of such a model): it compares captions by their sentence embeddings");
  // A model that reads sentences: every caption of both splits through the frozen encoder, once.
  CaptionFeatureTable caption_table;
  if (config.sentence) {
    const std::string encoder_dir = o.text_encoder.empty() ? find_text_encoder(o.model_dir) : o.text_encoder;
    const auto encoder = SentenceEncoder::load(encoder_dir);
    config.sentence->check_encoder(*encoder, initial ? o.init_from : checkpoint.path());
    std::vector<std::string> texts = caption_texts(train_clips), val_texts = caption_texts(val_clips);
    texts.insert(texts.end(), val_texts.begin(), val_texts.end());
    caption_table = CaptionFeatureTable::encode(
        *encoder, texts, config.sentence->max_tokens,
        o.progress && ranks.is_main() ? [&](int64_t d, int64_t n, const std::string& s) { return o.progress(0, o.iterations, s + " " + std::to_string(d) + "/" + std::to_string(n)); } : ProgressFn{});
    log(std::to_string(caption_table.size()) + " distinct captions encoded by " + config.sentence->encoder_model +
        " from " + encoder_dir);
  }
  const CaptionFeatureTable* captions = config.sentence ? &caption_table : nullptr;
  if (captions && ranks.is_main()) {
    std::vector<double> train_seconds;
    for (const TokenClip& clip : train_clips)
      train_seconds.push_back(double(clip.tokens.size() * fpt) / double(config.fps));
    build_repertoire(train_clips, train_seconds, val_clips, caption_table, log).save(o.model_dir);
  }
  if (config.denoiser.num_codes != tokenizer.codebook_size())
    throw std::runtime_error((initial ? "--init-from " + o.init_from : "checkpoint " + checkpoint.path()) +
                             " was trained on a VQ-VAE of " + std::to_string(config.denoiser.num_codes) +
                             " codes, " + o.model_dir + " has " + std::to_string(tokenizer.codebook_size()) +
                             (initial ? "" : "; delete the checkpoint to start afresh"));
  const int64_t min_train_tokens = 4;  // shorter clips teach little; generation starts at config.min_tokens
  auto train_segments = make_segments(train_clips, vocabulary, config.fps, fpt, min_train_tokens, captions);
  auto val_segments = make_segments(val_clips, vocabulary, config.fps, fpt, min_train_tokens, captions);
  if (train_segments.empty())
    throw std::runtime_error(o.data_dir + ": no captioned training clip has at least " +
                             std::to_string(min_train_tokens * fpt) + " frames");
  log((captions ? std::string("sentence encoder; ") : "vocabulary " + std::to_string(vocabulary.size()) + " words; ") +
      std::to_string(train_segments.size()) +
      " training captions over " + std::to_string(train_clips.size()) + " clips, " +
      std::to_string(val_segments.size()) + " validation captions");

  // Training captions holding each vocabulary word, for the coverage report of generation.
  nlohmann::json word_counts = [&]() -> nlohmann::json {
    if (captions) return nullptr;  // the model reads words it never saw; its repertoire is the captions'
    std::vector<std::vector<int64_t>> ids;
    for (const TokenSegment& s : train_segments) ids.push_back(s.word_ids);
    CaptionWordCounts counts = count_caption_words(ids, vocabulary);
    counts.source = "moddm train diffusion";
    return counts.to_json();
  }();

  torch::manual_seed(o.seed);
  MotionDiffusion model(config);
  if (initial && config.sentence) {
    model_file::assign_module_tensors(*model, model_file::module_tensors(*initial), o.init_from);
    log("initialised from " + o.init_from);
  } else if (initial) {
    auto tensors = model_file::module_tensors(*initial);
    auto& words = tensors.at(kWordEmbeddingName);
    auto grown = model_file::module_tensors(*model).at(kWordEmbeddingName).detach().clone();
    grown.narrow(0, 0, words.size(0)).copy_(words);
    words = grown;
    model_file::assign_module_tensors(*model, tensors, o.init_from);
    log("initialised from " + o.init_from);
  }
  // Dropout masks differ between ranks (each draws its own rows' masks); rank 0 keeps the one-process stream.
  if (ranks.rank() > 0) torch::manual_seed(o.seed + static_cast<uint64_t>(ranks.rank()));
  MaskAndReplaceSchedule schedule(config.denoiser.num_codes, config.denoiser.steps);
  StepSampler step_sampler(config.denoiser.steps);
  torch::optim::AdamW optimizer(model->parameters(), torch::optim::AdamWOptions(o.lr).betas({0.9, 0.96}).weight_decay(o.weight_decay));
  auto gen = at::make_generator<at::CPUGeneratorImpl>(o.seed);
  std::mt19937_64 rng(o.seed);
  TrainingState state;
  std::optional<ParameterAverage> average;
  if (o.weight_average > 0) average.emplace(*model, o.weight_average);
  const auto write_extra = [&](torch::serialize::OutputArchive& archive) {
    archive.write("config", string_tensor(model->config().to_json().dump()));
    archive.write("vocabulary", string_tensor(vocabulary.to_json().dump()));
    archive.write("step_history", step_sampler.history());
    archive.write("step_counts", step_sampler.counts());
    archive.write("torch_rng", gen.get_state());
    archive.write("batch_rng", rng_tensor(rng));
    if (average) average->write(archive);
  };
  if (resuming) {
    state = checkpoint.load(*model, optimizer, [&](torch::serialize::InputArchive& archive) {
      const auto read = [&archive](const char* key) { return model_file::read_archive_tensor(archive, key); };
      step_sampler.history().copy_(read("step_history"));
      step_sampler.counts().copy_(read("step_counts"));
      gen.set_state(read("torch_rng"));
      set_rng(rng, read("batch_rng"));
      if (average && !average->read(archive, checkpoint.path())) average.reset();
    });
    log("resumed from " + checkpoint.path() + " at step " + std::to_string(state.step));
    if (o.weight_average > 0 && !average) {
      average.emplace(*model, o.weight_average);
      log("the checkpoint holds no weight average: it starts from the checkpoint's weights");
    }
  }
  const auto csv = open_training_log(log_path, "step,lr,loss,vb,aux,val_loss,val_vb,val_aux,iterations_per_second",
                                     resuming, state.step, ranks);
  const auto num_params = [&] {
    int64_t n = 0;
    for (const auto& p : model->parameters()) n += p.numel();
    return n;
  }();
  log("model: " + std::to_string(num_params) + " parameters; config " + config.to_json().dump());
  if (average)
    log("validating and saving the weights' moving average (decay " + format_figure(average->decay(), 6) + ", " +
        std::to_string(average->updates()) + " updates so far)");
  if (ranks.world_size() > 1)
    log("data-parallel: " + std::to_string(ranks.world_size()) + " ranks, " + std::to_string(o.batch / ranks.world_size()) +
        " rows of each batch of " + std::to_string(o.batch) + " per rank; " +
        format_figure(Distributed::gradient_bytes(model->parameters()) / 1e6, 3) + " MB of gradients per step");

  TrainDiffusionResult result;
  result.best_step = state.best_step;
  const double seconds_before = state.seconds;
  const int64_t first_step = state.step;
  TrainerOptions to = trainer_options(o);
  to.stop_after = o.stop_after;
  Trainer trainer(to, {o.lr, o.warmup, o.iterations, o.final_lr_fraction}, optimizer, state, ranks, csv.get());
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
                        {"seconds", trainer.elapsed()},
                        {"train_clips", train_clips.size()},
                        {"train_captions", train_segments.size()},
                        {"val_captions", val_segments.size()},
                        {"word_dropout", o.word_dropout},
                        {"text_encoder", o.text_encoder.empty() ? nlohmann::json() : nlohmann::json(o.text_encoder)},
                        {"word_counts", word_counts},
                        {"kept", o.keep_last ? "last validated step" : "best validated step"},
                        {"best_step", state.best_step},
                        {"best_validation", result.best.to_json()},
                        {"last_train_loss", result.last_train_loss},
                        {"parameters", num_params},
                        {"weight_average", average ? nlohmann::json{{"decay", average->decay()}, {"updates", average->updates()}} : nlohmann::json()},
                        {"command_line", o.command_line}};
    return s;
  };
  // Every rank validates (the same samples, the same result), so that none waits on rank 0 past the timeout.
  auto validate_and_keep = [&](int64_t step) {
    DiffusionValidation v =
        validate_diffusion(model, schedule, val_clips, val_segments, o.val_samples, o.batch, o.seed + 7, captions);
    result.last = v;
    const bool improved = trainer.improves(step, v.loss);
    if (improved) {
      result.best = v;
      result.best_step = step;
    }
    if ((improved || o.keep_last) && ranks.is_main()) save_diffusion(o.model_dir, model, vocabulary, summary(step));
    log("step " + std::to_string(step) + ": validation loss " + format_figure(v.loss, 5) + " (vb " +
        format_figure(v.vb, 5) + ", -log p(x0) " + format_figure(v.aux, 5) + "); best at step " +
        std::to_string(state.best_step));
  };
  // What is validated and saved: the weights' average when the run keeps one, else the trained weights.
  const auto with_kept_weights = [&](const std::function<void()>& use) {
    if (average)
      average->with_averages(*model, use);
    else
      use();
  };
  auto run_validation = [&](int64_t step) {
    if (!val_segments.empty()) with_kept_weights([&] { validate_and_keep(step); });
  };

  model->train();
  std::uniform_int_distribution<size_t> pick(0, train_segments.size() - 1);
  // With source weights, caption or action balance a caption is drawn by its weight instead; the plain draw keeps
  // older runs' stream.
  const bool weighted_draw = !source_weights.empty() || o.caption_balance > 0 || o.action_balance > 0;
  std::discrete_distribution<size_t> pick_weighted;
  if (weighted_draw) {
    std::vector<double> weights = caption_rarity_weights(train_segments, caption_table, o.caption_balance);
    if (o.action_balance > 0) {
      std::vector<std::string> actions;
      for (const TokenSegment& segment : train_segments) {
        const ClipLabels* l = find_clip_labels(clip_labels, train_set.clip(segment.clip).id);
        actions.push_back(l ? l->action : std::string());
      }
      const std::vector<double> boost = rare_label_weights(actions, o.action_balance);
      std::map<std::string, double> raised;  // action -> its boost, for the log
      for (size_t i = 0; i < weights.size(); ++i) {
        weights[i] *= boost[i];
        if (boost[i] > 1) raised[actions[i]] = boost[i];
      }
      std::string line = "actions balanced (exponent " + format_figure(o.action_balance, 3) + "), drawn more often:";
      for (const auto& [action, b] : raised) line += " " + action + " " + format_figure(b, 3) + "x";
      log(raised.empty() ? "actions balanced: every action is as common as the median one" : line);
    }
    if (!source_weights.empty()) {
      std::vector<std::string> segment_sources;
      for (const TokenSegment& segment : train_segments) segment_sources.push_back(train_set.clip(segment.clip).source);
      weights = source_item_weights(segment_sources, source_weights, weights);
      std::string line = "source weights of the training captions:";
      for (const auto& [name, w] : source_weights) line += " " + name + " " + format_figure(w, 3);
      log(line);
    }
    if (o.caption_balance > 0) {
      // How much the balance moved the draw: the weight the most and the least drawn caption get against uniform.
      const auto [low, high] = std::minmax_element(weights.begin(), weights.end());
      const double total = std::accumulate(weights.begin(), weights.end(), 0.0), uniform = total / double(weights.size());
      log("captions balanced by meaning (exponent " + format_figure(o.caption_balance, 3) + ", cosine >= " +
          format_figure(kNearCaptionCosine, 2) + "): draws from " + format_figure(*low / uniform, 3) + "x to " +
          format_figure(*high / uniform, 3) + "x a uniform draw");
    }
    pick_weighted = std::discrete_distribution<size_t>(weights.begin(), weights.end());
  }
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  Trainer::Hooks hooks;
  hooks.step = [&](int64_t, double) {
    // The whole batch and its noise, drawn alike on every rank; the networks run on this rank's rows only.
    std::vector<const TokenSegment*> rows;
    std::vector<bool> drop;
    for (int64_t b = 0; b < o.batch; ++b) {
      rows.push_back(&train_segments[weighted_draw ? pick_weighted(rng) : pick(rng)]);
      drop.push_back(unit(rng) < config.caption_drop);
    }
    TokenBatch batch = make_batch(train_clips, rows, config.denoiser.max_tokens, schedule.mask_index(), rng);
    drop_words(batch.word_ids, o.word_dropout, rng);  // no draw at 0: earlier runs reproduce
    auto [t, p_t] = step_sampler.sample(o.batch, gen);
    auto x0 = batch.tokens.clamp_max(schedule.num_codes() - 1);
    auto x_t = schedule.q_sample(x0, t, gen);
    const auto [begin, end] = ranks.shard(o.batch);
    const std::vector<bool> dropped(drop.begin() + begin, drop.begin() + end);
    auto logits = model->forward(ranks.shard_rows(x_t), ranks.shard_rows(t), ranks.shard_rows(batch.valid),
                                 batch.condition(model, captions, size_t(begin), size_t(end), dropped));
    DiffusionLoss l = diffusion_loss(schedule, ranks.shard_rows(x0), ranks.shard_rows(x_t), ranks.shard_rows(t), logits,
                                     ranks.shard_rows(batch.valid), ranks.shard_rows(p_t), config.aux_weight);
    // The loss is per valid token of the whole batch: this rank's part is its rows' tokens' share.
    const torch::Tensor tokens = batch.valid.to(torch::kFloat32).sum(1).clamp_min(1.0);
    const double share = ranks.shard_rows(tokens).sum().item<double>() / tokens.sum().item<double>();
    optimizer.zero_grad();
    (l.loss * (share * ranks.world_size())).backward();
    ranks.average_gradients(model->parameters());
    if (o.clip_grad_norm > 0) torch::nn::utils::clip_grad_norm_(model->parameters(), o.clip_grad_norm);
    optimizer.step();
    if (average) average->update(*model);
    step_sampler.update(t, ranks.gather_rows(l.vb.detach(), o.batch));
    const double rows_share = 1.0 / static_cast<double>(o.batch);
    return std::vector<double>{l.loss.item<double>() * share, l.vb.sum().item<double>() * rows_share,
                               l.aux.sum().item<double>() * rows_share};
  };
  hooks.status = [&](const std::vector<double>& f, double lr) {
    result.last_train_loss = f[0];
    char status[96];
    std::snprintf(status, sizeof status, "loss %.4f lr %.2g", f[0], lr);
    return std::string(status);
  };
  hooks.row = [&](const Trainer::Hooks::Row& r) {
    if (r.validating) run_validation(r.step);
    std::ostringstream row;
    row << r.step << "," << format_figure(r.lr) << "," << format_figure(r.means[0]) << "," << format_figure(r.means[1])
        << "," << format_figure(r.means[2]) << "," << (r.validating ? format_figure(result.last.loss) : "") << ","
        << (r.validating ? format_figure(result.last.vb) : "") << ","
        << (r.validating ? format_figure(result.last.aux) : "") << "," << format_figure(r.steps_per_second, 4);
    return row.str();
  };
  hooks.save_checkpoint = [&] { checkpoint.save(*model, optimizer, trainer.state(), write_extra); };
  result.interrupted = trainer.run(hooks);
  if (val_segments.empty() && !result.interrupted && ranks.is_main())
    with_kept_weights([&] { save_diffusion(o.model_dir, model, vocabulary, summary(state.step)); });
  result.step = state.step;
  result.seconds = state.seconds;
  result.best_step = state.best_step;
  const double trained = state.seconds - seconds_before;
  result.iterations_per_second = trained > 0 ? double(state.step - first_step) / trained : 0;
  return result;
}

}  // namespace moddm
