#include "eval/evaluation.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <memory>
#include <random>
#include <sstream>
#include <stdexcept>

#include "eval/evaluator.h"
#include "models/motion_generator.h"
#include "models/torch_runtime.h"
#include "models/vqvae.h"
#include "motion/feature_codec.h"
#include "dataset/motion_dataset.h"

namespace fs = std::filesystem;

namespace moddm {
namespace {

using Clock = std::chrono::steady_clock;
double since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

// A test caption with its motion segment and labels.
struct EvalItem {
  std::string caption;
  Features motion;  // raw, at most 196 rows, a multiple of 4
  int action = -1, style = -1;
};

Features torch_to_features(const torch::Tensor& t) {
  torch::Tensor c = t.to(torch::kFloat64).contiguous();
  return Eigen::Map<const Features>(c.data_ptr<double>(), c.size(0), c.size(1));
}

std::vector<EvalItem> test_items(const MotionDataset& test, const Evaluator& evaluator,
                                 const std::unordered_map<std::string, ClipLabels>& labels, uint64_t seed,
                                 int64_t& dropped) {
  std::mt19937_64 rng(seed);
  std::vector<EvalItem> items;
  dropped = 0;
  for (size_t i = 0; i < test.size(); ++i) {
    const MotionClip& clip = test.clip(i);
    if (clip.captions.empty()) {
      ++dropped;
      continue;
    }
    std::uniform_int_distribution<size_t> pick(0, clip.captions.size() - 1);
    const Caption& caption = clip.captions[pick(rng)];
    auto [begin, end] = caption_rows(clip, caption);
    int64_t length = std::min<int64_t>(end - begin, kMaxFrames);
    length -= length % kFramesPerToken;
    if (length < kMinFrames) {  // shorter than the generator's shortest motion: no fair paired comparison
      ++dropped;
      continue;
    }
    EvalItem item;
    item.caption = caption.text;
    item.motion = test.clip_features(i).middleRows(begin, length);
    if (const ClipLabels* l = find_clip_labels(labels, clip.id)) {
      item.action = evaluator.action_index(l->action);
      item.style = evaluator.style_index(l->style);
    }
    items.push_back(std::move(item));
  }
  std::shuffle(items.begin(), items.end(), rng);
  return items;
}

double labelled_accuracy(const std::vector<int>& predicted, const std::vector<EvalItem>& items, bool action) {
  std::vector<int> p, l;
  for (size_t i = 0; i < items.size(); ++i) {
    int label = action ? items[i].action : items[i].style;
    if (label < 0) continue;
    p.push_back(predicted[i]);
    l.push_back(label);
  }
  return l.empty() ? std::nan("") : metrics::accuracy(p, l);
}

class RowScorer {
 public:
  RowScorer(const Evaluator& evaluator, const EvalOptions& options, const std::vector<EvalItem>& items,
            Eigen::MatrixXd text, Eigen::MatrixXd reference)
      : evaluator_(evaluator), options_(options), items_(items), text_(std::move(text)),
        reference_(std::move(reference)) {}

  void score(MetricRow& row, const std::vector<Features>& motions,
             const std::vector<Eigen::MatrixXd>* multimodality_groups = nullptr) const {
    auto analysis = evaluator_.analyse_motions(motions);
    // The same seed for every row: every row is scored on the same pools and pairs.
    std::mt19937_64 rng(options_.seed ^ 0x5eedULL);
    std::vector<double> t1, t2, t3, div, mm;
    for (int r = 0; r < options_.repeats; ++r) {
      auto rp = metrics::r_precision(text_, analysis.embeddings, options_.pool, 3, rng);
      t1.push_back(rp[0]);
      t2.push_back(rp[1]);
      t3.push_back(rp[2]);
      div.push_back(metrics::diversity(analysis.embeddings, options_.diversity_pairs, rng));
      if (multimodality_groups) mm.push_back(metrics::multimodality(*multimodality_groups, options_.mm_pairs, rng));
    }
    row.top1 = metrics::summarize(t1);
    row.top2 = metrics::summarize(t2);
    row.top3 = metrics::summarize(t3);
    row.diversity = metrics::summarize(div);
    if (multimodality_groups) {
      row.multimodality = metrics::summarize(mm);
      row.has_multimodality = true;
    }
    row.fid = {metrics::fid(analysis.embeddings, reference_), 0.0};
    row.mm_dist = {metrics::matching_distance(text_, analysis.embeddings), 0.0};
    row.action_accuracy = labelled_accuracy(analysis.action, items_, true);
    row.style_accuracy = labelled_accuracy(analysis.style, items_, false);
    for (size_t i = 0; i < items_.size(); ++i) {
      if (items_[i].action < 0) continue;
      auto& [hits, count] = row.action_hits[evaluator_.config().actions[items_[i].action]];
      hits += analysis.action[i] == items_[i].action;
      ++count;
    }
    std::vector<Joints> joints;
    for (const Features& f : motions) joints.push_back(features_to_joints(f));
    row.physics = physics::measure_physics(joints);
    row.motions = static_cast<int64_t>(motions.size());
  }

