// Location and parsing of the text layer's data files (native/data/phrases/*.tsv).
#pragma once
#include <string>
#include <vector>

namespace moddm {

// $MODDM_PHRASES_DIR when set (an installed add-on ships the tables), else the source tree's native/data/phrases.
std::string phrase_directory();

// Rows of a tab-separated file under phrase_directory(); '#' lines and blank lines are skipped. Throws
// std::runtime_error naming the file when it is missing or a row has fewer than `min_columns` columns.
std::vector<std::vector<std::string>> read_phrase_table(const std::string& file_name, size_t min_columns);

}  // namespace moddm
