// Real data sets for tests: read in place where a set is extracted (~/.cache/<set>), else extracted
// from the archive beside the clone (MODDM_SHARED_DATA/<set>.tar.xz, as in CI, read-only) into a
// temporary directory that is removed at exit.
#pragma once
#include <cstdlib>
#include <filesystem>
#include <map>
#include <string>
#include <vector>
#include <unistd.h>

namespace moddm::test {

// Paths of `members` (files or folders, relative to the set's top folder); empty when the set is in
// neither place (tests then skip).
inline const std::vector<std::string>& shared_data(const std::string& set, const std::vector<std::string>& members) {
  namespace fs = std::filesystem;
  struct Extracted {
    std::vector<std::string> paths;
    fs::path temp;
    ~Extracted() {
      std::error_code ignored;
      if (!temp.empty()) fs::remove_all(temp, ignored);
    }
  };
  static std::map<std::vector<std::string>, Extracted> cache;
  std::vector<std::string> key{set};
  key.insert(key.end(), members.begin(), members.end());
  if (const auto it = cache.find(key); it != cache.end()) return it->second.paths;
  Extracted& e = cache[key];
  const char* home = std::getenv("HOME");
  const fs::path in_place = fs::path(home ? home : "/root") / ".cache" / set;
  bool found = true;
  for (const std::string& m : members) found = found && fs::exists(in_place / m);
  if (found) {
    for (const std::string& m : members) e.paths.push_back((in_place / m).string());
    return e.paths;
  }
  const fs::path archive = fs::path(MODDM_SHARED_DATA) / (set + ".tar.xz");
  if (!fs::exists(archive)) return e.paths;
  e.temp = fs::temp_directory_path() / ("moddm-" + set + "-" + std::to_string(getpid()) + "-" +
                                        std::to_string(cache.size()));
  fs::create_directories(e.temp);
  // --occurrence=1 stops reading once every member is found, so members near the start read little.
  std::string command = "tar xJf '" + archive.string() + "' -C '" + e.temp.string() + "' --occurrence=1";
  for (const std::string& m : members) command += " '" + set + "/" + m + "'";
  if (std::system(command.c_str()) != 0) return e.paths;
  for (const std::string& m : members) {
    const fs::path p = e.temp / set / m;
    if (fs::exists(p)) e.paths.push_back(p.string());
  }
  return e.paths;
}

}  // namespace moddm::test
