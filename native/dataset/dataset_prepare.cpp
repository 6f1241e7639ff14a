#include "dataset/dataset_prepare.h"

#include <algorithm>
#include <atomic>
#include <cctype>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <mutex>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>
#include <stdexcept>
#include <thread>

#include "motion/asf_amc.h"
#include "motion/bvh.h"
#include "motion/feature_codec.h"
#include "motion/npy.h"
#include "motion/skeleton_map.h"
#include "dataset/source_tables.h"
#include "motion/text_util.h"
#include "text/captions.h"
#include "text/pos_tagger.h"

namespace fs = std::filesystem;

namespace moddm {
namespace {

struct ClipRecord {
  std::string id, split, recording, content, style;
  int64_t first_frame = 0, last_frame = 0, rows = 0;
  size_t source = 0;
  std::string file;  // the motion file, for errors
};

uint64_t fnv1a(const std::string& s, uint64_t seed) {
  uint64_t h = 1469598103934665603ull ^ (seed * 0x9e3779b97f4a7c15ull);
  for (unsigned char c : s) {
    h ^= c;
    h *= 1099511628211ull;
  }
  // splitmix64 finaliser: FNV-1a alone leaves the high bits of names that differ in the last character alike.
  h = (h ^ (h >> 30)) * 0xbf58476d1ce4e5b9ull;
  h = (h ^ (h >> 27)) * 0x94d049bb133111ebull;
  return h ^ (h >> 31);
}

// The motion as a BVH clip at the file's true frame rate, with its axes.
BvhClip load_motion(const SourceClip& source) {
  if (source.info.format == "amc") {
    const AsfSkeleton skeleton = read_asf(source.info.skeleton.string());
    const AmcMotion motion = read_amc(source.path.string(), skeleton);
    // AMC frame number n holds capture frame n - 1.
    if (motion.first_frame_number - 1 != source.info.first_frame)
      throw std::runtime_error(source.path.string() + ": starts at AMC frame " + std::to_string(motion.first_frame_number) +
                               " but files.tsv gives first_frame " + std::to_string(source.info.first_frame) +
                               " (capture frame = AMC frame - 1); correct files.tsv");
    return amc_to_bvh(skeleton, motion, source.info.file_fps);
  }
  BvhClip clip = read_bvh(source.path.string());
  if (source.info.file_fps > 0) clip.frame_time = 1.0 / source.info.file_fps;
  return clip;
}

// Bandai-Namco label lists: cfg/content_label.txt lines like "dataset-1_walk", 0-based.
std::vector<std::string> read_label_list(const fs::path& file) {
  std::ifstream in(file);
  std::vector<std::string> labels;
  std::string line;
  while (std::getline(in, line)) {
    line = trim(line);
    if (!line.empty()) labels.push_back(strip_dataset_prefix(line));
  }
  return labels;
}

struct LabelSet {
  std::vector<std::string> contents, styles;
};

// Finds cfg/ beside or above the clip's folder, as the Bandai-Namco datasets lay it out.
const LabelSet* labels_for(const fs::path& clip, std::map<fs::path, LabelSet>& cache) {
  for (fs::path dir = clip.parent_path(); !dir.empty(); dir = dir.parent_path()) {
    fs::path cfg = dir / "cfg";
    if (fs::exists(cfg / "content_label.txt") && fs::exists(cfg / "style_label.txt")) {
      auto it = cache.find(cfg);
      if (it == cache.end())
        it = cache.emplace(cfg, LabelSet{read_label_list(cfg / "content_label.txt"),
                                         read_label_list(cfg / "style_label.txt")}).first;
      return &it->second;
    }
    if (dir == dir.parent_path()) break;
  }
  return nullptr;
}

std::vector<SourceClip> discover_sources(const fs::path& source, const std::string& captions_option,
                                        std::vector<SkippedFile>& skipped) {
  if (!fs::is_directory(source))
    throw std::runtime_error(source.string() + ": not a folder; give a folder of .bvh files");
  fs::path captions_file = captions_option;
  if (captions_file.empty()) {
    for (const char* name : {"captions.csv", "captions.tsv"})
      if (fs::exists(source / name)) captions_file = source / name;
  }
  std::vector<SourceClip> clips;
  if (!captions_file.empty()) {
    const std::map<std::string, FileInfo> files =
        fs::exists(source / "files.tsv") ? read_files_table(source / "files.tsv", source) : std::map<std::string, FileInfo>{};
    for (auto& [path, clip] : read_captions_file(captions_file, source)) {
      if (const auto it = files.find(path); it != files.end()) clip.info = it->second;
      if (!fs::exists(clip.path)) {
        skipped.push_back({clip.path.string(), "not found: listed in " + captions_file.string()});
      } else if (clip.path.extension() == ".amc" && clip.info.format != "amc") {
        skipped.push_back({clip.path.string(), "no ASF skeleton: list the AMC file in files.tsv with its skeleton"});
      } else {
        clips.push_back(clip);
      }
    }
    return clips;
  }
  std::map<fs::path, LabelSet> label_cache;
  std::vector<fs::path> files;
  for (const auto& entry : fs::recursive_directory_iterator(source))
    if (entry.is_regular_file() && entry.path().extension() == ".bvh") files.push_back(entry.path());
  std::sort(files.begin(), files.end());
  for (const auto& file : files) {
    SourceClip clip;
    clip.path = file;
    clip.recording = fs::relative(file, source).replace_extension().generic_string();
    fs::path label_file = fs::path(file).replace_extension(".json");
    const LabelSet* labels = labels_for(file, label_cache);
    if (!fs::exists(label_file) || !labels) {
      skipped.push_back({file.string(), "no caption: neither a captions file nor a Bandai-Namco label (.json + cfg/)"});
      continue;
    }
    try {
      std::ifstream in(label_file);
      auto json = nlohmann::json::parse(in);
      size_t content = json.at("content").get<size_t>(), style = json.at("style").get<size_t>();
      clip.content = labels->contents.at(content);
      clip.style = labels->styles.at(style);
    } catch (const std::exception& e) {
      skipped.push_back({file.string(), "unreadable label file " + label_file.string() + ": " + e.what()});
      continue;
    }
    clips.push_back(clip);
  }
  return clips;
}

void write_lines(const fs::path& file, const std::vector<std::string>& lines) {
  std::ofstream out(file);
  for (const auto& line : lines) out << line << '\n';
  if (!out) throw std::runtime_error(file.string() + ": write failed");
}

void write_motion(const fs::path& out, const std::string& id, const EncodedMotion& motion,
                  const std::vector<std::string>& captions) {
  NpyArray features{{motion.features.rows(), kFeatureDim},
                    std::vector<double>(motion.features.data(), motion.features.data() + motion.features.size())};
  write_npy((out / "new_joint_vecs" / (id + ".npy")).string(), features);
  NpyArray joints{{motion.joints.rows(), kNumJoints, 3},
                  std::vector<double>(motion.joints.data(), motion.joints.data() + motion.joints.size())};
  write_npy((out / "new_joints" / (id + ".npy")).string(), joints);
  std::vector<std::string> lines;
  for (const auto& caption : captions) lines.push_back(caption + "#" + humanml3d_token_line(caption) + "#0.0#0.0");
  write_lines(out / "texts" / (id + ".txt"), lines);
}

// Per-dimension sums over the training features, for Mean.npy / Std.npy.
struct FeatureMoments {
  Eigen::ArrayXd sum = Eigen::ArrayXd::Zero(kFeatureDim), sum_sq = Eigen::ArrayXd::Zero(kFeatureDim);
  int64_t count = 0;
  void add(const Features& f) {
    sum += f.colwise().sum().transpose().array();
    sum_sq += f.array().square().colwise().sum().transpose();
    count += f.rows();
  }
  void merge(const FeatureMoments& o) {
    sum += o.sum;
    sum_sq += o.sum_sq;
    count += o.count;
  }
};

void prepare_output(const fs::path& out) {
  if (fs::exists(out) && !fs::is_directory(out))
    throw std::runtime_error(out.string() + " exists and is not a folder");
  if (fs::exists(out) && !fs::is_empty(out)) {
    if (!fs::exists(out / "dataset.json"))
      throw std::runtime_error(out.string() + " is not empty and is not a moddm dataset; give an empty or new folder");
    for (const char* dir : {"new_joints", "new_joint_vecs", "texts"}) fs::remove_all(out / dir);
  }
  for (const char* dir : {"new_joints", "new_joint_vecs", "texts"}) fs::create_directories(out / dir);
}

}  // namespace

std::vector<std::pair<int64_t, int64_t>> split_windows(int64_t frames, int64_t max_frames) {
  std::vector<std::pair<int64_t, int64_t>> windows;
  if (frames <= 0 || max_frames <= 0) return windows;
  const int64_t count = (frames + max_frames - 1) / max_frames;
  for (int64_t w = 0; w < count; ++w) windows.emplace_back(frames * w / count, frames * (w + 1) / count);
  return windows;
}

std::string split_for_recording(const std::string& recording, uint64_t seed, double val_fraction,
                                double test_fraction) {
  const double u = static_cast<double>(fnv1a(recording, seed) >> 11) / static_cast<double>(1ull << 53);
  if (u < test_fraction) return "test";
  if (u < test_fraction + val_fraction) return "val";
  return "train";
}

PrepareSource parse_prepare_source(const std::string& text) {
  const auto valid = [](const std::string& name) {
    return !name.empty() && std::all_of(name.begin(), name.end(), [](unsigned char c) {
      return std::isalnum(c) || c == '-' || c == '_' || c == '.';
    });
  };
  const size_t eq = text.find('=');
  if (eq != std::string::npos && valid(text.substr(0, eq)) && !fs::exists(text)) {
    if (eq + 1 == text.size()) throw std::invalid_argument("source '" + text + "' names no folder after '='");
    return {text.substr(0, eq), text.substr(eq + 1)};
  }
  std::string name = fs::path(text).lexically_normal().filename().string();
  if (name.empty() || name == "." || name == "..") name = fs::absolute(text).lexically_normal().filename().string();
  if (name.empty()) name = fs::absolute(text).lexically_normal().parent_path().filename().string();
  for (auto& c : name)
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '-' || c == '_' || c == '.')) c = '_';
  return {name.empty() ? "source" : name, text};
}

