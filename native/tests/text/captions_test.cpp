#include "text/captions.h"

#include <gtest/gtest.h>

#include <fstream>
#include <set>

#include "../motion/bandai_test_data.h"
#include "text/tokenizer.h"

using namespace moddm;

namespace {

// Labels of both mocap sets, as their cfg files list them (with the dataset prefix).
const std::vector<std::string> kDataset1Contents = {
    "walk", "run", "dash", "walk-back", "walk-left", "walk-right", "bow", "bye", "guide",
    "byebye", "respond", "call", "punch", "kick", "slash", "dance-long", "dance-short"};
const std::vector<std::string> kDataset1Styles = {"normal", "happy", "sad", "angry", "proud",
                                                  "not-confident", "masculinity", "feminine", "childish",
                                                  "old", "tired", "active", "musical", "giant", "chimpira"};
const std::vector<std::string> kDataset2Contents = {
    "walk", "walk-turn-left", "walk-turn-right", "run", "wave-both-hands", "wave-left-hand",
    "wave-right-hand", "raise-up-both-hands", "raise-up-left-hand", "raise-up-right-hand"};
const std::vector<std::string> kDataset2Styles = {"active", "elderly", "exhausted", "feminine",
                                                  "masculine", "normal", "youthful"};

std::set<std::string> words_of(const std::string& caption) {
  const auto t = tokenize_caption(caption);
  return {t.begin(), t.end()};
}

// The side a label names, "" for none.
std::string side_of(const std::string& content) {
  if (content.find("left") != std::string::npos) return "left";
  if (content.find("right") != std::string::npos) return "right";
  return "";
}

void expect_captions_keep_side(const std::string& content, const std::vector<std::string>& captions) {
  const std::string side = side_of(content);
  for (const std::string& c : captions) {
    const auto words = words_of(c);
    const bool has_left = words.count("left") || words.count("leftward");
    const bool has_right = words.count("right") || words.count("rightward");
    if (side == "left") EXPECT_TRUE(has_left && !has_right) << content << ": " << c;
    if (side == "right") EXPECT_TRUE(has_right && !has_left) << content << ": " << c;
    if (side.empty()) EXPECT_FALSE(has_left || has_right) << content << ": " << c;
    if (content.find("turn") != std::string::npos) EXPECT_TRUE(words.count("turn") || words.count("turns") || words.count("turning")) << c;
  }
}

void check_dataset(const std::string& prefix, const std::vector<std::string>& contents,
                   const std::vector<std::string>& styles) {
  constexpr int kCount = 12;
  std::set<std::string> all;
  for (const std::string& content : contents)
    for (const std::string& style : styles) {
      const auto captions = captions_for_labels(prefix + content, prefix + style, 7, kCount);
      ASSERT_EQ(captions.size(), static_cast<size_t>(kCount)) << content << " " << style;
      EXPECT_EQ(std::set<std::string>(captions.begin(), captions.end()).size(), captions.size());
      for (const std::string& c : captions) {
        EXPECT_EQ(c.find('{'), std::string::npos) << "unfilled slot: " << c;
        EXPECT_EQ(c.find("  "), std::string::npos) << c;
        all.insert(c);
      }
      expect_captions_keep_side(content, captions);
    }
  EXPECT_GT(all.size(), contents.size() * styles.size() * kCount * 9 / 10);
}

std::vector<std::string> read_labels(const std::string& path) {
  std::ifstream in(path);
  std::vector<std::string> labels;
  std::string line;
  while (std::getline(in, line))
    if (!line.empty()) labels.push_back(line);
  return labels;
}

}  // namespace

TEST(Captions, EveryDataset1LabelPairHasDistinctCaptions) { check_dataset("dataset-1_", kDataset1Contents, kDataset1Styles); }
TEST(Captions, EveryDataset2LabelPairHasDistinctCaptions) { check_dataset("dataset-2_", kDataset2Contents, kDataset2Styles); }

