#include "motion/token_file.h"

#include <fstream>
#include <sstream>
#include <nlohmann/json.hpp>
#include <stdexcept>

namespace moddm {

namespace {

// `where` names the file (and line) in the error.
std::vector<int64_t> read_whole_numbers(std::istream& in, const std::string& where) {
  std::vector<int64_t> tokens;
  std::string word;
  while (in >> word) {
    try {
      size_t used = 0;
      tokens.push_back(std::stoll(word, &used));
      if (used != word.size()) throw std::invalid_argument("");
    } catch (const std::logic_error&) {
      throw std::runtime_error(where + ": '" + word + "' is not a token index (whole numbers separated by spaces)");
    }
  }
  return tokens;
}

}  // namespace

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
    tokens = read_whole_numbers(in, path);
  }
  if (tokens.empty()) throw std::runtime_error(path + " holds no tokens");
  return tokens;
}

std::vector<std::vector<int64_t>> read_token_sequences(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error("cannot read " + path);
  std::vector<std::vector<int64_t>> sequences;
  int64_t number = 0;
  for (std::string line; std::getline(in, line);) {
    ++number;
    std::istringstream words(line);
    std::vector<int64_t> tokens = read_whole_numbers(words, path + " line " + std::to_string(number));
    if (!tokens.empty()) sequences.push_back(std::move(tokens));
  }
  if (sequences.empty()) throw std::runtime_error(path + " holds no token sequence (one per line)");
  return sequences;
}

}  // namespace moddm
