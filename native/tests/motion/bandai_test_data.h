// A few real Bandai-Namco clips for tests, found as shared_test_data.h finds a data set.
#pragma once
#include <filesystem>
#include <string>
#include <vector>

#include "shared_test_data.h"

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
inline const std::vector<std::string>& bandai_clips() { return shared_data("bandai-namco-motion", bandai_members()); }

inline const std::string kBandaiSet1 = "Bandai-Namco-Research-Motiondataset-1";

// A Bandai-Namco-layout folder under `root` (cfg/ label files, data/<clip>.bvh + .json) holding the given
// dataset-1 clips, for `moddm prepare`; empty when the data is in neither place.
inline std::filesystem::path bandai_labelled_subset(const std::filesystem::path& root,
                                                     const std::vector<std::string>& clips) {
  namespace fs = std::filesystem;
  std::vector<std::string> members{kBandaiSet1 + "/cfg/content_label.txt", kBandaiSet1 + "/cfg/style_label.txt"};
  for (const auto& clip : clips)
    for (const char* ext : {".bvh", ".json"}) members.push_back(kBandaiSet1 + "/data/" + clip + ext);
  const std::vector<std::string>& found = shared_data("bandai-namco-motion", members);
  if (found.size() != members.size()) return {};
  for (size_t i = 0; i < members.size(); ++i) {
    fs::create_directories((root / members[i]).parent_path());
    fs::copy_file(found[i], root / members[i], fs::copy_options::overwrite_existing);
  }
  return root / kBandaiSet1;
}

}  // namespace moddm::test

#define MODDM_BANDAI_MISSING                                                                \
  "Bandai-Namco data not found: extract it to ~/.cache/bandai-namco-motion or place "      \
  "bandai-namco-motion.tar.xz in " MODDM_SHARED_DATA

#define MODDM_REQUIRE_BANDAI()                                                                   \
  if (::moddm::test::bandai_clips().empty())                                                     \
  GTEST_SKIP() << MODDM_BANDAI_MISSING
