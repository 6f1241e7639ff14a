// Scratch files and error messages for the tests of readers of outside input (motion, dataset, text and models tests).
#pragma once
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <functional>
#include <stdexcept>
#include <string>

namespace moddm::testing {

// `name` (which may hold folders) under a folder of this process, its folders made.
inline std::filesystem::path scratch(const std::string& name) {
  const std::filesystem::path path =
      std::filesystem::temp_directory_path() / ("moddm-input-files-" + std::to_string(::getpid())) / name;
  std::filesystem::create_directories(path.parent_path());
  return path;
}

inline std::string write(const std::filesystem::path& path, const std::string& text) {
  std::ofstream(path, std::ios::binary) << text;
  return path.string();
}

// The message of the exception (std::runtime_error, std::invalid_argument, ...) that f throws; empty when it throws
// none.
inline std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const std::exception& e) {
    return e.what();
  }
  return "";
}

}  // namespace moddm::testing
