// libFuzzer target: the tables of a source folder that `moddm prepare` reads (the CMU layout). The input is
// written as captions.tsv, captions.csv and files.tsv; each reader must return rows that keep its rules or throw
// std::runtime_error.
#include <cmath>
#include <stdexcept>

#include "fuzz_util.h"
#include "dataset/source_tables.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const auto source = moddm::fuzz::scratch_dir() / "source";
  const char* text = reinterpret_cast<const char*>(data);
  for (const char* name : {"captions.tsv", "captions.csv"}) {
    const std::string file = moddm::fuzz::write_file(source / name, text, size);
    try {
      for (const auto& [path, clip] : moddm::read_captions_file(file, source)) {
        if (clip.captions.empty() || path != clip.path.string()) __builtin_trap();
        if (!clip.split.empty() && clip.split != "train" && clip.split != "val" && clip.split != "test") __builtin_trap();
        for (const auto& c : clip.captions)
          if (c.caption.empty() || !((c.start_s == 0 && c.end_s == 0) || c.end_s > c.start_s)) __builtin_trap();
      }
    } catch (const std::runtime_error&) {
    }
  }
  const std::string files = moddm::fuzz::write_file(source / "files.tsv", text, size);
  try {
    for (const auto& [path, info] : moddm::read_files_table(files, source)) {
      if (info.format != "bvh" && info.format != "amc") __builtin_trap();
      if (!(std::isfinite(info.file_fps) && info.file_fps > 0) || info.first_frame < 0) __builtin_trap();
      if (info.format == "amc" && info.skeleton.empty()) __builtin_trap();
    }
  } catch (const std::runtime_error&) {
  }
  return 0;
}
