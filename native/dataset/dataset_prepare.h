// `moddm prepare`: turns a folder of BVH motion capture plus labels into a dataset in HumanML3D's layout:
//   new_joints/<id>.npy (frames x 22 x 3), new_joint_vecs/<id>.npy (frames x 263), texts/<id>.txt
//   (`caption#word/POS ...#start#end` lines), Mean.npy, Std.npy, train.txt, val.txt, test.txt,
//   plus labels.tsv (id, source, content, style, first and last source frame, dataset) and dataset.json (summary).
// Several source folders merge into one prepared set: each clip keeps its id as its source names it (a clash
// between sources is an error), labels.tsv's `dataset` column names its source, each source keeps its own split
// rule (a split column in its captions file, else the hashed split of its recordings), Mean/Std cover the merged
// training split, and dataset.json summarises every source.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include "motion/progress.h"
#include "motion/skeleton.h"

namespace moddm {

// One source folder of a prepared set and the name its clips carry in labels.tsv's `dataset` column.
struct PrepareSource {
  std::string name;  // letters, digits, '-', '_' and '.'; empty: the folder's name
  std::string dir;
};

// "NAME=DIR" names a source; anything else is a folder named after itself.
PrepareSource parse_prepare_source(const std::string& text);

struct PrepareOptions {
  std::string source_dir;  // one source; used when `sources` is empty
  std::vector<PrepareSource> sources;
  std::string output_dir;
  // CSV/TSV with columns file, caption[, start_s, end_s]; found as SRC/captions.{csv,tsv} when empty.
  // Only with one source.
  std::string captions_file;
  std::string skeleton_preset = "auto";  // a preset name from native/data/presets, or "auto"
  bool mirror = true;                    // add HumanML3D's M-prefixed left-right mirrored copies
  int captions_per_clip = 3;             // captions generated from labels (Bandai-Namco layout)
  double val_fraction = 0.05;
  double test_fraction = 0.15;
  uint64_t seed = 0;
  int threads = 2;
};

struct SkippedFile {
  std::string file;
  std::string reason;
};

// What one source contributed.
struct SourceSummary {
  std::string name, dir;
  int64_t source_files = 0;
  int64_t skipped_files = 0;  // skipped entries: whole files, or caption spans too short for a clip
  int64_t clips = 0, frames = 0;
  double hours = 0.0;
  int64_t train_clips = 0, val_clips = 0, test_clips = 0;
  std::string split_rule;  // "captions file" or "hashed recording name"
};

struct PrepareSummary {
  std::vector<SourceSummary> sources;
  int64_t source_files = 0;
  int64_t clips = 0;  // written clips, mirrored copies included
  int64_t frames = 0;  // feature rows written, mirrored copies included
  double hours = 0.0;
  int64_t train_clips = 0, val_clips = 0, test_clips = 0;
  std::vector<SkippedFile> skipped;
  double seconds = 0.0;
  std::string to_text() const;
};

PrepareSummary prepare_dataset(const PrepareOptions& options, const ProgressFn& progress = {});

// Frame ranges [begin, end) of at most `max_frames` frames each, of near-equal length, covering the clip.
std::vector<std::pair<int64_t, int64_t>> split_windows(int64_t frames, int64_t max_frames);

// Which split a recording goes to, from a stable hash of its name and the seed: "train", "val" or "test".
std::string split_for_recording(const std::string& recording, uint64_t seed, double val_fraction,
                                double test_fraction);

}  // namespace moddm
