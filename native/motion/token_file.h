// Token files as `moddm tokens encode` writes them and `tokens decode` reads them: whole numbers separated by
// blanks, or JSON ({"tokens": [...]} or a bare array) when the name ends in .json.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

namespace moddm {

// Throws std::runtime_error naming the file and what is wrong; an empty list is an error.
std::vector<int64_t> read_token_file(const std::string& path);
// Many token sequences, one per line of whole numbers (scripts/sample_tokens.py writes them); blank lines are
// skipped. Throws std::runtime_error naming the file and line; a file of no sequence is an error.
std::vector<std::vector<int64_t>> read_token_sequences(const std::string& path);

}  // namespace moddm