std::string PrepareSummary::to_text() const {
  std::ostringstream s;
  s.setf(std::ios::fixed);
  s.precision(2);
  s << "prepared " << clips << " clips (" << train_clips << " train, " << val_clips << " val, " << test_clips
    << " test) from " << source_files << " source files: " << frames << " frames at 20 fps, " << hours
    << " hours, in " << seconds << " s\n";
  if (sources.size() > 1)
    for (const auto& per : sources)
      s << "  " << per.name << ": " << per.clips << " clips (" << per.train_clips << " train, " << per.val_clips
        << " val, " << per.test_clips << " test; split by " << per.split_rule << "), " << per.hours << " hours, from "
        << per.source_files << " files (" << per.skipped_files << " skipped or cut short)\n";
  if (!skipped.empty()) {
    // Reasons are grouped by their text before the first ':' so that "too short: 28 frames" and
    // "too short: 31 frames" count together.
    s << "skipped " << skipped.size() << " files:\n";
    std::map<std::string, std::vector<const SkippedFile*>> by_reason;
    for (const auto& skip : skipped) by_reason[skip.reason.substr(0, skip.reason.find(':'))].push_back(&skip);
    for (const auto& [reason, files] : by_reason) {
      s << "  " << files.size() << " x " << reason << ", e.g. " << files.front()->file << ": " << files.front()->reason
        << '\n';
    }
  }
  return s.str();
}

