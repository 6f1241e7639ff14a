// The pretrained sentence encoder's directory for tests: $MODDM_TEXT_ENCODER, else models/text_encoder of the
// source tree, where scripts/fetch_text_encoder.py installs it (scripts/test.sh runs it).
#pragma once
#include <cstdlib>
#include <filesystem>
#include <string>

namespace moddm::test {

inline std::string text_encoder_dir() {
  const char* dir = std::getenv("MODDM_TEXT_ENCODER");
  return dir && *dir ? dir : (std::filesystem::path(MODDM_SOURCE_DIR) / "models" / "text_encoder").string();
}

}  // namespace moddm::test

#define MODDM_REQUIRE_TEXT_ENCODER()                                                                       \
  if (!std::filesystem::exists(std::filesystem::path(::moddm::test::text_encoder_dir()) / "vocab.txt"))  \
  GTEST_SKIP() << "no text encoder in " << ::moddm::test::text_encoder_dir()                             \
               << ": install it with scripts/fetch_text_encoder.py"
