#include "text/phrase_files.h"

#include <cstdlib>
#include <fstream>
#include <stdexcept>

namespace moddm {

std::string phrase_directory() {
  const char* env = std::getenv("MODDM_PHRASES_DIR");
  return (env && *env) ? env : std::string(MODDM_DATA_DIR) + "/phrases";
}

std::vector<std::vector<std::string>> read_phrase_table(const std::string& file_name, size_t min_columns) {
  const std::string path = phrase_directory() + "/" + file_name;
  std::ifstream in(path);
  if (!in)
    throw std::runtime_error("phrase table " + path +
                             " not found: set MODDM_PHRASES_DIR to the directory holding the text tables");
  std::vector<std::vector<std::string>> rows;
  std::string line;
  int line_number = 0;
  while (std::getline(in, line)) {
    ++line_number;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.empty() || line[0] == '#') continue;
    std::vector<std::string> columns;
    size_t start = 0;
    while (true) {
      const size_t tab = line.find('\t', start);
      columns.push_back(line.substr(start, tab == std::string::npos ? std::string::npos : tab - start));
      if (tab == std::string::npos) break;
      start = tab + 1;
    }
    if (columns.size() < min_columns)
      throw std::runtime_error(path + ":" + std::to_string(line_number) + ": expected " +
                               std::to_string(min_columns) + " tab-separated columns, found " +
                               std::to_string(columns.size()));
    rows.push_back(std::move(columns));
  }
  return rows;
}

}  // namespace moddm
