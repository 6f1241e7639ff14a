#include "models/motion_generator.h"

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <stdexcept>

#include "models/model_file.h"
#include "motion/ground_placement.h"
#include "text/clauses.h"
#include "text/tokenizer.h"

namespace fs = std::filesystem;

namespace moddm {

namespace {

int64_t get_int(const nlohmann::json& j, const char* key) {
  if (!j.contains(key) || !j[key].is_number_integer())
    throw std::runtime_error(std::string("diffusion config: field \"") + key + "\" is missing or not an integer");
  return j[key].get<int64_t>();
}

}  // namespace

void DiffusionConfig::validate() const {
  if (sentence) {
    sentence->validate();
  } else {
    text.validate();
  }
  denoiser.validate();
  if (denoiser.context_width != (sentence ? sentence->width : text.width))
    throw std::invalid_argument("diffusion config: the denoiser's context width must equal the text condition's width");
  if (min_tokens < 1 || min_tokens > denoiser.max_tokens)
    throw std::invalid_argument("diffusion config: min_tokens must be within [1, max_tokens]");
  if (frames_per_token < 1 || fps < 1) throw std::invalid_argument("diffusion config: frames_per_token and fps must be positive");
  // A timeline of kMaxTimelineSeconds is seconds * fps / frames_per_token tokens; 16 frames is the VQ-VAE's most.
  model_file::require_at_most(frames_per_token, 16, "diffusion config: frames_per_token");
  model_file::require_at_most(fps, 240, "diffusion config: fps");
  if (!(caption_drop >= 0.0 && caption_drop < 1.0)) throw std::invalid_argument("diffusion config: caption_drop must be in [0, 1)");
  if (!(aux_weight >= 0.0)) throw std::invalid_argument("diffusion config: aux_weight must be >= 0");
  if (!(default_guidance >= 0.0 && default_guidance <= 100.0))
    throw std::invalid_argument("diffusion config: the default guidance must be in [0, 100]");
  if (!(default_truncation > 0.0 && default_truncation <= 1.0))
    throw std::invalid_argument("diffusion config: the default truncation must be in (0, 1]");
}

nlohmann::json DiffusionConfig::to_json() const {
  nlohmann::json j = {{"denoiser", denoiser.to_json()}, {"min_tokens", min_tokens},
                      {"frames_per_token", frames_per_token}, {"fps", fps}, {"caption_drop", caption_drop},
                      {"aux_weight", aux_weight},
                      {"sampling", {{"guidance", default_guidance}, {"truncation", default_truncation}}}};
  if (sentence) {
    j["sentence_condition"] = sentence->to_json();
  } else {
    j["text_encoder"] = text.to_json();
  }
  return j;
}

DiffusionConfig DiffusionConfig::from_json(const nlohmann::json& j) {
  if (!j.is_object() || !(j.contains("text_encoder") || j.contains("sentence_condition")) || !j.contains("denoiser"))
    throw std::runtime_error("diffusion config: needs a \"text_encoder\" or \"sentence_condition\" section and a \"denoiser\" one");
  DiffusionConfig c;
  if (j.contains("sentence_condition")) {
    c.sentence = SentenceConditionConfig::from_json(j["sentence_condition"]);
  } else {
    c.text = TextEncoderConfig::from_json(j["text_encoder"]);
  }
  c.denoiser = DenoiserConfig::from_json(j["denoiser"]);
  c.min_tokens = get_int(j, "min_tokens");
  c.frames_per_token = get_int(j, "frames_per_token");
  c.fps = get_int(j, "fps");
  c.caption_drop = j.value("caption_drop", c.caption_drop);
  c.aux_weight = j.value("aux_weight", c.aux_weight);
  if (j.contains("sampling")) {
    const nlohmann::json& sampling = j["sampling"];
    if (!sampling.is_object()) throw std::runtime_error("diffusion config: \"sampling\" must be an object");
    c.default_guidance = sampling.value("guidance", c.default_guidance);
    c.default_truncation = sampling.value("truncation", c.default_truncation);
  }
  c.validate();
  return c;
}

MotionDiffusionImpl::MotionDiffusionImpl(const DiffusionConfig& config) : config_(config) {
  config_.validate();
  if (config_.sentence) {
    sentence_condition = register_module("sentence_condition", SentenceCondition(*config_.sentence));
  } else {
    text_encoder = register_module("text_encoder", TextEncoder(config_.text));
  }
  denoiser = register_module("denoiser", Denoiser(config_.denoiser));
}

TextCondition MotionDiffusionImpl::condition_sentences(const std::vector<const CaptionFeatures*>& captions,
                                                       const std::vector<bool>& drop) {
  if (!sentence_condition)
    throw std::logic_error("this diffusion model reads word ids of its own vocabulary, not sentence-encoder features");
  return sentence_condition->forward(captions, drop);
}

TextCondition MotionDiffusionImpl::condition(const std::vector<std::vector<int64_t>>& ids, const std::vector<bool>& drop) {
  if (!text_encoder)
    throw std::logic_error("this diffusion model reads sentence-encoder features, not word ids");
  const int64_t B = int64_t(ids.size());
  auto packed = pack_word_ids(ids, config_.text.max_words);
  auto use_null = torch::zeros({B}, torch::kBool);
  bool any_text = false;
  for (int64_t b = 0; b < B; ++b) {
    bool null = ids[b].empty() || (!drop.empty() && drop[b]);
    use_null[b] = null;
    any_text = any_text || !null;
  }
  auto null = text_encoder->null_condition(B);
  if (!any_text) return null;
  // Rows without words get one pad word attended to, then are replaced by the null condition.
  auto valid = packed.second.clone();
  valid.index_put_({torch::indexing::Slice(), 0}, true);
  return select_conditions(text_encoder->forward(packed.first, valid), null, use_null);
}

void save_diffusion(const std::string& dir, MotionDiffusion& model, const Vocabulary& vocabulary,
                    const nlohmann::json& summary, bool half) {
  nlohmann::json m = {{"format", kDiffusionFormat},
                      {"format_version", kDiffusionFormatVersion},
                      {"weights", kDiffusionWeights},
                      {"weights_dtype", half ? "float16" : "float32"},
                      {"config", model->config().to_json()},
                      {"vocabulary", vocabulary.to_json()},
                      {"training", summary}};
  fs::create_directories(dir);
  model_file::TensorMap tensors = model_file::module_tensors(*model);
  model_file::save_tensors((fs::path(dir) / kDiffusionWeights).string(),
                           half ? model_file::half_precision(std::move(tensors)) : tensors);
  model_file::write_manifest(dir, kDiffusionManifest, m);
}

MotionDiffusion load_diffusion(const std::string& dir, Vocabulary& vocabulary, nlohmann::json& manifest) {
  manifest = model_file::read_manifest(dir, kDiffusionManifest, kDiffusionFormat, kDiffusionFormatVersion);
  const std::string path = (fs::path(dir) / kDiffusionManifest).string();
  DiffusionConfig config;
  try {
    if (!manifest.contains("config") || !manifest.contains("vocabulary"))
      throw std::runtime_error("lacks \"config\" or \"vocabulary\"");
    config = DiffusionConfig::from_json(manifest["config"]);
    vocabulary = Vocabulary::from_json(manifest["vocabulary"]);
  } catch (const std::exception& e) {
    throw std::runtime_error(path + ": " + e.what() + "; copy the model again or retrain with `moddm train diffusion`");
  }
  if (!config.sentence && vocabulary.size() != config.text.vocab_size)
    throw std::runtime_error(path + ": the vocabulary has " + std::to_string(vocabulary.size()) +
                             " words but the text encoder expects " + std::to_string(config.text.vocab_size));
  MotionDiffusion model(config);
  const std::string weights = model_file::weights_path(dir, kDiffusionManifest, manifest, kDiffusionWeights);
  model_file::assign_module_tensors(*model, model_file::load_tensors(weights), weights);
  model->eval();
  return model;
}

MotionGenerator::MotionGenerator(std::string dir, MotionTokenizer tokenizer, MotionDiffusion model, Vocabulary vocabulary,
                                 nlohmann::json manifest)
    : dir_(std::move(dir)), tokenizer_(std::move(tokenizer)), model_(std::move(model)),
      vocabulary_(std::move(vocabulary)), manifest_(std::move(manifest)),
      schedule_(model_->config().denoiser.num_codes, model_->config().denoiser.steps) {
  try {
    lexicon_ = &WordNetLexicon::shared();
  } catch (const std::exception&) {
    lexicon_ = nullptr;
  }
  const nlohmann::json training = manifest_.value("training", nlohmann::json::object());
  if (training.is_object() && training.contains("word_counts") && !training["word_counts"].is_null()) {
    try {
      word_counts_ = CaptionWordCounts::from_json(training["word_counts"]);
    } catch (const std::exception& e) {
      throw std::runtime_error((fs::path(dir_) / kDiffusionManifest).string() + ": " + e.what());
    }
  }
}

std::shared_ptr<MotionGenerator> MotionGenerator::load(const std::string& model_dir) {
  if (!fs::is_directory(model_dir))
    throw std::runtime_error("model directory " + model_dir + " does not exist; pass --model DIR (a directory with "
                             "vqvae.json and diffusion.json) or set MODDM_MODEL");
  MotionTokenizer tokenizer = MotionTokenizer::load(model_dir);
  Vocabulary vocabulary;
  nlohmann::json manifest;
  MotionDiffusion model = load_diffusion(model_dir, vocabulary, manifest);
  if (model->config().denoiser.num_codes != tokenizer.codebook_size())
    throw std::runtime_error(model_dir + ": diffusion.json was trained on " +
                             std::to_string(model->config().denoiser.num_codes) + " codes but vqvae.json has " +
                             std::to_string(tokenizer.codebook_size()) + "; retrain the diffusion on this VQ-VAE");
  if (model->config().frames_per_token != tokenizer.config().frames_per_token())
    throw std::runtime_error(model_dir + ": diffusion and VQ-VAE disagree on frames per token");
  std::shared_ptr<SentenceEncoder> encoder;
  if (model->config().sentence) {
    encoder = SentenceEncoder::load(find_text_encoder(model_dir));
    model->config().sentence->check_encoder(*encoder, (fs::path(model_dir) / kDiffusionManifest).string());
    if (!Repertoire::exists(model_dir))
      throw std::runtime_error(model_dir + " has no " + Repertoire::kManifest + " (what the model was trained on, for "
                               "telling prompts it knows from others); build it with `moddm model repertoire --model " +
                               model_dir + " --data DATA`, DATA the prepared set it was trained on");
  }
  auto generator = std::shared_ptr<MotionGenerator>(
      new MotionGenerator(model_dir, std::move(tokenizer), std::move(model), std::move(vocabulary), std::move(manifest)));
  if (encoder) generator->repertoire_ = Repertoire::load(model_dir);
  generator->sentence_encoder_ = std::move(encoder);
  return generator;
}

void MotionDiffusionImpl::set_sampling_defaults(double guidance, double truncation) {
  DiffusionConfig changed = config_;
  changed.default_guidance = guidance;
  changed.default_truncation = truncation;
  changed.validate();
  config_ = changed;
}

SamplingOptions MotionGenerator::default_sampling() const {
  SamplingOptions options;
  options.guidance = config().default_guidance;
  options.truncation = config().default_truncation;
  return options;
}

Encoded MotionGenerator::encode_prompt(const std::string& prompt) const {
  if (sentence_encoder_) return {};
  return vocabulary_.encode(prompt, lexicon_, /*drop_unknown_punctuation=*/true);
}

std::vector<int64_t> MotionGenerator::sentence_token_ids(const std::string& caption) const {
  return sentence_encoder_ ? sentence_encoder_->token_ids(caption) : std::vector<int64_t>{};
}

namespace {

ClauseCoverage repertoire_coverage(const Repertoire& repertoire, const std::string& clause, const torch::Tensor& sentence) {
  ClauseCoverage c;
  c.prompt = clause;
  c.captions = int64_t(repertoire.size());
  c.repertoire = repertoire.match(clause, sentence);
  return c;
}

}  // namespace

ClauseCoverage MotionGenerator::clause_coverage(const std::string& clause) const {
  if (sentence_encoder_) {
    const std::vector<CaptionFeatures> features = encode_captions(*sentence_encoder_, {clause}, config().sentence->max_tokens);
    return repertoire_coverage(repertoire_, clause, features.front().sentence);
  }
  return moddm::clause_coverage(clause, vocabulary_, word_counts_, lexicon_);
}

std::vector<ClauseCoverage> MotionGenerator::coverage(const std::string& prompt) const {
  std::vector<std::string> clauses = split_clauses(prompt, lexicon_);
  if (clauses.size() <= 1) clauses = {prompt};  // one clause is read exactly as written
  std::vector<ClauseCoverage> out;
  for (const std::string& clause : clauses) out.push_back(clause_coverage(clause));
  return out;
}

int64_t MotionGenerator::tokens_for_seconds(double seconds) const {
  if (!std::isfinite(seconds) || seconds <= 0.0 || seconds > kMaxTimelineSeconds + 1e-9) {
    char buf[200];
    std::snprintf(buf, sizeof buf, "duration %g s is outside what one request supports (more than 0 and at most %.0f s)",
                  seconds, kMaxTimelineSeconds);
    throw std::invalid_argument(buf);
  }
  const auto& c = config();
  return std::max<int64_t>(1, std::llround(seconds * double(c.fps) / double(c.frames_per_token)));
}

int64_t MotionGenerator::context_tokens(double seconds) const {
  if (!std::isfinite(seconds) || seconds < 0.0)
    throw std::invalid_argument("the context must be 0 s or more, got " + std::to_string(seconds));
  const auto& c = config();
  return std::llround(seconds * double(c.fps) / double(c.frames_per_token));
}

std::vector<TimelineWindow> plan_timeline(int64_t before, const std::vector<int64_t>& segment_tokens, int64_t after,
                                          int64_t max_tokens, int64_t min_tokens, int64_t context) {
  if (before < 0 || after < 0 || context < 0 || min_tokens < 1 || max_tokens < min_tokens)
    throw std::invalid_argument("timeline: bad token counts");
  if (segment_tokens.empty()) throw std::invalid_argument("timeline: nothing to generate (no segments)");
  int64_t total = before + after;
  for (int64_t n : segment_tokens) {
    if (n < 1) throw std::invalid_argument("timeline: every segment needs at least one token");
    total += n;
  }
  if (total < min_tokens)
    throw std::invalid_argument("the motion would be " + std::to_string(total) + " tokens long, shorter than the " +
                                std::to_string(min_tokens) + " this model generates at least; ask for a longer duration");
  context = std::min(context, (max_tokens - 1) / 2);  // leaves every window room for a new token between contexts
  std::vector<TimelineWindow> windows;
  int64_t pos = before;
  for (size_t s = 0; s < segment_tokens.size(); ++s) {
    const bool last_segment = s + 1 == segment_tokens.size();
    const int64_t right_context = last_segment ? std::min(context, after) : 0;
    for (int64_t left_to_do = segment_tokens[s]; left_to_do > 0;) {
      int64_t left = std::min(context, pos);
      int64_t chunk = left_to_do;
      if (left + chunk + right_context > max_tokens) {
        // Near-equal parts: each holds max_tokens - context new tokens, the last one also its right context.
        const int64_t middle = max_tokens - context, last = middle - right_context;
        const int64_t parts = 1 + (std::max<int64_t>(left_to_do - last, 0) + middle - 1) / middle;
        chunk = std::min((left_to_do + parts - 1) / parts, max_tokens - left);
      }
      int64_t right = chunk == left_to_do ? right_context : 0;
      // Too short a window takes more of the given motion on its left, then on its right, then samples ahead
      // of its part (those tokens are sampled again by the next window).
      int64_t missing = std::max<int64_t>(0, min_tokens - (left + chunk + right));
      const int64_t more_left = std::min(missing, pos - left);
      left += more_left;
      missing -= more_left;
      TimelineWindow w;
      w.begin = pos - left;
      w.first_new = pos;
      w.end_new = pos + chunk;
      w.end = std::min(total, w.end_new + right + missing);
      w.begin = std::max<int64_t>(0, std::min(w.begin, w.end - min_tokens));
      w.segment = s;
      windows.push_back(w);
      pos += chunk;
      left_to_do -= chunk;
    }
  }
  return windows;
}

std::vector<PlannedSegment> MotionGenerator::plan_segments(const GenerationRequest& request) const {
  std::vector<PlannedSegment> out;
  if (!request.segments.empty()) {
    for (const Segment& segment : request.segments) out.push_back({segment.prompt, 0, tokens_for_seconds(segment.seconds)});
    return out;
  }
  const int64_t total = tokens_for_seconds(request.seconds);
  std::vector<std::string> clauses = split_clauses(request.prompt, lexicon_);
  if (clauses.size() == 1) clauses.front() = request.prompt;  // one clause is read exactly as written
  const int64_t n = int64_t(clauses.size());
  if (total < n)
    throw std::invalid_argument("the prompt has " + std::to_string(n) + " clauses but " + std::to_string(request.seconds) +
                                " s holds only " + std::to_string(total) + " tokens; give it more time or use segments");
  for (int64_t k = 0; k < n; ++k) out.push_back({clauses[size_t(k)], 0, total / n + (k < total % n ? 1 : 0)});
  return out;
}

std::vector<TimelineWindow> MotionGenerator::plan_windows(const GenerationRequest& request) const {
  return plan_windows(request, plan_segments(request));
}

std::vector<TimelineWindow> MotionGenerator::plan_windows(const GenerationRequest& request,
                                                          const std::vector<PlannedSegment>& segments) const {
  std::vector<int64_t> tokens;
  for (const PlannedSegment& segment : segments) tokens.push_back(segment.tokens);
  return plan_timeline(int64_t(request.before.size()), tokens, int64_t(request.after.size()),
                       config().denoiser.max_tokens, config().min_tokens, context_tokens(request.context_seconds));
}

namespace {

// Window 0 keeps the request's seed, so a motion of one window samples exactly as it always has.
uint64_t window_seed(uint64_t seed, size_t window) {
  if (window == 0) return seed;
  uint64_t z = seed + 0x9E3779B97F4A7C15ull * uint64_t(window);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return z ^ (z >> 31);
}

}  // namespace

GenerationResult MotionGenerator::generate(const GenerationRequest& request, const ProgressFn& progress) const {
  if (request.count < 1 || request.count > 64)
    throw std::invalid_argument("count must be between 1 and 64, got " + std::to_string(request.count));
  GenerationResult result;
  result.segments = plan_segments(request);
  const std::vector<TimelineWindow> windows = plan_windows(request, result.segments);
  const int64_t K = config().denoiser.num_codes;
  for (const auto* given : {&request.before, &request.after})
    for (int64_t token : *given)
      if (token < 0 || token >= K)
        throw std::invalid_argument("given tokens must be codes in [0, " + std::to_string(K) + "), got " +
                                    std::to_string(token));
  const int64_t n = request.count, before = int64_t(request.before.size()), after = int64_t(request.after.size());
  int64_t position = before;
  for (PlannedSegment& segment : result.segments) {
    segment.first_token = position;
    position += segment.tokens;
  }
  const int64_t total = position + after;
  // The timeline, and which of its tokens were given (the rest are sampled, window by window).
  auto timeline = torch::zeros({n, total}, torch::kLong);
  auto given = torch::zeros({total}, torch::kBool);
  if (before > 0) {
    timeline.narrow(1, 0, before).copy_(torch::tensor(request.before, torch::kLong).expand({n, before}));
    given.narrow(0, 0, before).fill_(true);
  }
  if (after > 0) {
    timeline.narrow(1, total - after, after).copy_(torch::tensor(request.after, torch::kLong).expand({n, after}));
    given.narrow(0, total - after, after).fill_(true);
  }

  torch::NoGradGuard no_grad;
  // Each caption's rows, then the null rows, encoded and projected once for all its windows and steps.
  std::vector<DenoiserContext> both_of;
  std::vector<bool> unconditional;
  for (const PlannedSegment& segment : result.segments) {
    if (sentence_encoder_) {
      const bool empty = segment.prompt.find_first_not_of(" \t\r\n") == std::string::npos;
      const std::vector<CaptionFeatures> caption =
          empty ? std::vector<CaptionFeatures>{}
                : encode_captions(*sentence_encoder_, {segment.prompt}, config().sentence->max_tokens);
      std::vector<const CaptionFeatures*> rows(size_t(2 * n), nullptr);
      if (!empty) std::fill(rows.begin(), rows.begin() + n, &caption.front());
      both_of.push_back(model_->denoiser->prepare(model_->condition_sentences(rows)));
      unconditional.push_back(empty);
      if (!empty) result.coverage.push_back(repertoire_coverage(repertoire_, segment.prompt, caption.front().sentence));
      continue;
    }
    Encoded encoded = encode_prompt(segment.prompt);
    std::vector<std::vector<int64_t>> ids(size_t(n), encoded.ids);
    ids.resize(size_t(2 * n));
    both_of.push_back(model_->denoiser->prepare(model_->condition(ids)));
    unconditional.push_back(encoded.ids.empty());
    for (WordMapping& m : encoded.mappings) result.word_mappings.push_back(std::move(m));
    result.coverage.push_back(clause_coverage(segment.prompt));
  }
  const int64_t steps = int64_t(sampling_steps(schedule_.steps(), request.sampling.steps).size());
  const int64_t all_steps = steps * int64_t(windows.size());
  for (size_t w = 0; w < windows.size(); ++w) {
    const TimelineWindow& window = windows[w];
    const int64_t length = window.end - window.begin;
    const DenoiserContext& both = both_of[window.segment];
    const DenoiserContext cond = both.rows(0, n);
    X0Predictor predict = [&](const torch::Tensor& x_t, int64_t t, bool with_null) {
      return model_->denoiser->forward(x_t, torch::full({1}, t, torch::kLong), torch::Tensor(), with_null ? both : cond);
    };
    SamplingOptions options = request.sampling;
    options.seed = window_seed(request.sampling.seed, w);
    if (unconditional[window.segment]) options.guidance = 1.0;  // the caption rows already hold the null condition
    // Given: the tokens left of the window's part (given or sampled before) and the given ones on its right.
    auto position_in_window = torch::arange(window.begin, window.end, torch::kLong);
    auto keep = (position_in_window < window.first_new) | given.narrow(0, window.begin, length);
    KnownTokens known;
    if (keep.any().item<bool>()) known = {timeline.narrow(1, window.begin, length), keep, request.noised_context};
    const int64_t done_before = steps * int64_t(w);
    ProgressFn window_progress;
    if (progress)
      window_progress = [&](int64_t done, int64_t, const std::string& status) {
        return progress(done_before + done, all_steps, status);
      };
    auto sampled = sample_tokens(schedule_, predict, n, length, options, window_progress, known);
    timeline.narrow(1, window.first_new, window.end_new - window.first_new)
        .copy_(sampled.narrow(1, window.first_new - window.begin, window.end_new - window.first_new));
  }
  result.tokens = timeline;
  result.features = tokenizer_.decode_batch(timeline);
  // The decoder looks ahead, so the new tokens reshape the decoding of the given ones before them (and behind
  // them): the given parts keep their own decoding, their reconstruction, up to the blend frames at the seams.
  const int64_t f = config().frames_per_token, blend = kSpliceBlendFrames;
  auto keep_own_decoding = [&](int64_t first_token, int64_t tokens, bool seam_at_end) {
    const int64_t frames = tokens * f;
    auto alone = tokenizer_.decode_batch(timeline.narrow(1, first_token, tokens));
    auto distance = seam_at_end ? torch::arange(frames - 1, -1, -1, torch::kFloat32) : torch::arange(frames, torch::kFloat32);
    auto own = ((distance + 1.0) / double(blend + 1)).clamp_max(1.0).view({1, frames, 1});
    auto part = result.features.narrow(1, first_token * f, frames);
    part.copy_(own * alone + (1.0 - own) * part);
  };
  if (before > 0) keep_own_decoding(0, before, /*seam_at_end=*/true);
  if (after > 0) keep_own_decoding(total - after, after, /*seam_at_end=*/false);
  result.before_tokens = before;
  result.after_tokens = after;
  result.frames_per_token = config().frames_per_token;
  return result;
}

std::vector<int64_t> MotionGenerator::encode_motion(const Features& raw, bool keep_end, const TokenSearch& search) const {
  const int64_t f = config().frames_per_token;
  const int64_t rows = raw.rows() / f * f;
  if (rows == 0)
    throw std::invalid_argument("the given motion has " + std::to_string(raw.rows()) + " frames; it needs at least " +
                                std::to_string(f) + " (one token)");
  return tokenizer_.encode(keep_end ? Features(raw.bottomRows(rows)) : Features(raw.topRows(rows)), search);
}

std::string default_model_dir() {
  if (const char* env = std::getenv("MODDM_MODEL"); env && *env) return env;
  const std::string shipped = model_file::shipped_model_dir("default", kDiffusionManifest);
  return shipped.empty() ? "models/default" : shipped;
}

}  // namespace moddm