 private:
  const Evaluator& evaluator_;
  const EvalOptions& options_;
  const std::vector<EvalItem>& items_;
  Eigen::MatrixXd text_, reference_;
};

// A generated row's sampling settings and the model that serves it.
constexpr double kContinuedSeconds = 2.0;

struct GeneratedRow {
  MetricRow row;
  std::shared_ptr<MotionGenerator> generator;
  SamplingOptions sampling;
  bool multimodality = false;
  // Each motion continues the first kContinuedSeconds of another test item's real motion and is scored on its new
  // frames only: does in-painting after given motion still follow the caption?
  bool continued = false;
  double cost() const {  // relative cost per motion: denoiser steps, doubled by the guidance's null pass
    int64_t steps = sampling.steps > 0 ? sampling.steps : generator->schedule().steps();
    return static_cast<double>(steps) * (sampling.guidance == 1.0 ? 1.0 : 2.0);
  }
};

std::string scale_text(double s) {
  std::ostringstream o;
  o << s;
  return o.str();
}

}  // namespace

nlohmann::json MetricRow::to_json() const {
  auto iv = [](const metrics::Interval& i) { return nlohmann::json{{"mean", i.mean}, {"ci95", i.half_width}}; };
  nlohmann::json j = {{"key", key}, {"name", name}};
  if (!skipped.empty()) {
    j["skipped"] = skipped;
    return j;
  }
  auto number = [](double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr); };
  j["r_precision_top1"] = iv(top1);
  j["r_precision_top2"] = iv(top2);
  j["r_precision_top3"] = iv(top3);
  j["fid"] = iv(fid);
  j["mm_dist"] = iv(mm_dist);
  j["diversity"] = iv(diversity);
  j["multimodality"] = has_multimodality ? iv(multimodality) : nlohmann::json(nullptr);
  j["action_accuracy"] = number(action_accuracy);
  j["style_accuracy"] = number(style_accuracy);
  j["action_hits"] = nlohmann::json::object();
  for (const auto& [action, hc] : action_hits) j["action_hits"][action] = {{"hits", hc.first}, {"count", hc.second}};
  j["foot_skating_ratio"] = physics.foot_skating_ratio;
  j["floor_penetration_m"] = physics.floor_penetration_m;
  j["jerk_m_per_s3"] = physics.jerk;
  j["motions"] = motions;
  j["seconds_per_motion"] = seconds_per_motion;
  if (steps > 0 || guidance > 0) {
    j["guidance"] = guidance;
    j["truncation"] = truncation;
    j["steps"] = steps;
  }
  return j;
}

nlohmann::json EvalReport::to_json() const {
  nlohmann::json j = {{"format", "moddm-eval"}, {"format_version", 1}, {"settings", settings}};
  j["rows"] = nlohmann::json::array();
  for (const auto& r : rows) j["rows"].push_back(r.to_json());
  j["guidance_sweep"] = nlohmann::json::array();
  for (const auto& r : sweep) j["guidance_sweep"].push_back(r.to_json());
  return j;
}

