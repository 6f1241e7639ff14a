#include "motion/token_file.h"

#include <fstream>
#include <nlohmann/json.hpp>
#include <stdexcept>

namespace moddm {

std::vector<int64_t> read_token_file(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error("cannot read " + path);
  std::vector<int64_t> tokens;
  if (path.size() >= 5 && path.compare(path.size() - 5, 5, ".json") == 0) {
    nlohmann::json j;
    try {
      in >> j;
    } catch (const nlohmann::json::exception& e) {
      throw std::runtime_error(path + " is not valid JSON: " + e.what());
    }
    const nlohmann::json& list = j.is_object() ? j.value("tokens", nlohmann::json()) : j;
    if (!list.is_array()) throw std::runtime_error(path + ": expected {\"tokens\": [...]} or a JSON array");
    for (const auto& t : list) {
      if (!t.is_number_integer()) throw std::runtime_error(path + ": tokens must be integers");
      tokens.push_back(t.get<int64_t>());
    }
  } else {
    std::string word;
    while (in >> word) {
      try {
        size_t used = 0;
        tokens.push_back(std::stoll(word, &used));
        if (used != word.size()) throw std::invalid_argument("");
      } catch (const std::logic_error&) {
        throw std::runtime_error(path + ": '" + word + "' is not a token index (whole numbers separated by spaces)");
      }
    }
  }
  if (tokens.empty()) throw std::runtime_error(path + " holds no tokens");
  return tokens;
}

}  // namespace moddm
