#include "text/vocabulary.h"

#include <fstream>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "text/tokenizer.h"
#include "wordnet_support.h"

using namespace moddm;

namespace {

Vocabulary motion_vocabulary() {
  return Vocabulary::build({"a person walks forward.", "a person walks in a circle.", "someone runs forward",
                            "a man runs and jumps", "a person walk slowly", "a person walk and wave",
                            "the man jumps up", "a person run in place", "a woman kicks with the left foot",
                            "someone pushes something", "someone pushes a box", "a person push the door"},
                           1);
}

const WordMapping* mapping_of(const Encoded& e, const std::string& word) {
  for (const WordMapping& m : e.mappings)
    if (m.word == word) return &m;
  return nullptr;
}

}  // namespace

TEST(Vocabulary, BuildsWithSpecialTokensCountsAndMinCount) {
  const Vocabulary v = Vocabulary::build({"a person walks", "a person runs", "a man walks"}, 2);
  EXPECT_EQ(v.word(Vocabulary::kPadId), "<pad>");
  EXPECT_EQ(v.word(Vocabulary::kUnknownId), "<unk>");
  EXPECT_EQ(v.word(Vocabulary::kStartId), "<sos>");
  EXPECT_EQ(v.word(Vocabulary::kEndId), "<eos>");
  EXPECT_EQ(v.size(), 4 + 3);  // a, person, walks
  EXPECT_EQ(v.word(4), "a");   // most frequent first
  EXPECT_EQ(v.count("a"), 3);
  EXPECT_EQ(v.count("walks"), 2);
  EXPECT_FALSE(v.contains("runs"));
  EXPECT_EQ(v.id("runs"), -1);
  EXPECT_THROW(v.word(99), std::out_of_range);
  EXPECT_THROW(Vocabulary::build({"a"}, 0), std::invalid_argument);
}

TEST(Vocabulary, ExtendedKeepsEveryIdAndAppendsTheNewWords) {
  const Vocabulary base = Vocabulary::build({"a person walks", "a person runs", "a man walks"}, 1);
  const Vocabulary grown = base.extended({"a person jumps", "a person jumps high", "a person walks", "a cat"}, 2);
  for (int64_t id = 0; id < base.size(); ++id) EXPECT_EQ(grown.word(id), base.word(id)) << id;
  // "jumps" (2 captions) is added; "high" and "cat" (1 each) are below min_count.
  ASSERT_EQ(grown.size(), base.size() + 1);
  EXPECT_EQ(grown.word(base.size()), "jumps");
  EXPECT_FALSE(grown.contains("cat"));
  // Counts are those of the new captions, kept words included.
  EXPECT_EQ(grown.count("jumps"), 2);
  EXPECT_EQ(grown.count("walks"), 1);
  EXPECT_EQ(grown.count("runs"), 0);
}

TEST(Vocabulary, JsonRoundTrip) {
  const Vocabulary v = motion_vocabulary();
  const nlohmann::json j = nlohmann::json::parse(v.to_json().dump());
  const Vocabulary back = Vocabulary::from_json(j);
  ASSERT_EQ(back.size(), v.size());
  for (int64_t i = 0; i < v.size(); ++i) {
    EXPECT_EQ(back.word(i), v.word(i));
    EXPECT_EQ(back.count(v.word(i)), v.count(v.word(i)));
  }
  EXPECT_EQ(back.min_count(), v.min_count());
  EXPECT_EQ(back.encode("a person walks forward", nullptr).ids, v.encode("a person walks forward", nullptr).ids);
}

TEST(Vocabulary, RejectsMalformedJson) {
  nlohmann::json j = motion_vocabulary().to_json();
  nlohmann::json bad = j;
  bad["counts"].erase(bad["counts"].begin());
  EXPECT_THROW(Vocabulary::from_json(bad), std::runtime_error);
  bad = j;
  bad["words"][1] = "unk";
  EXPECT_THROW(Vocabulary::from_json(bad), std::runtime_error);
  bad = j;
  bad["words"][5] = bad["words"][4];
  EXPECT_THROW(Vocabulary::from_json(bad), std::runtime_error);
  bad = j;
  bad["version"] = 99;
  EXPECT_THROW(Vocabulary::from_json(bad), std::runtime_error);
  // A float far beyond any integer (undefined to convert) or a count below 1.
  for (const nlohmann::json& min_count : {nlohmann::json(2.1e73), nlohmann::json(0), nlohmann::json("2")}) {
    bad = j;
    bad["min_count"] = min_count;
    EXPECT_THROW(Vocabulary::from_json(bad), std::runtime_error) << min_count;
  }
  EXPECT_THROW(Vocabulary::from_json(nlohmann::json::array()), std::runtime_error);
}

