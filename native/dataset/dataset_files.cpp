#include "dataset/dataset_files.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>

#include "motion/text_util.h"

namespace fs = std::filesystem;

namespace moddm {
namespace {

double parse_seconds(const std::string& text, const std::string& path, int line) {
  std::string t = trim(text);
  if (t == "nan" || t == "NaN") return 0.0;  // a few HumanML3D caption files write nan for "whole clip"
  try {
    size_t used = 0;
    double v = std::stod(t, &used);
    if (used != t.size() || !std::isfinite(v) || v < 0) throw std::invalid_argument("");
    return v;
  } catch (const std::logic_error&) {
    throw std::runtime_error(path + ":" + std::to_string(line) + ": start/end time '" + t +
                             "' is not a non-negative number of seconds; expected `caption#tokens#start#end`");
  }
}

}  // namespace

std::vector<std::string> read_split_ids(const std::string& dir, const std::string& split) {
  std::string path = (fs::path(dir) / (split + ".txt")).string();
  std::ifstream in(path);
  if (!in) throw std::runtime_error("missing split file " + path + "; expected one clip id per line");
  std::vector<std::string> ids;
  std::string line;
  while (std::getline(in, line)) {
    line = trim(line);
    if (!line.empty()) ids.push_back(line);
  }
  if (ids.empty()) throw std::runtime_error("split file " + path + " lists no clips");
  return ids;
}

std::vector<Caption> read_captions(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error("missing caption file " + path);
  std::vector<Caption> captions;
  std::string line;
  int number = 0;
  while (std::getline(in, line)) {
    ++number;
    if (trim(line).empty()) continue;
    std::vector<std::string> parts;
    std::stringstream ss(line);
    std::string part;
    while (std::getline(ss, part, '#')) parts.push_back(part);
    if (parts.size() != 4)
      throw std::runtime_error(path + ":" + std::to_string(number) + ": expected 4 '#'-separated fields "
                               "(caption#tokens#start#end), got " + std::to_string(parts.size()));
    Caption c;
    c.text = trim(parts[0]);
    c.tagged_tokens = trim(parts[1]);
    c.start_s = parse_seconds(parts[2], path, number);
    c.end_s = parse_seconds(parts[3], path, number);
    if (c.text.empty()) throw std::runtime_error(path + ":" + std::to_string(number) + ": empty caption");
    if (!c.whole_clip() && c.end_s <= c.start_s)
      throw std::runtime_error(path + ":" + std::to_string(number) + ": end time must be after start time");
    captions.push_back(std::move(c));
  }
  if (captions.empty()) throw std::runtime_error(path + ": no captions");
  return captions;
}

std::map<std::string, std::string> read_clip_sources(const std::string& dir) {
  std::map<std::string, std::string> sources;
  const std::string path = (fs::path(dir) / "labels.tsv").string();
  std::ifstream in(path);
  std::string line;
  if (!in || !std::getline(in, line)) return sources;
  const auto fields = [](const std::string& text) {
    std::vector<std::string> out;
    std::stringstream ss(text);
    for (std::string field; std::getline(ss, field, '\t');) out.push_back(trim(field));
    if (!text.empty() && text.back() == '\t') out.emplace_back();
    return out;
  };
  const std::vector<std::string> header = fields(line);
  const auto id_it = std::find(header.begin(), header.end(), "id");
  const auto dataset_it = std::find(header.begin(), header.end(), "dataset");
  if (id_it == header.end() || dataset_it == header.end()) return sources;
  const size_t id_col = id_it - header.begin(), dataset_col = dataset_it - header.begin();
  for (int number = 2; std::getline(in, line); ++number) {
    if (trim(line).empty()) continue;
    const std::vector<std::string> row = fields(line);
    if (row.size() <= std::max(id_col, dataset_col))
      throw std::runtime_error(path + ":" + std::to_string(number) + ": expected " + std::to_string(header.size()) +
                               " tab-separated columns, found " + std::to_string(row.size()));
    sources[row[id_col]] = row[dataset_col];
  }
  return sources;
}

std::unordered_map<std::string, ClipLabels> read_clip_labels(const std::string& dataset_dir) {
  std::string path = (fs::path(dataset_dir) / "labels.tsv").string();
  std::ifstream in(path);
  if (!in)
    throw std::runtime_error("missing " + path + "; the evaluator's classifier needs the dataset's action and "
                             "style labels (written by `moddm prepare`)");
  std::string line;
  if (!std::getline(in, line)) throw std::runtime_error(path + " is empty");
  std::vector<std::string> header;
  {
    std::stringstream ss(line);
    std::string col;
    while (std::getline(ss, col, '\t')) header.push_back(trim(col));
  }
  auto column = [&](const std::string& name) {
    auto it = std::find(header.begin(), header.end(), name);
    if (it == header.end()) throw std::runtime_error(path + ": header lacks the column '" + name + "'");
    return static_cast<size_t>(it - header.begin());
  };
  size_t id_col = column("id"), content_col = column("content"), style_col = column("style");
  std::unordered_map<std::string, ClipLabels> labels;
  int line_no = 1;
  while (std::getline(in, line)) {
    ++line_no;
    if (trim(line).empty()) continue;
    std::vector<std::string> cells;
    std::stringstream ss(line);
    std::string cell;
    while (std::getline(ss, cell, '\t')) cells.push_back(trim(cell));
    if (cells.size() <= std::max({id_col, content_col, style_col}))
      throw std::runtime_error(path + ":" + std::to_string(line_no) + ": expected " + std::to_string(header.size()) +
                               " tab-separated columns, got " + std::to_string(cells.size()));
    labels[cells[id_col]] = {cells[content_col], cells[style_col]};
  }
  return labels;
}

const ClipLabels* find_clip_labels(const std::unordered_map<std::string, ClipLabels>& labels, const std::string& id) {
  auto it = labels.find(id);
  if (it == labels.end() && !id.empty() && id[0] == 'M') it = labels.find(id.substr(1));
  return it == labels.end() ? nullptr : &it->second;
}

}  // namespace moddm
