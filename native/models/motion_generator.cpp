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

int64_t MotionGenerator::piece_tokens(const ClauseCoverage& coverage, int64_t tokens) const {
  const auto& r = coverage.repertoire;
  if (!r || r->outside || !(r->clip_seconds > 0.0)) return 0;
  const int64_t piece = std::max(config().min_tokens, tokens_for_seconds(r->clip_seconds));
  return tokens > piece ? piece : 0;
}

std::vector<PlannedSegment> MotionGenerator::plan_segments(const GenerationRequest& request) const {
  std::vector<PlannedSegment> out = timeline_segments(request);
  if (request.pieces && sentence_encoder_)
    for (PlannedSegment& segment : out)
      if (segment.prompt.find_first_not_of(" \t\r\n") != std::string::npos)
        segment.piece_tokens = piece_tokens(clause_coverage(segment.prompt), segment.tokens);
  return out;
}

std::vector<PlannedSegment> MotionGenerator::timeline_segments(const GenerationRequest& request) const {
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
  if (request.lengths_from_text) {
    if (!sentence_encoder_)
      throw std::invalid_argument("lengths from the text need a model that reads sentences (this one has its own "
                                  "vocabulary and knows no lengths of its training clips); give the length in seconds "
                                  "instead");
    if (!repertoire_.records_seconds())
      throw std::invalid_argument("this model's repertoire records no lengths of its training clips (format 1), so it "
                                  "cannot tell a length from the text: rebuild it with `moddm model repertoire --model "
                                  "DIR --data DATA`, or give the length in seconds instead");
    for (PlannedSegment& segment : out) {
      if (segment.prompt.find_first_not_of(" \t\r\n") == std::string::npos) continue;
      const auto& r = clause_coverage(segment.prompt).repertoire;
      if (r && !r->outside && r->clip_seconds > 0.0)
        segment.tokens = std::max(config().min_tokens, tokens_for_seconds(r->clip_seconds));
    }
  }
  return out;
}

std::vector<TimelineWindow> MotionGenerator::plan_windows(const GenerationRequest& request) const {
  return plan_windows(request, plan_segments(request));
}

std::vector<TimelineWindow> MotionGenerator::plan_windows(const GenerationRequest& request,
                                                          const std::vector<PlannedSegment>& segments) const {
  std::vector<int64_t> tokens, pieces;
  for (const PlannedSegment& segment : segments) {
    tokens.push_back(segment.tokens);
    pieces.push_back(segment.piece_tokens);
  }
  return plan_timeline(int64_t(request.before.size()), tokens, int64_t(request.after.size()),
                       config().denoiser.max_tokens, config().min_tokens, context_tokens(request.context_seconds),
                       pieces);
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
  result.segments = timeline_segments(request);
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
      // One entry per segment; an empty caption has nothing to match.
      result.coverage.push_back(empty ? ClauseCoverage{segment.prompt, {}, 0, std::nullopt}
                                      : repertoire_coverage(repertoire_, segment.prompt, caption.front().sentence));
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
  if (request.pieces && sentence_encoder_)
    for (size_t k = 0; k < result.segments.size(); ++k)
      result.segments[k].piece_tokens = piece_tokens(result.coverage[k], result.segments[k].tokens);
  const std::vector<TimelineWindow> windows = plan_windows(request, result.segments);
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