TEST(Vocabulary, EncodeWithoutLexiconReportsEveryUnknownWord) {
  const Vocabulary v = motion_vocabulary();
  const Encoded e = v.encode("A person strolls, then moonwalks!", nullptr);
  ASSERT_EQ(e.ids.size(), 7u);  // a person strolls , then moonwalks !
  EXPECT_EQ(e.ids[0], v.id("a"));
  EXPECT_EQ(e.ids[2], Vocabulary::kUnknownId);
  std::vector<std::string> reported;
  for (const WordMapping& m : e.mappings) {
    EXPECT_EQ(m.how, "unknown");
    EXPECT_EQ(m.mapped_to, "<unk>");
    reported.push_back(m.word);
  }
  EXPECT_EQ(reported, (std::vector<std::string>{"strolls", ",", "then", "moonwalks", "!"}));
}

TEST(Vocabulary, EncodeMapsOutOfVocabularyWordsThroughWordNet) {
  REQUIRE_WORDNET(wn);
  const Vocabulary v = motion_vocabulary();
  const std::string caption = "a person strolls, jogs and sprints, then jumped over the boxes xyzzy";
  const Encoded e = v.encode(caption, wn);
  ASSERT_EQ(e.ids.size(), tokenize_caption(caption).size());
  struct Expected {
    const char* word;
    const char* mapped_to;
    const char* how;
  };
  for (const Expected& x : {Expected{"strolls", "walk", "hypernym"}, Expected{"jogs", "runs", "hypernym"},
                            Expected{"sprints", "runs", "hypernym"}, Expected{"jumped", "jumps", "lemma"},
                            Expected{"boxes", "box", "lemma"}, Expected{"xyzzy", "<unk>", "unknown"}}) {
    const WordMapping* m = mapping_of(e, x.word);
    ASSERT_NE(m, nullptr) << x.word;
    EXPECT_EQ(m->mapped_to, x.mapped_to) << x.word;
    EXPECT_EQ(m->how, x.how) << x.word;
  }
  EXPECT_EQ(e.ids.back(), Vocabulary::kUnknownId);
  // Every token not in the vocabulary as written is reported once, in caption order, and its id is the
  // id of what it was mapped to.
  size_t next = 0;
  const auto tokens = tokenize_caption(caption);
  for (size_t i = 0; i < tokens.size(); ++i) {
    if (v.contains(tokens[i])) {
      EXPECT_EQ(e.ids[i], v.id(tokens[i]));
      continue;
    }
    ASSERT_LT(next, e.mappings.size());
    EXPECT_EQ(e.mappings[next].word, tokens[i]);
    EXPECT_EQ(e.ids[i], v.id(e.mappings[next].mapped_to));
    EXPECT_EQ(e.mappings[next].mapped_to == "<unk>", e.mappings[next].how == "unknown");
    ++next;
  }
  EXPECT_EQ(next, e.mappings.size());
}

// The vocabulary of the shipped Bandai-Namco model (models/default), the words that matter here.
Vocabulary bandai_like_vocabulary() {
  return Vocabulary::build({"a person walks forward", "a person walks forward", "a person walk ahead",
                            "someone runs forward", "the man waves the left hand", "a person raises both hands up",
                            "a woman kicks", "a person moves, gloomy", "the figure performs on a stage",
                            "a person is walking with heavy feet", "a man puts his hands up"},
                           1);
}

// Real prompts that the first back-off misread: the part of speech the prompt gives a word, senses near motion,
// and <unk> rather than an unrelated word.
TEST(Vocabulary, BackoffRespectsThePartOfSpeechAndRefusesUnrelatedWords) {
  REQUIRE_WORDNET(wn);
  const Vocabulary v = bandai_like_vocabulary();
  // "down" is a direction here (the tagger's ADP), never the adjective "gloomy"; "jumps" is not "moves".
  Encoded e = v.encode("a person jumps up and down", wn);
  ASSERT_NE(mapping_of(e, "down"), nullptr);
  EXPECT_EQ(mapping_of(e, "down")->mapped_to, "<unk>");
  ASSERT_NE(mapping_of(e, "jumps"), nullptr);
  EXPECT_EQ(mapping_of(e, "jumps")->mapped_to, "<unk>");
  // "leg" is a limb, not the "stage" of a journey.
  e = v.encode("kicks with the right leg", wn);
  ASSERT_NE(mapping_of(e, "leg"), nullptr);
  EXPECT_EQ(mapping_of(e, "leg")->mapped_to, "<unk>");
  e = v.encode("someone does a cartwheel", wn);
  ASSERT_NE(mapping_of(e, "cartwheel"), nullptr);
  EXPECT_EQ(mapping_of(e, "cartwheel")->mapped_to, "<unk>");
  e = v.encode("a person sits down on a chair", wn);
  ASSERT_NE(mapping_of(e, "sits"), nullptr);
  EXPECT_EQ(mapping_of(e, "sits")->mapped_to, "<unk>");  // not "puts"
  ASSERT_NE(mapping_of(e, "chair"), nullptr);
  EXPECT_EQ(mapping_of(e, "chair")->mapped_to, "<unk>");
  // Good mappings stay: a hypernym near motion, an irregular plural, an inflection.
  e = v.encode("a person strolls with one foot", wn);
  ASSERT_NE(mapping_of(e, "strolls"), nullptr);
  EXPECT_EQ(mapping_of(e, "strolls")->mapped_to, "walks");
  EXPECT_EQ(mapping_of(e, "strolls")->how, "hypernym");
  ASSERT_NE(mapping_of(e, "foot"), nullptr);
  EXPECT_EQ(mapping_of(e, "foot")->mapped_to, "feet");
  EXPECT_EQ(mapping_of(e, "foot")->how, "lemma");
  e = v.encode("a man waved", wn);
  ASSERT_NE(mapping_of(e, "waved"), nullptr);
  EXPECT_EQ(mapping_of(e, "waved")->mapped_to, "waves");
  // read_word: a known word as itself; the tag decides the part of speech.
  EXPECT_EQ(v.read_word("walks", "VERB", wn).how, "exact");
  EXPECT_EQ(v.read_word("down", "ADP", wn).mapped_to, "<unk>");
}

