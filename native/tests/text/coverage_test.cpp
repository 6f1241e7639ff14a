#include "text/coverage.h"

#include <gtest/gtest.h>

#include "wordnet_support.h"

using namespace moddm;

namespace {

// 30 walking captions, 3 kicking ones, one sitting one.
std::vector<std::string> training_captions() {
  std::vector<std::string> out;
  for (int i = 0; i < 30; ++i) out.push_back(i % 2 ? "a person walks forward" : "the man walks forward, then walks back");
  for (int i = 0; i < 3; ++i) out.push_back("a person kicks with the left foot");
  out.push_back("a man sits");
  return out;
}

const WordCoverage* find(const ClauseCoverage& c, const std::string& word) {
  for (const WordCoverage& w : c.words)
    if (w.word == word) return &w;
  return nullptr;
}

}  // namespace

TEST(Coverage, CountsCaptionsNotTokens) {
  const CaptionWordCounts c = count_caption_words(training_captions());
  EXPECT_EQ(c.captions, 34);
  EXPECT_EQ(c.count("walks"), 30);  // twice in 15 captions, still 30 captions
  EXPECT_EQ(c.count("kicks"), 3);
  EXPECT_EQ(c.count("sits"), 1);
  EXPECT_EQ(c.count("cartwheel"), 0);
  EXPECT_EQ(c.count(","), 15);
  // The same from encoded captions, specials and <unk> not counted.
  const Vocabulary v = Vocabulary::build(training_captions(), 1);
  std::vector<std::vector<int64_t>> ids;
  for (const std::string& caption : training_captions()) ids.push_back(v.encode(caption, nullptr).ids);
  ids.push_back({Vocabulary::kUnknownId, v.id("walks")});
  const CaptionWordCounts from_ids = count_caption_words(ids, v);
  EXPECT_EQ(from_ids.captions, 35);
  EXPECT_EQ(from_ids.count("walks"), 31);
  EXPECT_EQ(from_ids.count("<unk>"), 0);
  EXPECT_EQ(from_ids.count("sits"), 1);
}

TEST(Coverage, JsonRoundTripAndValidation) {
  CaptionWordCounts c = count_caption_words(training_captions());
  c.source = "test";
  const CaptionWordCounts back = CaptionWordCounts::from_json(c.to_json());
  EXPECT_EQ(back.captions, c.captions);
  EXPECT_EQ(back.words, c.words);
  EXPECT_EQ(back.source, "test");
  nlohmann::json bad = c.to_json();
  bad["words"]["walks"] = 99;  // more than the captions counted
  EXPECT_THROW(CaptionWordCounts::from_json(bad), std::runtime_error);
  bad = c.to_json();
  bad["words"]["walks"] = "many";
  EXPECT_THROW(CaptionWordCounts::from_json(bad), std::runtime_error);
  EXPECT_THROW(CaptionWordCounts::from_json(nlohmann::json::array()), std::runtime_error);
}

TEST(Coverage, WarnsForAnUnseenActionNotesARareOneAndSaysNothingForACommonOne) {
  REQUIRE_WORDNET(wn);
  const Vocabulary v = Vocabulary::build(training_captions(), 1);
  const CaptionWordCounts counts = count_caption_words(training_captions());

  const ClauseCoverage cartwheel = clause_coverage("someone does a cartwheel", v, counts, wn);
  const WordCoverage* w = find(cartwheel, "cartwheel");
  ASSERT_NE(w, nullptr);
  EXPECT_TRUE(w->action);
  EXPECT_EQ(w->level, "unseen");
  EXPECT_EQ(w->severity, "warning");
  EXPECT_EQ(w->read_as, "<unk>");
  EXPECT_EQ(w->message, "'cartwheel' never appears in this model's training captions; the result will not be a cartwheel");
  EXPECT_EQ(find(cartwheel, "does"), nullptr);  // an auxiliary carries no motion, even unseen

  const ClauseCoverage sits = clause_coverage("a person sits", v, counts, wn);
  w = find(sits, "sits");
  ASSERT_NE(w, nullptr);
  EXPECT_TRUE(w->action);
  EXPECT_EQ(w->level, "rare");
  EXPECT_EQ(w->severity, "note");
  EXPECT_EQ(w->captions, 1);
  EXPECT_NE(w->message.find("appears in only 1 of this model's 34 training captions"), std::string::npos) << w->message;

  const ClauseCoverage walks = clause_coverage("a person walks forward", v, counts, wn);
  EXPECT_TRUE(coverage_messages(walks).empty());
  w = find(walks, "walks");
  ASSERT_NE(w, nullptr);
  EXPECT_TRUE(w->action);
  EXPECT_EQ(w->level, "common");
  EXPECT_EQ(w->severity, "");
  EXPECT_EQ(find(walks, "a"), nullptr);  // known closed-class words are not listed

  // An unseen verb is a warning; other unseen words ("down", a direction; "leg") are notes.
  const ClauseCoverage jumps = clause_coverage("a person jumps up and down", v, counts, wn);
  w = find(jumps, "jumps");
  ASSERT_NE(w, nullptr);
  EXPECT_TRUE(w->action);
  EXPECT_EQ(w->severity, "warning");
  EXPECT_NE(w->message.find("'jumps' never appears"), std::string::npos);
  w = find(jumps, "down");
  ASSERT_NE(w, nullptr);
  EXPECT_FALSE(w->action);
  EXPECT_EQ(w->severity, "note");
  const ClauseCoverage kick = clause_coverage("kicks with the right leg", v, counts, wn);
  w = find(kick, "kicks");
  ASSERT_NE(w, nullptr);
  EXPECT_TRUE(w->action);
  EXPECT_EQ(w->level, "rare");
  ASSERT_NE(find(kick, "leg"), nullptr);
  EXPECT_EQ(find(kick, "leg")->severity, "note");
  EXPECT_EQ(find(kick, "right")->level, "unseen");  // only "left" is in these captions

  // A word read through WordNet is as known as the word it is read as.
  const ClauseCoverage stroll = clause_coverage("a person strolls", v, counts, wn);
  w = find(stroll, "strolls");
  ASSERT_NE(w, nullptr);
  EXPECT_EQ(w->read_as, "walks");
  EXPECT_EQ(w->level, "common");

  // Without stored counts the vocabulary's token counts stand in.
  const ClauseCoverage fallback = clause_coverage("a person walks", v, CaptionWordCounts{}, wn);
  EXPECT_EQ(find(fallback, "walks")->captions, v.count("walks"));
}

TEST(Coverage, WithoutWordNetUnknownWordsAreUnseen) {
  const Vocabulary v = Vocabulary::build(training_captions(), 1);
  const ClauseCoverage c = clause_coverage("someone does a cartwheel", v, count_caption_words(training_captions()), nullptr);
  const WordCoverage* w = find(c, "cartwheel");
  ASSERT_NE(w, nullptr);
  EXPECT_EQ(w->level, "unseen");
  EXPECT_EQ(w->severity, "note");  // no tagger: no action
}