PrepareSummary prepare_dataset(const PrepareOptions& options, const ProgressFn& progress) {
  const auto start = std::chrono::steady_clock::now();
  if (options.captions_per_clip < 1) throw std::invalid_argument("captions per clip must be at least 1");
  if (options.val_fraction < 0 || options.test_fraction < 0 || options.val_fraction + options.test_fraction >= 1)
    throw std::invalid_argument("val and test fractions must be non-negative and leave room for training data");
  std::vector<PrepareSource> folders = options.sources;
  if (folders.empty()) folders.push_back({"", options.source_dir});
  if (folders.size() > 1 && !options.captions_file.empty())
    throw std::invalid_argument("a captions file option applies to one source only; with several sources put each "
                                "source's captions.tsv in its folder");
  PrepareSummary summary;
  std::vector<SourceClip> sources;
  std::set<std::string> names;
  for (size_t f = 0; f < folders.size(); ++f) {
    PrepareSource& folder = folders[f];
    if (folder.name.empty()) folder.name = parse_prepare_source(folder.dir).name;
    if (!names.insert(folder.name).second)
      throw std::invalid_argument("two sources are named '" + folder.name + "'; name them apart as NAME=DIR");
    const size_t skipped_before = summary.skipped.size();
    std::vector<SourceClip> found = discover_sources(folder.dir, options.captions_file, summary.skipped);
    SourceSummary source_summary;
    source_summary.name = folder.name;
    source_summary.dir = fs::absolute(folder.dir).string();
    source_summary.skipped_files = static_cast<int64_t>(summary.skipped.size() - skipped_before);
    source_summary.source_files = static_cast<int64_t>(found.size()) + source_summary.skipped_files;
    if (found.empty())
      throw std::runtime_error(folder.dir + ": no usable .bvh files with captions or labels found");
    source_summary.split_rule = std::any_of(found.begin(), found.end(), [](const SourceClip& c) { return !c.split.empty(); })
                                    ? "captions file"
                                    : "hashed recording name";
    for (auto& clip : found) {
      clip.source = f;
      sources.push_back(std::move(clip));
    }
    summary.sources.push_back(source_summary);
  }
  summary.source_files = static_cast<int64_t>(sources.size() + summary.skipped.size());
  const fs::path out(options.output_dir);
  prepare_output(out);

  std::mutex mutex;
  std::vector<ClipRecord> records;
  FeatureMoments moments;
  std::atomic<size_t> next{0}, done{0};
  std::atomic<bool> stop{false};

  auto work = [&]() {
    FeatureMoments local;
    for (size_t index; !stop && (index = next++) < sources.size(); ++done) {
      const SourceClip& source = sources[index];
      std::vector<ClipRecord> produced;
      std::vector<SkippedFile> problems;
      try {
        const BvhClip clip = load_motion(source);
        const SkeletonMapping mapping = map_skeleton(clip, options.skeleton_preset);
        BvhAxes axes = detect_axes(clip);
        if (mapping.z_up) axes.z_up = *mapping.z_up;
        const Joints joints = resample_joints(smpl_joints(clip, mapping, axes), 1.0 / clip.frame_time, kFps);
        const std::string split =
            !source.split.empty()
                ? source.split
                : split_for_recording(source.recording, options.seed, options.val_fraction, options.test_fraction);

        // Labelled clips get captions generated from the labels; a captions file gives them per time range.
        std::map<std::pair<double, double>, std::vector<std::string>> segments;
        if (source.captions.empty()) {
          segments[{0.0, 0.0}] = captions_for_labels(source.content, source.style,
                                                     fnv1a(source.recording, options.seed), options.captions_per_clip);
        }
        for (const auto& range : source.captions) segments[{range.start_s, range.end_s}].push_back(range.caption);

        std::string base = fs::path(source.recording).filename().string();
        int segment_index = 0;
        for (const auto& [range, captions] : segments) {
          int64_t begin = 0, end = joints.rows();
          if (range.second > 0) {
            begin = std::min<int64_t>(std::llround(range.first * kFps), joints.rows());
            end = std::min<int64_t>(std::llround(range.second * kFps) + 1, joints.rows());
          }
          const std::string segment_id = base + (segments.size() > 1 ? "_s" + std::to_string(segment_index++) : "");
          // A clip of F joint frames gives F-1 feature rows.
          if (end - begin < kMinFrames + 1) {
            problems.push_back({source.path.string(), "too short: " + std::to_string(end - begin) +
                                                          " frames at 20 fps (at least " +
                                                          std::to_string(kMinFrames + 1) + " needed)"});
            continue;
          }
          const auto windows = split_windows(end - begin, kMaxFrames + 1);
          for (size_t w = 0; w < windows.size(); ++w) {
            const auto [wb, we] = windows[w];
            const Joints window = joints.middleRows(begin + wb, we - wb);
            const std::string id = segment_id + (windows.size() > 1 ? "_w" + std::to_string(w) : "");
            std::vector<std::pair<std::string, Joints>> variants{{id, window}};
            if (options.mirror) variants.emplace_back("M" + id, mirror_joints(window));
            for (size_t v = 0; v < variants.size(); ++v) {
              const EncodedMotion motion = encode_motion(variants[v].second);
              std::vector<std::string> texts = captions;
              if (v == 1)
                for (auto& caption : texts) caption = mirror_caption(caption);
              write_motion(out, variants[v].first, motion, texts);
              if (split == "train") local.add(motion.features);
              // The mirrored copy of a right-hand wave is a left-hand wave: its label swaps sides as its captions do.
              const std::string content = v == 1 ? mirror_caption(source.content) : source.content;
              produced.push_back({variants[v].first, split, source.recording, content, source.style,
                                  begin + wb, begin + we - 1, motion.features.rows(), source.source,
                                  source.path.string()});
            }
          }
        }
      } catch (const std::exception& e) {
        problems.push_back({source.path.string(), e.what()});
      }
      std::lock_guard<std::mutex> lock(mutex);
      records.insert(records.end(), produced.begin(), produced.end());
      summary.skipped.insert(summary.skipped.end(), problems.begin(), problems.end());
      summary.sources[source.source].skipped_files += static_cast<int64_t>(problems.size());
    }
    std::lock_guard<std::mutex> lock(mutex);
    moments.merge(local);
  };

  std::vector<std::thread> workers;
  const int threads = std::max(1, options.threads);
  for (int t = 0; t < threads; ++t) workers.emplace_back(work);
  try {
    while (done < sources.size()) {
      report_progress(progress, static_cast<int64_t>(done), static_cast<int64_t>(sources.size()), "clips");
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
  } catch (...) {
    stop = true;
    for (auto& worker : workers) worker.join();
    throw;
  }
  for (auto& worker : workers) worker.join();
  report_progress(progress, static_cast<int64_t>(sources.size()), static_cast<int64_t>(sources.size()), "clips");

  if (moments.count == 0)
    throw std::runtime_error("no training clips were produced; see the skipped files:\n" + summary.to_text());

  // Mean and std over the training split, std averaged within groups as HumanML3D's cal_mean_variance does.
  Eigen::ArrayXd mean = moments.sum / static_cast<double>(moments.count);
  Eigen::ArrayXd var = (moments.sum_sq / static_cast<double>(moments.count) - mean.square()).max(0.0);
  Eigen::ArrayXd stdev = var.sqrt();
  for (auto [b, e] : FeatureLayout::std_groups()) {
    const double group = stdev.segment(b, e - b).mean();
    stdev.segment(b, e - b).setConstant(std::max(group, 1e-6));
  }
  write_npy((out / "Mean.npy").string(), NpyArray{{kFeatureDim}, std::vector<double>(mean.data(), mean.data() + kFeatureDim)});
  write_npy((out / "Std.npy").string(), NpyArray{{kFeatureDim}, std::vector<double>(stdev.data(), stdev.data() + kFeatureDim)});

  std::sort(records.begin(), records.end(), [](const ClipRecord& a, const ClipRecord& b) { return a.id < b.id; });
  // Ids are kept as each source names its clips; two clips of one id would overwrite each other's files.
  for (size_t i = 1; i < records.size(); ++i)
    if (records[i].id == records[i - 1].id) {
      const ClipRecord &a = records[i - 1], &b = records[i];
      throw std::runtime_error("clip id '" + a.id + "' comes from both " + a.file + " (" + folders[a.source].name +
                               ") and " + b.file + " (" + folders[b.source].name +
                               "); rename one of the files, or prepare the sources apart");
    }
  std::map<std::string, std::vector<std::string>> splits{{"train", {}}, {"val", {}}, {"test", {}}};
  // `source` is the recording (the motion file without extension, relative to its source folder); `dataset` is
  // the name of that folder's source.
  std::vector<std::string> label_lines{"id\tsource\tcontent\tstyle\tfirst_frame\tlast_frame\tdataset"};
  for (const auto& r : records) {
    splits[r.split].push_back(r.id);
    label_lines.push_back(r.id + "\t" + r.recording + "\t" + r.content + "\t" + r.style + "\t" +
                          std::to_string(r.first_frame) + "\t" + std::to_string(r.last_frame) + "\t" +
                          folders[r.source].name);
    summary.frames += r.rows;
    SourceSummary& per = summary.sources[r.source];
    ++per.clips;
    per.frames += r.rows;
    ++(r.split == "train" ? per.train_clips : r.split == "val" ? per.val_clips : per.test_clips);
  }
  for (auto& per : summary.sources) per.hours = static_cast<double>(per.frames) / kFps / 3600.0;
  for (const auto& [name, ids] : splits) write_lines(out / (name + ".txt"), ids);
  write_lines(out / "labels.tsv", label_lines);

  summary.clips = static_cast<int64_t>(records.size());
  summary.train_clips = static_cast<int64_t>(splits["train"].size());
  summary.val_clips = static_cast<int64_t>(splits["val"].size());
  summary.test_clips = static_cast<int64_t>(splits["test"].size());
  summary.hours = static_cast<double>(summary.frames) / kFps / 3600.0;
  summary.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  std::sort(summary.skipped.begin(), summary.skipped.end(),
            [](const SkippedFile& a, const SkippedFile& b) { return a.file < b.file; });

  nlohmann::json info{{"format", "moddm-dataset"},
                      {"format_version", 1},
                      {"source", folders.size() == 1 ? nlohmann::json(fs::absolute(folders[0].dir).string())
                                                     : nlohmann::json(nullptr)},
                      {"fps", kFps},
                      {"mirrored", options.mirror},
                      {"captions_per_clip", options.captions_per_clip},
                      {"seed", options.seed},
                      {"skeleton_preset", options.skeleton_preset},
                      {"source_files", summary.source_files},
                      {"clips", summary.clips},
                      {"train_clips", summary.train_clips},
                      {"val_clips", summary.val_clips},
                      {"test_clips", summary.test_clips},
                      {"frames", summary.frames},
                      {"hours", summary.hours},
                      {"skipped", nlohmann::json::array()}};
  for (const auto& skip : summary.skipped) info["skipped"].push_back({{"file", skip.file}, {"reason", skip.reason}});
  info["sources"] = nlohmann::json::array();
  for (const auto& per : summary.sources)
    info["sources"].push_back({{"name", per.name},
                               {"dir", per.dir},
                               {"split_rule", per.split_rule},
                               {"source_files", per.source_files},
                               {"skipped_files", per.skipped_files},
                               {"clips", per.clips},
                               {"train_clips", per.train_clips},
                               {"val_clips", per.val_clips},
                               {"test_clips", per.test_clips},
                               {"frames", per.frames},
                               {"hours", per.hours}});
  std::ofstream(out / "dataset.json") << info.dump(2) << '\n';
  return summary;
}

}  // namespace moddm