std::string EvalReport::to_markdown() const {
  auto cell = [](const metrics::Interval& i, int digits) {
    std::ostringstream o;
    o.setf(std::ios::fixed);
    o.precision(digits);
    o << i.mean;
    if (i.half_width > 0) o << " ± " << i.half_width;
    return o.str();
  };
  auto fixed = [](double v, int digits) {
    if (!std::isfinite(v)) return std::string("–");
    std::ostringstream o;
    o.setf(std::ios::fixed);
    o.precision(digits);
    o << v;
    return o.str();
  };
  auto table = [&](const std::vector<MetricRow>& rs) {
    std::ostringstream o;
    o << "| Row | R@1 ↑ | R@2 ↑ | R@3 ↑ | FID ↓ | MM-Dist ↓ | Diversity → | MModality ↑ | Action acc ↑ | Style acc ↑ "
         "| Foot skate ↓ | Penetration (cm) ↓ | Jerk (m/s³) | s / motion |\n";
    o << "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n";
    for (const auto& r : rs) {
      if (!r.skipped.empty()) {
        o << "| " << r.name << " | skipped: " << r.skipped << " |||||||||||||\n";
        continue;
      }
      o << "| " << r.name << " | " << cell(r.top1, 3) << " | " << cell(r.top2, 3) << " | " << cell(r.top3, 3) << " | "
        << cell(r.fid, 3) << " | " << cell(r.mm_dist, 3) << " | " << cell(r.diversity, 3) << " | "
        << (r.has_multimodality ? cell(r.multimodality, 3) : "–") << " | " << fixed(r.action_accuracy, 3) << " | "
        << fixed(r.style_accuracy, 3) << " | " << fixed(r.physics.foot_skating_ratio, 3) << " | "
        << fixed(100 * r.physics.floor_penetration_m, 2) << " | " << fixed(r.physics.jerk, 1) << " | "
        << fixed(r.seconds_per_motion, 3) << " |\n";
    }
    return o.str();
  };
  // Which actions a row gets wrong: the classifier's hits per action label of the texts.
  auto action_table = [](const std::vector<MetricRow>& rs) {
    std::vector<const MetricRow*> scored;
    for (const auto& r : rs)
      if (r.skipped.empty() && !r.action_hits.empty()) scored.push_back(&r);
    if (scored.empty()) return std::string();
    std::ostringstream o;
    o << "| Action |";
    for (const MetricRow* r : scored) o << " " << r->key << " |";
    o << "\n|---|";
    for (size_t i = 0; i < scored.size(); ++i) o << "---|";
    o << "\n";
    for (const auto& [action, first] : scored.front()->action_hits) {
      o << "| " << action << " (" << first.second << ") |";
      for (const MetricRow* r : scored) {
        auto it = r->action_hits.find(action);
        o << " " << (it == r->action_hits.end() ? 0 : it->second.first) << " |";
      }
      o << "\n";
    }
    return o.str();
  };
  std::ostringstream o;
  o << table(rows);
  if (!sweep.empty()) o << "\nGuidance sweep\n\n" << table(sweep);
  if (std::string by_action = action_table(rows); !by_action.empty())
    o << "\nMotions recognised as their text's action, of (texts with that action)\n\n" << by_action;
  return o.str();
}

