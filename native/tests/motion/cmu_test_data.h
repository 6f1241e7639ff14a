// The CMU motion capture set with HumanML3D captions (cmu-humanml3d), found as shared_test_data.h
// finds a data set: its folder holds files.tsv, captions.tsv and motion/.
#pragma once
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include "shared_test_data.h"

namespace moddm::test {

// The set's folder; empty when the data is in neither place (tests then skip).
inline std::filesystem::path cmu_folder() {
  const auto& paths = shared_data("cmu-humanml3d", {"files.tsv", "captions.tsv", "motion"});
  return paths.size() == 3 ? std::filesystem::path(paths[0]).parent_path() : std::filesystem::path();
}

// Rows of a TSV file with a header line as column name -> value (CRLF line ends tolerated).
inline std::vector<std::map<std::string, std::string>> read_tsv(const std::filesystem::path& path) {
  std::ifstream in(path);
  std::vector<std::string> header;
  std::vector<std::map<std::string, std::string>> rows;
  for (std::string line; std::getline(in, line);) {
    if (!line.empty() && line.back() == '\r') line.pop_back();
    std::vector<std::string> fields;
    std::istringstream s(line);
    for (std::string field; std::getline(s, field, '\t');) fields.push_back(field);
    if (header.empty()) {
      header = fields;
      continue;
    }
    auto& row = rows.emplace_back();
    for (size_t i = 0; i < header.size(); ++i) row[header[i]] = i < fields.size() ? fields[i] : "";
  }
  return rows;
}

// Rows of one of the CMU set's TSV files.
inline std::vector<std::map<std::string, std::string>> cmu_table(const std::string& file) {
  return read_tsv(cmu_folder() / file);
}

}  // namespace moddm::test

#define MODDM_REQUIRE_CMU()                                                                \
  if (::moddm::test::cmu_folder().empty())                                                 \
  GTEST_SKIP() << "CMU data not found: extract it to ~/.cache/cmu-humanml3d or place "     \
                  "cmu-humanml3d.tar.xz in " MODDM_SHARED_DATA
