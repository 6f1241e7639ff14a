#include "dataset/source_tables.h"

#include <cmath>
#include <fstream>
#include <stdexcept>

#include "motion/text_util.h"

namespace fs = std::filesystem;

namespace moddm {
namespace {

// One CSV or TSV record; CSV fields may be double-quoted with "" escapes.
std::vector<std::string> split_record(const std::string& line, char sep) {
  std::vector<std::string> fields;
  std::string field;
  bool quoted = false;
  for (size_t i = 0; i < line.size(); ++i) {
    char c = line[i];
    if (quoted) {
      if (c == '"' && i + 1 < line.size() && line[i + 1] == '"') field += '"', ++i;
      else if (c == '"') quoted = false;
      else field += c;
    } else if (c == '"' && trim(field).empty()) {
      quoted = true;
      field.clear();
    } else if (c == sep) {
      fields.push_back(trim(field));
      field.clear();
    } else {
      field += c;
    }
  }
  fields.push_back(trim(field));
  return fields;
}

double parse_number(const std::string& text, const std::string& where, const char* what = "a time in seconds") {
  try {
    size_t used = 0;
    double v = std::stod(text, &used);
    if (used != text.size() || !std::isfinite(v) || v < 0) throw std::invalid_argument("");
    return v;
  } catch (const std::logic_error&) {
    throw std::runtime_error(where + ": '" + text + "' is not " + what);
  }
}

// A CSV or TSV table: rows of fields, with the column of each header name when the first row is a
// header (its first field "file" or "filename"). Blank lines and '#' comments are left out.
struct Table {
  std::map<std::string, size_t> columns;
  std::vector<std::pair<std::string, std::vector<std::string>>> rows;  // "file:line", fields
  // The field of a named column; empty when the table has no such column or the row is short.
  std::string field(const std::vector<std::string>& row, const std::string& column) const {
    const auto it = columns.find(column);
    return it == columns.end() || it->second >= row.size() ? std::string() : row[it->second];
  }
};

Table read_table(const fs::path& file, const char* what) {
  std::ifstream in(file);
  if (!in) throw std::runtime_error(file.string() + ": cannot open the " + what);
  const char sep = file.extension() == ".tsv" ? '\t' : ',';
  Table table;
  std::string line;
  for (int number = 1; std::getline(in, line); ++number) {
    if (trim(line).empty() || trim(line)[0] == '#') continue;
    auto fields = split_record(line, sep);
    if (number == 1 && (fields[0] == "file" || fields[0] == "filename")) {
      for (size_t c = 0; c < fields.size(); ++c) table.columns[c == 0 ? "file" : fields[c]] = c;
      continue;
    }
    table.rows.emplace_back(file.string() + ":" + std::to_string(number), std::move(fields));
  }
  return table;
}

}  // namespace

// Captions per motion file: columns file, caption[, start_s, end_s] by position, or by header name
// with an optional split column (train, val or test) that the clips of the file then keep.
std::map<std::string, SourceClip> read_captions_file(const fs::path& file, const fs::path& source) {
  const Table table = read_table(file, "captions file");
  const bool named = table.columns.count("caption") > 0;
  std::map<std::string, SourceClip> clips;
  for (const auto& row : table.rows) {
    // Plain references, not a structured binding: C++17 lets no lambda capture a binding (clang refuses).
    const std::string& where = row.first;
    const std::vector<std::string>& fields = row.second;
    if (!named && fields.size() != 2 && fields.size() != 4)
      throw std::runtime_error(where + ": expected 2 or 4 columns (file, caption[, start_s, end_s]), found " +
                               std::to_string(fields.size()));
    auto column = [&](const char* name, size_t position) {
      return named ? table.field(fields, name) : position < fields.size() ? fields[position] : std::string();
    };
    if (fields[0].empty()) throw std::runtime_error(where + ": empty file name");
    CaptionRange range{column("caption", 1)};
    if (range.caption.empty()) throw std::runtime_error(where + ": empty caption");
    const std::string start = column("start_s", 2), end = column("end_s", 3);
    if (!start.empty() || !end.empty()) {
      range.start_s = parse_number(start, where);
      range.end_s = parse_number(end, where);
      if (range.end_s <= range.start_s)
        throw std::runtime_error(where + ": end time must be after start time");
    }
    const std::string split = table.field(fields, "split");
    if (!split.empty() && split != "train" && split != "val" && split != "test")
      throw std::runtime_error(where + ": split '" + split + "' must be train, val or test");
    fs::path path = source / fields[0];
    if (path.extension().empty()) path += ".bvh";
    auto& clip = clips[path.string()];
    clip.path = path;
    clip.recording = fs::relative(path, source).replace_extension().generic_string();
    clip.captions.push_back(range);
    // A recording stays in one split: the held-out one when its captions name several, so that
    // validation and test never share a recording with training.
    if (split == "test" || (split == "val" && clip.split != "test") || (split == "train" && clip.split.empty()))
      clip.split = split;
  }
  return clips;
}

// files.tsv of the CMU layout: per motion file its format, ASF skeleton and frame rate.
std::map<std::string, FileInfo> read_files_table(const fs::path& file, const fs::path& source) {
  const Table table = read_table(file, "files table");
  for (const char* column : {"format", "file_fps"})
    if (!table.columns.count(column))
      throw std::runtime_error(file.string() + ": no '" + column + "' column; files.tsv needs a header with file, " +
                               "format, skeleton, file_fps and first_frame");
  std::map<std::string, FileInfo> files;
  for (const auto& [where, fields] : table.rows) {
    FileInfo info;
    info.format = table.field(fields, "format");
    if (info.format != "bvh" && info.format != "amc")
      throw std::runtime_error(where + ": format '" + info.format + "' must be bvh or amc");
    if (!table.field(fields, "skeleton").empty()) info.skeleton = source / table.field(fields, "skeleton");
    if (info.format == "amc" && info.skeleton.empty())
      throw std::runtime_error(where + ": an AMC file needs its ASF file in the skeleton column");
    info.file_fps = parse_number(table.field(fields, "file_fps"), where, "a frame rate");
    if (!(info.file_fps > 0)) throw std::runtime_error(where + ": file_fps must be positive");
    const std::string first = table.field(fields, "first_frame");
    const double first_frame = first.empty() ? 0 : parse_number(first, where, "a frame number");
    // Casting a fraction would drop it silently, and a value past int64's range is undefined behaviour.
    if (first_frame != std::floor(first_frame) || first_frame >= 9.2e18)
      throw std::runtime_error(where + ": first_frame '" + first + "' is not a whole frame number");
    info.first_frame = static_cast<int64_t>(first_frame);
    files[(source / fields[0]).string()] = info;
  }
  return files;
}

}  // namespace moddm
