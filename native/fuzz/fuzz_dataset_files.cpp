// libFuzzer target: the text files of a prepared data set. The input is written as a caption file
// (texts/<id>.txt), as labels.tsv and as a split file, and every reader of each must return or throw
// std::runtime_error.
#include <stdexcept>

#include "fuzz_util.h"
#include "dataset/dataset_files.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const auto dir = moddm::fuzz::scratch_dir();
  const char* text = reinterpret_cast<const char*>(data);
  const std::string captions = moddm::fuzz::write_file(dir / "texts" / "000001.txt", text, size);
  moddm::fuzz::write_file(dir / "labels.tsv", text, size);
  moddm::fuzz::write_file(dir / "train.txt", text, size);
  try {
    for (const auto& c : moddm::read_captions(captions))
      if (c.text.empty() || !(c.whole_clip() || c.end_s > c.start_s)) __builtin_trap();
  } catch (const std::runtime_error&) {
  }
  try {
    const auto labels = moddm::read_clip_labels(dir.string());
    for (const auto& [id, l] : labels) moddm::find_clip_labels(labels, "M" + id);
  } catch (const std::runtime_error&) {
  }
  try {
    moddm::read_clip_sources(dir.string());
  } catch (const std::runtime_error&) {
  }
  try {
    moddm::read_split_ids(dir.string(), "train");
  } catch (const std::runtime_error&) {
  }
  return 0;
}