EvalReport run_evaluation(const EvalOptions& o, const ProgressFn& progress,
                          const std::function<void(const std::string&)>& log) {
  auto say = [&](const std::string& s) {
    if (log) log(s);
  };
  if (o.repeats < 1) throw std::invalid_argument("--repeats must be at least 1");
  if (o.pool < 2) throw std::invalid_argument("--pool must be at least 2");
  if (o.texts < o.pool)
    throw std::invalid_argument("--texts (" + std::to_string(o.texts) + ") must be at least one R-precision pool (" +
                                std::to_string(o.pool) + ")");
  if (o.mm_texts > 0 && o.mm_generations < o.mm_pairs)
    throw std::invalid_argument("--mm-generations must be at least --mm-pairs");
  for (const std::string& r : o.rows)
    if (r != "real" && r != "recon" && r != "moddm" && r != "noguide" && r != "t200" && r != "t50" && r != "fast25" &&
        r != "continued")
      throw std::invalid_argument("unknown row '" + r +
                                  "'; rows are real, recon, moddm, noguide, t200, t50, fast25, continued");
  if (o.split != "val" && o.split != "test")
    throw std::invalid_argument("--split must be val or test, got '" + o.split + "'");
  if (!o.guidance_sweep.empty() && o.split != "val")
    throw std::invalid_argument("a guidance sweep chooses a setting, so it runs on the validation split: add --split val, "
                                "then report the test split once with --guidance S");
  o.recon_search.validate();
  configure_torch_threads(o.threads);
  const auto started = Clock::now();

  Evaluator evaluator = Evaluator::load(o.evaluator_dir);
  MotionDataset test = MotionDataset::load(o.data_dir, o.split);
  auto labels = read_clip_labels(o.data_dir);
  int64_t dropped = 0;
  std::vector<EvalItem> all = test_items(test, evaluator, labels, o.seed, dropped);
  if (static_cast<int64_t>(all.size()) < o.texts)
    throw std::invalid_argument("the " + o.split + " split has " + std::to_string(all.size()) + " usable captions (" +
                                std::to_string(dropped) + " clips shorter than 40 rows left out), fewer than --texts " +
                                std::to_string(o.texts));
  std::vector<Features> reference_motions;
  for (const auto& it : all) reference_motions.push_back(it.motion);
  Eigen::MatrixXd reference = evaluator.analyse_motions(reference_motions).embeddings;
  std::vector<EvalItem> items(all.begin(), all.begin() + o.texts);
  std::vector<std::string> captions;
  for (const auto& it : items) captions.push_back(it.caption);
  RowScorer scorer(evaluator, o, items, evaluator.embed_texts(captions), reference);

  EvalReport report;
  report.settings = {{"data", fs::absolute(o.data_dir).string()},
                     {"model", o.model_dir.empty() ? "" : fs::absolute(o.model_dir).string()},
                     {"evaluator", fs::absolute(o.evaluator_dir).string()},
                     {"split", o.split},
                     {"items", all.size()},
                     {"clips_left_out", dropped},
                     {"recon_search", o.recon_search.to_json()},
                     {"texts", o.texts},
                     {"repeats", o.repeats},
                     {"pool", o.pool},
                     {"diversity_pairs", o.diversity_pairs},
                     {"mm_texts", o.mm_texts},
                     {"mm_generations", o.mm_generations},
                     {"mm_pairs", o.mm_pairs},
                     {"seed", o.seed},
                     {"threads", o.threads},
                     {"protocol", "one generation per text; repeats redraw R-precision pools and Diversity / "
                                  "MultiModality pairs; FID against every item of the split"}};

  // Models: the main one (VQ-VAE + diffusion) and optional T=200 / T=50 ones.
  auto wants = [&](const std::string& r) { return std::find(o.rows.begin(), o.rows.end(), r) != o.rows.end(); };
  const bool need_generator = wants("moddm") || wants("noguide") || wants("t200") || wants("t50") ||
                              wants("fast25") || wants("continued") || !o.guidance_sweep.empty();
  std::shared_ptr<MotionGenerator> generator;
  std::string generator_problem;
  if (o.model_dir.empty()) generator_problem = "no --model given";
  else if (!fs::exists(fs::path(o.model_dir) / kDiffusionManifest))
    generator_problem = "no " + std::string(kDiffusionManifest) + " in " + o.model_dir;
  else if (need_generator) generator = MotionGenerator::load(o.model_dir);
  SamplingOptions sampling;
  if (generator) sampling = generator->default_sampling();
  if (o.guidance) sampling.guidance = *o.guidance;
  if (o.truncation) sampling.truncation = *o.truncation;
  report.settings["sampling"] = {{"guidance", sampling.guidance}, {"truncation", sampling.truncation}, {"pieces", o.pieces}};
  // How a row samples, for its name: "s=2" or "s=2, truncation 0.9".
  auto settings_text = [&](double guidance) {
    std::string text = "s=" + scale_text(guidance);
    if (sampling.truncation < 1.0) text += ", truncation " + scale_text(sampling.truncation);
    return text;
  };

  std::vector<MetricRow> rows;
  std::vector<GeneratedRow> generated;
  for (const std::string& key : o.rows) {
    MetricRow row;
    row.key = key;
    if (key == "real") {
      row.name = "Real motion (" + o.split + ")";
      std::vector<Features> motions;
      for (const auto& it : items) motions.push_back(it.motion);
      scorer.score(row, motions);
      rows.push_back(row);
      continue;
    }
    if (key == "recon") {
      row.name = o.recon_search.candidates == 1 ? "VQ-VAE reconstruction, nearest-code encoding"
                                                : "VQ-VAE reconstruction, token search (" +
                                                      std::to_string(o.recon_search.candidates) + " codes, lookahead " +
                                                      std::to_string(o.recon_search.lookahead) + ")";
      if (o.model_dir.empty() || !fs::exists(fs::path(o.model_dir) / kVqManifest)) {
        row.skipped = o.model_dir.empty() ? "no --model given" : "no " + std::string(kVqManifest) + " in " + o.model_dir;
        rows.push_back(row);
        continue;
      }
      MotionTokenizer tokenizer = MotionTokenizer::load(o.model_dir);
      std::vector<Features> motions;
      auto t0 = Clock::now();
      for (const auto& it : items) motions.push_back(tokenizer.decode(tokenizer.encode(it.motion, o.recon_search)));
      row.seconds_per_motion = since(t0) / static_cast<double>(items.size());
      scorer.score(row, motions);
      rows.push_back(row);
      continue;
    }
    GeneratedRow g;
    g.row = row;
    g.generator = generator;
    g.sampling = sampling;
    if (!generator) {
      g.row.name = key;
      g.row.skipped = generator_problem;
      rows.push_back(g.row);
      continue;
    }
    const int64_t T = generator->schedule().steps();
    const std::string s = settings_text(sampling.guidance);
    if (key == "moddm") {
      g.row.name = "MoDDM T=" + std::to_string(T) + ", " + s;
      g.multimodality = o.mm_texts > 0;
    } else if (key == "noguide") {
      g.sampling.guidance = 1.0;
      g.row.name = "MoDDM T=" + std::to_string(T) + ", no guidance (s=1)";
    } else if (key == "continued") {
      g.continued = true;
      g.row.name = "MoDDM T=" + std::to_string(T) + ", " + s + ", continuing " + scale_text(kContinuedSeconds) +
                   " s of another real test motion";
    } else if (key == "fast25") {
      g.sampling.steps = std::min<int64_t>(25, T);
      g.row.name = "MoDDM T=" + std::to_string(T) + ", fast sampling " + std::to_string(g.sampling.steps) +
                   " steps, " + s;
    } else {  // t200 / t50
      const int64_t want = key == "t200" ? 200 : 50;
      const std::string& dir = key == "t200" ? o.model_t200_dir : o.model_t50_dir;
      if (!dir.empty()) {
        g.generator = MotionGenerator::load(dir);
        const int64_t own = g.generator->schedule().steps();
        g.row.name = "MoDDM T=" + std::to_string(own) + " (own model), " + s;
      } else if (T == want) {
        g.row.name = "MoDDM T=" + std::to_string(T) + ", " + s;
      } else if (T > want) {
        g.sampling.steps = want;
        g.row.name = "MoDDM T=" + std::to_string(T) + " model, " + std::to_string(want) +
                     " strided steps (not a T=" + std::to_string(want) + " model), " + s;
      } else {
        g.row.name = "MoDDM T=" + std::to_string(want);
        g.row.skipped = "needs a model trained with T=" + std::to_string(want) + " (--model-t" +
                        std::to_string(want) + "); this model has T=" + std::to_string(T);
        rows.push_back(g.row);
        continue;
      }
    }
    g.row.guidance = g.sampling.guidance;
    g.row.truncation = g.sampling.truncation;
    g.row.steps = g.sampling.steps > 0 ? g.sampling.steps : g.generator->schedule().steps();
    rows.push_back(g.row);
    generated.push_back(g);
  }
  for (double scale : o.guidance_sweep) {
    GeneratedRow g;
    g.row.key = "guidance=" + scale_text(scale);
    if (!generator) {
      g.row.name = "s=" + scale_text(scale);
      g.row.skipped = generator_problem;
      report.sweep.push_back(g.row);
      continue;
    }
    g.generator = generator;
    g.sampling = sampling;
    g.sampling.guidance = scale;
    g.row.name = "MoDDM T=" + std::to_string(generator->schedule().steps()) + ", " + settings_text(scale);
    g.row.guidance = scale;
    g.row.truncation = sampling.truncation;
    g.row.steps = generator->schedule().steps();
    generated.push_back(g);
  }

  // Generation: the cost is counted in denoiser passes, and the first motion's time estimates the whole.
  double total_units = 0;
  int64_t total_motions = 0;
  for (const auto& g : generated) {
    total_units += g.cost() * static_cast<double>(items.size() + (g.multimodality ? o.mm_texts * o.mm_generations : 0));
    total_motions += static_cast<int64_t>(items.size()) + (g.multimodality ? o.mm_texts * o.mm_generations : 0);
  }
  int64_t done = 0;
  double units_done = 0, seconds_generating = 0;
  bool estimated = false;
  for (auto& g : generated) {
    std::vector<Features> motions;
    auto t0 = Clock::now();
    for (size_t i = 0; i < items.size(); ++i) {
      GenerationRequest request;
      request.prompt = items[i].caption;
      request.seconds = static_cast<double>(items[i].motion.rows()) / kFps;
      request.seconds = std::clamp(request.seconds, g.generator->config().min_seconds(), g.generator->config().max_seconds());
      request.sampling = g.sampling;
      request.pieces = o.pieces;
      request.sampling.seed = o.seed * 1000003ULL + i;  // the same seed per text in every row
      auto t1 = Clock::now();
      if (g.continued) {
        const Features& given = items[(i + 1) % items.size()].motion;
        request.before = g.generator->encode_motion(given.topRows(std::min<Eigen::Index>(given.rows(), kContinuedSeconds * kFps)),
                                                    /*keep_end=*/true);
      }
      GenerationResult result = g.generator->generate(request);
      seconds_generating += since(t1);
      units_done += g.cost();
      motions.push_back(torch_to_features(
          result.features[0].narrow(0, result.new_begin(), result.new_end() - result.new_begin())));
      ++done;
      if (!estimated) {
        estimated = true;
        say("generation: " + std::to_string(total_motions) + " motions over " + std::to_string(generated.size()) +
            " settings; the first took " + format_duration(seconds_generating) + ", estimated total " +
            format_duration(seconds_generating / units_done * total_units));
      }
      report_progress(progress, done, total_motions, g.row.key);
    }
    g.row.seconds_per_motion = since(t0) / static_cast<double>(items.size());
    std::vector<Eigen::MatrixXd> groups;
    if (g.multimodality) {
      for (int64_t i = 0; i < o.mm_texts; ++i) {
        std::vector<Features> variations;
        for (int64_t start = 0; start < o.mm_generations; start += 64) {
          GenerationRequest request;
          request.prompt = items[i].caption;
          request.seconds = std::clamp(static_cast<double>(items[i].motion.rows()) / kFps,
                                       g.generator->config().min_seconds(), g.generator->config().max_seconds());
          request.count = std::min<int64_t>(64, o.mm_generations - start);
          request.sampling = g.sampling;
          request.pieces = o.pieces;
          request.sampling.seed = (o.seed + 7919ULL) * 1000003ULL + i * 1009ULL + start;
          GenerationResult result = g.generator->generate(request);
          for (int64_t k = 0; k < request.count; ++k) variations.push_back(torch_to_features(result.features[k]));
          done += request.count;
          report_progress(progress, done, total_motions, g.row.key + " multimodality");
        }
        groups.push_back(evaluator.analyse_motions(variations).embeddings);
      }
    }
    scorer.score(g.row, motions, g.multimodality ? &groups : nullptr);
  }
  for (auto& r : rows)
    for (const auto& g : generated)
      if (g.row.key == r.key) r = g.row;
  for (const auto& g : generated)
    if (g.row.key.rfind("guidance=", 0) == 0) report.sweep.push_back(g.row);
  report.rows = rows;
  report.settings["seconds"] = since(started);
  return report;
}

}  // namespace moddm
