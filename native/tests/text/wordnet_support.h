// Tests that need the WordNet database skip when it is not installed (scripts/install-deps.sh installs it).
#pragma once
#include <gtest/gtest.h>

#include <filesystem>
#include <memory>

#include "text/wordnet.h"

namespace moddm::testing {

inline const WordNetLexicon* wordnet_or_null() {
  static const std::unique_ptr<WordNetLexicon> lexicon = []() -> std::unique_ptr<WordNetLexicon> {
    if (!std::filesystem::exists(WordNetLexicon::default_directory() + "/index.noun")) return nullptr;
    return std::make_unique<WordNetLexicon>();
  }();
  return lexicon.get();
}

}  // namespace moddm::testing

#define REQUIRE_WORDNET(name)                                                                            \
  const moddm::WordNetLexicon* name = moddm::testing::wordnet_or_null();                                 \
  if (!name) GTEST_SKIP() << "WordNet not found at " << moddm::WordNetLexicon::default_directory()       \
                          << ": install wordnet-base (scripts/install-deps.sh)"
