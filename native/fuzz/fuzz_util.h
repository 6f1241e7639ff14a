// Shared by the libFuzzer targets whose parsers read files: a private scratch folder per process, and model
// directories written from one input.
#pragma once
#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <string>

namespace moddm::fuzz {

inline const std::filesystem::path& scratch_dir() {
  static const std::filesystem::path dir = [] {
    auto d = std::filesystem::temp_directory_path() / ("moddm-fuzz-" + std::to_string(::getpid()));
    std::filesystem::create_directories(d);
    return d;
  }();
  return dir;
}

inline std::string write_file(const std::filesystem::path& path, const char* data, size_t size) {
  std::filesystem::create_directories(path.parent_path());
  std::ofstream(path, std::ios::binary | std::ios::trunc).write(data, static_cast<std::streamsize>(size));
  return path.string();
}

// Writes one input into dir as a model's two files: the manifest, a line "#WEIGHTS", then the bytes of the weight
// archive (left out when the input has no such line).
inline void write_model_files(const std::filesystem::path& dir, const uint8_t* data, size_t size,
                              const char* manifest_name, const char* weights_name) {
  const std::string input(reinterpret_cast<const char*>(data), size);
  const std::string marker = "\n#WEIGHTS\n";
  const size_t at = input.find(marker);
  const std::string manifest = input.substr(0, at);
  write_file(dir / manifest_name, manifest.data(), manifest.size());
  if (at != std::string::npos)
    write_file(dir / weights_name, input.data() + at + marker.size(), size - at - marker.size());
}

// A fresh model directory holding one input's two files.
inline std::filesystem::path write_model_dir(const uint8_t* data, size_t size, const char* manifest_name,
                                             const char* weights_name) {
  const auto dir = scratch_dir() / "model";
  std::filesystem::remove_all(dir);
  write_model_files(dir, data, size, manifest_name, weights_name);
  return dir;
}

}  // namespace moddm::fuzz
