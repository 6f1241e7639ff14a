// The text files of a prepared data set (`moddm prepare`, HumanML3D layout): DIR/<split>.txt, DIR/texts/<id>.txt
// and DIR/labels.tsv. Outside input: every reader throws naming the file (and line) on malformed text.
#pragma once
#include <map>
#include <string>
#include <unordered_map>
#include <vector>

namespace moddm {

// One caption line `text#word/POS ...#start#end`; start == end == 0 means the whole clip, else seconds.
struct Caption {
  std::string text;
  std::string tagged_tokens;  // "word/POS word/POS ..."
  double start_s = 0.0;
  double end_s = 0.0;
  bool whole_clip() const { return start_s == 0.0 && end_s == 0.0; }
};

// Reads DIR/<split>.txt: non-empty lines, trimmed.
std::vector<std::string> read_split_ids(const std::string& dir, const std::string& split);
// Parses a texts/<id>.txt file; throws naming the file and line on malformed input.
std::vector<Caption> read_captions(const std::string& path);
// DIR/labels.tsv's `dataset` column: clip id -> source name; empty when there is no such file or column.
std::map<std::string, std::string> read_clip_sources(const std::string& dir);

// labels.tsv: id -> (content, style). Mirrored ids (M prefix) fall back to their source's labels.
struct ClipLabels {
  std::string action, style;
};
std::unordered_map<std::string, ClipLabels> read_clip_labels(const std::string& dataset_dir);
// The labels of a clip id, or of its source for a mirrored "M<id>"; nullptr when neither has a row.
const ClipLabels* find_clip_labels(const std::unordered_map<std::string, ClipLabels>& labels, const std::string& id);

}  // namespace moddm
