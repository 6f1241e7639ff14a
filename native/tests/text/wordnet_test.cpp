#include "text/wordnet.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>

#include "wordnet_support.h"

using namespace moddm;

namespace {
bool has(const std::vector<std::string>& v, const std::string& w) { return std::find(v.begin(), v.end(), w) != v.end(); }
}  // namespace

TEST(WordNet, LoadsWithinASecond) {
  REQUIRE_WORDNET(shared);
  const auto start = std::chrono::steady_clock::now();
  WordNetLexicon lexicon;
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  std::cout << "WordNet load: " << seconds * 1000 << " ms\n";
  EXPECT_LT(seconds, 1.0);
  EXPECT_TRUE(lexicon.contains("walk", PartOfSpeech::Verb));
}

TEST(WordNet, MorphyHandlesIrregularsAndRules) {
  REQUIRE_WORDNET(wn);
  EXPECT_EQ(wn->morphy("ran", PartOfSpeech::Verb), "run");
  EXPECT_EQ(wn->morphy("feet", PartOfSpeech::Noun), "foot");
  EXPECT_EQ(wn->morphy("walking", PartOfSpeech::Verb), "walk");
  EXPECT_EQ(wn->morphy("walks", PartOfSpeech::Verb), "walk");
  EXPECT_EQ(wn->morphy("dancing", PartOfSpeech::Verb), "dance");
  EXPECT_EQ(wn->morphy("stepping", PartOfSpeech::Verb), "step");
  EXPECT_EQ(wn->morphy("knees", PartOfSpeech::Noun), "knee");
  EXPECT_EQ(wn->morphy("bigger", PartOfSpeech::Adjective), "big");
  EXPECT_EQ(wn->morphy("dress", PartOfSpeech::Noun), "dress");
  EXPECT_TRUE(has(wn->base_forms("arms", PartOfSpeech::Noun), "arm"));
  EXPECT_EQ(wn->morphy("xyzzy", PartOfSpeech::Noun), "");
  EXPECT_EQ(wn->morphy("Walked", PartOfSpeech::Verb), "walk");
}

TEST(WordNet, TagCountsRankPartsOfSpeech) {
  REQUIRE_WORDNET(wn);
  EXPECT_GT(wn->tag_count("person", PartOfSpeech::Noun), 1000);
  EXPECT_GT(wn->tag_count("walk", PartOfSpeech::Verb), wn->tag_count("walk", PartOfSpeech::Adjective));
  EXPECT_EQ(wn->tag_count("xyzzy", PartOfSpeech::Noun), 0);
}

TEST(WordNet, SynonymsAndHypernyms) {
  REQUIRE_WORDNET(wn);
  EXPECT_TRUE(has(wn->synonyms("stroll", PartOfSpeech::Verb), "saunter"));
  EXPECT_FALSE(has(wn->synonyms("stroll", PartOfSpeech::Verb), "stroll"));
  EXPECT_TRUE(has(wn->hypernyms("stroll", PartOfSpeech::Verb), "walk"));
  EXPECT_TRUE(has(wn->hypernyms("sprint", PartOfSpeech::Verb), "run"));
  EXPECT_TRUE(has(wn->synonyms("jog", PartOfSpeech::Verb), "trot"));
  // Motion senses come first: jog's first synonym set is not "ramble" (talking on and on).
  const auto jog_sets = wn->synonym_sets("jog", PartOfSpeech::Verb);
  ASSERT_FALSE(jog_sets.empty());
  EXPECT_FALSE(has(jog_sets.front(), "ramble"));
  EXPECT_TRUE(has(wn->hypernyms("foot", PartOfSpeech::Noun), "pedal extremity"));
  EXPECT_FALSE(has(wn->hypernyms("foot", PartOfSpeech::Noun), "extremity"));
  EXPECT_TRUE(has(wn->hypernyms("foot", PartOfSpeech::Noun, 2), "extremity"));
  EXPECT_TRUE(has(wn->synonyms("leap", PartOfSpeech::Verb), "jump"));
  EXPECT_TRUE(wn->hypernyms("quick", PartOfSpeech::Adjective).empty());
  EXPECT_TRUE(has(wn->synonyms("quick", PartOfSpeech::Adjective), "speedy"));
  EXPECT_TRUE(has(wn->synonyms("quickly", PartOfSpeech::Adverb), "rapidly"));
  EXPECT_TRUE(wn->synonyms("xyzzy", PartOfSpeech::Verb).empty());
}

// What Vocabulary::encode may read a word through: body-motion senses, else the first sense; no hierarchy roots.
TEST(WordNet, BackoffSetsKeepToTheWordsSenseNearMotion) {
  REQUIRE_WORDNET(wn);
  auto flat = [&](const std::string& lemma, PartOfSpeech pos, int depth) {
    std::vector<std::string> out;
    for (const auto& set : wn->backoff_sets(lemma, pos, depth)) out.insert(out.end(), set.begin(), set.end());
    return out;
  };
  // "leg, stage" is a part of a journey (noun.act); the limb senses of "leg" never lead there.
  EXPECT_TRUE(has(wn->synonyms("leg", PartOfSpeech::Noun), "stage"));
  EXPECT_FALSE(has(flat("leg", PartOfSpeech::Noun, 0), "stage"));
  EXPECT_TRUE(has(flat("leg", PartOfSpeech::Noun, 1), "limb"));
  // "down" as an adjective: only its first sense, never "low in spirits".
  EXPECT_TRUE(has(wn->synonyms("down", PartOfSpeech::Adjective), "gloomy"));
  EXPECT_FALSE(has(flat("down", PartOfSpeech::Adjective, 0), "gloomy"));
  // "jump" reaches only the root verb "move" one level up, which is refused; "stroll" still reaches "walk".
  EXPECT_TRUE(has(wn->hypernyms("jump", PartOfSpeech::Verb), "move"));
  EXPECT_FALSE(has(flat("jump", PartOfSpeech::Verb, 1), "move"));
  EXPECT_TRUE(has(flat("stroll", PartOfSpeech::Verb, 1), "walk"));
  EXPECT_TRUE(has(flat("leap", PartOfSpeech::Verb, 0), "jump"));
  EXPECT_TRUE(has(flat("sprint", PartOfSpeech::Verb, 1), "run"));
  // No motion sense: the first sense only ("chair" is a seat, not a chairman).
  EXPECT_TRUE(has(flat("chair", PartOfSpeech::Noun, 1), "seat"));
  EXPECT_FALSE(has(flat("chair", PartOfSpeech::Noun, 0), "chairman"));
  // "sit" keeps to its frequent senses: never "seat, sit: show to a seat", a kind of "put".
  EXPECT_TRUE(has(wn->hypernyms("sit", PartOfSpeech::Verb), "put"));
  EXPECT_FALSE(has(flat("sit", PartOfSpeech::Verb, 1), "put"));
  EXPECT_TRUE(has(flat("sit", PartOfSpeech::Verb, 1), "change posture"));
  EXPECT_TRUE(wn->backoff_sets("xyzzy", PartOfSpeech::Verb, 0).empty());
}

TEST(WordNet, MissingDatabaseSaysWhatToInstall) {
  try {
    WordNetLexicon lexicon("/nonexistent/wordnet");
    FAIL() << "expected std::runtime_error";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("wordnet-base"), std::string::npos) << e.what();
  }
}