TEST(Vocabulary, EncodeCanDropPunctuationTheVocabularyLacks) {
  const Vocabulary v = Vocabulary::build({"a person walks forward , then turns"}, 1);
  const Encoded plain = v.encode("a person walks forward", nullptr, true);
  const Encoded stop = v.encode("A person walks forward.", nullptr, true);
  EXPECT_EQ(stop.ids, plain.ids);
  EXPECT_TRUE(stop.mappings.empty());
  // Punctuation the vocabulary has is kept; without the option "." reads as <unk>, as training encodes.
  EXPECT_EQ(v.encode("walks forward, then turns!", nullptr, true).ids,
            (std::vector<int64_t>{v.id("walks"), v.id("forward"), v.id(","), v.id("then"), v.id("turns")}));
  const Encoded kept = v.encode("a person walks forward.", nullptr);
  ASSERT_EQ(kept.ids.size(), plain.ids.size() + 1);
  EXPECT_EQ(kept.ids.back(), Vocabulary::kUnknownId);
  // Words are never dropped.
  EXPECT_EQ(v.encode("a person xyzzy", nullptr, true).ids.back(), Vocabulary::kUnknownId);
}

TEST(Vocabulary, SynonymMappingPrefersTheFrequentVocabularyWord) {
  REQUIRE_WORDNET(wn);
  // "leap" shares a synset with "jump"; the captions have "jumps" (twice) but not "jump"; "runs" (twice)
  // beats "run" (once).
  const Vocabulary v = motion_vocabulary();
  const Encoded e = v.encode("someone leaps and jogs", wn);
  const WordMapping* m = mapping_of(e, "leaps");
  ASSERT_NE(m, nullptr);
  EXPECT_EQ(m->how, "synonym");
  EXPECT_EQ(m->mapped_to, "jumps");
  const WordMapping* jogs = mapping_of(e, "jogs");
  ASSERT_NE(jogs, nullptr);
  EXPECT_EQ(jogs->mapped_to, "runs");
}

// Greetings, interjections and function words have no movement to read: with the shipped model's vocabulary and
// with one that lacks them, each is itself or <unk>, never another word ("hello" was read as "his").
TEST(Vocabulary, LeavesMotionFreeWordsAlone) {
  REQUIRE_WORDNET(wn);
  std::ifstream shipped_file(std::string(MODDM_SOURCE_DIR) + "/models/default/diffusion.json");
  ASSERT_TRUE(shipped_file) << "models/default/diffusion.json is missing";
  const Vocabulary shipped = Vocabulary::from_json(nlohmann::json::parse(shipped_file).at("vocabulary"));
  const Vocabulary without_them = Vocabulary::build(
      {"a person walks forward and waves his hand", "a man raises the left arm", "someone runs and jumps"}, 1);
  const std::vector<std::string> motion_free = {
      "hello", "hi",     "hey",  "howdy",  "goodbye",   "bye", "farewell", "please", "okay", "ok",
      "thanks", "cheers", "yes", "wow",    "greetings", "the", "his",      "her",    "a",    "oh"};
  for (const Vocabulary* v : {&shipped, &without_them})
    for (const std::string& word : motion_free)
      for (const std::string& caption :
           {"a person jogs forward, then waves " + word + " with the left hand", word + " a person walks"}) {
        const Encoded e = v->encode(caption, wn);
        const WordMapping* m = mapping_of(e, word);
        if (m == nullptr) {
          EXPECT_TRUE(v->contains(word)) << caption;
          continue;
        }
        EXPECT_EQ(m->how, "unknown") << caption << ": '" << word << "' read as '" << m->mapped_to << "'";
      }
}
