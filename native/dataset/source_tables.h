// The tables of a source folder that `moddm prepare` reads (the CMU layout): captions.tsv or captions.csv (captions
// per motion file, with time spans and splits) and files.tsv (per motion file its format, skeleton and timeline).
// Kept apart from dataset_prepare.cpp so that the fuzz target can drive them without the rest of preparation.
#pragma once
#include <cstdint>
#include <filesystem>
#include <map>
#include <string>
#include <vector>

namespace moddm {

struct CaptionRange {
  std::string caption;
  double start_s = 0.0, end_s = 0.0;  // 0, 0: the whole clip
};

// A motion file's row of files.tsv (the CMU layout): its format and true timeline.
struct FileInfo {
  std::string format = "bvh";      // bvh or amc
  std::filesystem::path skeleton;  // the ASF of an AMC file
  double file_fps = 0.0;           // rate of the file's frames; 0: the BVH Frame Time
  int64_t first_frame = 0;         // capture frame of the file's first frame
};

// A motion file of a source folder with what its captions file, files.tsv or labels say of it.
struct SourceClip {
  std::filesystem::path path;
  std::string recording;  // path relative to the source folder, without extension
  std::vector<CaptionRange> captions;
  std::string content, style;  // labels (Bandai-Namco layout)
  std::string split;           // given by the captions file; empty: chosen by split_for_recording
  FileInfo info;
  size_t source = 0;           // index of its source folder
};

// Captions per motion file, keyed by the file's path under `source` (".bvh" added when it has no extension).
// Throws std::runtime_error naming the file and line of a malformed row.
std::map<std::string, SourceClip> read_captions_file(const std::filesystem::path& file,
                                                     const std::filesystem::path& source);

// files.tsv, keyed like read_captions_file. Throws std::runtime_error naming the file and line of a malformed row.
std::map<std::string, FileInfo> read_files_table(const std::filesystem::path& file, const std::filesystem::path& source);

}  // namespace moddm