TEST(Captions, CoversTheLabelsOfTheMocapFiles) {
  std::vector<std::string> members;
  for (const char* set : {"Bandai-Namco-Research-Motiondataset-1", "Bandai-Namco-Research-Motiondataset-2"})
    for (const char* table : {"/cfg/content_label.txt", "/cfg/style_label.txt"})
      members.push_back(set + std::string(table));
  const std::vector<std::string>& tables = test::shared_data("bandai-namco-motion", members);
  if (tables.size() != members.size()) GTEST_SKIP() << MODDM_BANDAI_MISSING;
  int checked = 0;
  for (size_t set = 0; set < tables.size(); set += 2)
    for (const std::string& content : read_labels(tables[set]))
      for (const std::string& style : read_labels(tables[set + 1])) {
        EXPECT_EQ(captions_for_labels(content, style, 1, 3).size(), 3u);
        ++checked;
      }
  EXPECT_EQ(checked, int(kDataset1Contents.size() * kDataset1Styles.size() +
                         kDataset2Contents.size() * kDataset2Styles.size()));
}

TEST(Captions, AreDeterministicForASeedAndVaryWithIt) {
  const auto a = captions_for_labels("walk", "active", 42, 8);
  EXPECT_EQ(a, captions_for_labels("walk", "active", 42, 8));
  EXPECT_EQ(a, captions_for_labels("dataset-2_walk", "dataset-2_active", 42, 8));
  EXPECT_NE(a, captions_for_labels("walk", "active", 43, 8));
  EXPECT_NE(a, captions_for_labels("run", "active", 42, 8));
}

TEST(Captions, UseTheStyleWording) {
  // Every caption of an active walk carries a word from the "active" style rows.
  const std::set<std::string> energetic = {"energetically", "actively", "briskly", "vigorously", "energetic", "active",
                                           "lively", "vigorous", "energy"};
  for (const std::string& c : captions_for_labels("walk", "active", 3, 20)) {
    const auto words = words_of(c);
    bool found = false;
    for (const std::string& w : energetic) found = found || words.count(w);
    EXPECT_TRUE(found) << c;
  }
}

TEST(Captions, UnknownLabelIsAnErrorNamingIt) {
  try {
    captions_for_labels("moonwalk", "normal", 1, 3);
    FAIL() << "expected std::invalid_argument";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("moonwalk"), std::string::npos) << e.what();
  }
  try {
    captions_for_labels("walk", "dataset-1_sleepy", 1, 3);
    FAIL() << "expected std::invalid_argument";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("sleepy"), std::string::npos) << e.what();
  }
  EXPECT_THROW(captions_for_labels("walk", "normal", 1, 100000), std::invalid_argument);
  EXPECT_THROW(captions_for_labels("walk", "normal", 1, -1), std::invalid_argument);
}

TEST(Captions, StripsDatasetPrefix) {
  EXPECT_EQ(strip_dataset_prefix("dataset-2_walk-turn-left"), "walk-turn-left");
  EXPECT_EQ(strip_dataset_prefix("walk"), "walk");
}

TEST(MirrorCaption, SwapsSides) {
  EXPECT_EQ(mirror_caption("a person waves the left hand, then turns right."),
            "a person waves the right hand, then turns left.");
  EXPECT_EQ(mirror_caption("Left foot forward; RIGHT arm up"), "Right foot forward; LEFT arm up");
  EXPECT_EQ(mirror_caption("a left-handed wave, moving leftward"), "a right-handed wave, moving rightward");
  EXPECT_EQ(mirror_caption("spins clockwise then counter-clockwise then counterclockwise"),
            "spins counterclockwise then clockwise then clockwise");
  EXPECT_EQ(mirror_caption("turns anticlockwise"), "turns clockwise");
}

TEST(MirrorCaption, LeavesIntensifierRightAlone) {
  EXPECT_EQ(mirror_caption("he sits right away, then steps right"), "he sits right away, then steps left");
  EXPECT_EQ(mirror_caption("all right"), "all right");
}

TEST(MirrorCaption, IsAnInvolutionOnGeneratedCaptions) {
  for (const std::string& c : captions_for_labels("wave-left-hand", "normal", 5, 10)) {
    const std::string m = mirror_caption(c);
    EXPECT_NE(m, c);
    EXPECT_EQ(mirror_caption(m), c);
    EXPECT_NE(m.find("right"), std::string::npos) << m;
    EXPECT_EQ(m.find("left"), std::string::npos) << m;
  }
}
