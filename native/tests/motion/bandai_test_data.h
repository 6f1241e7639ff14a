// A few real Bandai-Namco clips for tests, found as shared_test_data.h finds a data set.
#pragma once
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

}  // namespace moddm::test

#define MODDM_REQUIRE_BANDAI()                                                                   \
  if (::moddm::test::bandai_clips().empty())                                                     \
  GTEST_SKIP() << "Bandai-Namco data not found: extract it to ~/.cache/bandai-namco-motion or " \
                  "place bandai-namco-motion.tar.xz in " MODDM_SHARED_DATA
