// A few real Bandai-Namco clips for tests: read in place where the data set is extracted
// (~/.cache/bandai-namco-motion), else extracted from the archive beside the clone
// (MODDM_SHARED_DATA/bandai-namco-motion.tar.xz, as in CI) into a temporary directory.
#pragma once
#include <cstdlib>
#include <filesystem>
#include <string>
#include <vector>
#include <unistd.h>

namespace moddm::test {

// Clips near the start of the archive, so that extracting them reads little of it.
inline const std::vector<std::string>& bandai_members() {
  static const std::vector<std::string> members{
      "Bandai-Namco-Research-Motiondataset-1/data/dataset-1_bye_feminine_001.bvh",
      "Bandai-Namco-Research-Motiondataset-1/data/dataset-1_walk_normal_001.bvh",
      "Bandai-Namco-Research-Motiondataset-1/data/dataset-1_kick_normal_001.bvh",
      "Bandai-Namco-Research-Motiondataset-2/data/dataset-2_run_feminine_021.bvh"};
  return members;
}

// Paths of the clips above; empty when the data is in neither place (tests then skip).
inline const std::vector<std::string>& bandai_clips() {
  namespace fs = std::filesystem;
  struct Extracted {
    std::vector<std::string> paths;
    fs::path temp;
    ~Extracted() {
      std::error_code ignored;
      if (!temp.empty()) fs::remove_all(temp, ignored);
    }
  };
  static const Extracted clips = [] {
    Extracted e;
    const char* home = std::getenv("HOME");
    const fs::path cache = fs::path(home ? home : "/root") / ".cache" / "bandai-namco-motion";
    bool in_place = true;
    for (const std::string& m : bandai_members()) in_place = in_place && fs::exists(cache / m);
    if (in_place) {
      for (const std::string& m : bandai_members()) e.paths.push_back((cache / m).string());
      return e;
    }
    const fs::path archive = fs::path(MODDM_SHARED_DATA) / "bandai-namco-motion.tar.xz";
    if (!fs::exists(archive)) return e;
    e.temp = fs::temp_directory_path() / ("moddm-bandai-" + std::to_string(getpid()));
    fs::create_directories(e.temp);
    std::string command = "tar xJf '" + archive.string() + "' -C '" + e.temp.string() + "' --occurrence=1";
    for (const std::string& m : bandai_members()) command += " 'bandai-namco-motion/" + m + "'";
    if (std::system(command.c_str()) != 0) return e;
    for (const std::string& m : bandai_members()) {
      const fs::path p = e.temp / "bandai-namco-motion" / m;
      if (fs::exists(p)) e.paths.push_back(p.string());
    }
    return e;
  }();
  return clips.paths;
}

}  // namespace moddm::test

#define MODDM_REQUIRE_BANDAI()                                                                   \
  if (::moddm::test::bandai_clips().empty())                                                     \
  GTEST_SKIP() << "Bandai-Namco data not found: extract it to ~/.cache/bandai-namco-motion or " \
                  "place bandai-namco-motion.tar.xz in " MODDM_SHARED_DATA
