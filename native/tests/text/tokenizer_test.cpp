#include "text/tokenizer.h"

#include <gtest/gtest.h>

using moddm::tokenize_caption;
using Tokens = std::vector<std::string>;

TEST(Tokenizer, LowerCasesAndSplitsPunctuation) {
  EXPECT_EQ(tokenize_caption("A person walks forward, then STOPS."),
            (Tokens{"a", "person", "walks", "forward", ",", "then", "stops", "."}));
}

TEST(Tokenizer, KeepsNumbersWhole) {
  EXPECT_EQ(tokenize_caption("jumps 2 times, then 3.5 steps twice"),
            (Tokens{"jumps", "2", "times", ",", "then", "3.5", "steps", "twice"}));
  EXPECT_EQ(tokenize_caption("walks 1,000 steps."), (Tokens{"walks", "1,000", "steps", "."}));
  EXPECT_EQ(tokenize_caption("ends at 3."), (Tokens{"ends", "at", "3", "."}));
  EXPECT_EQ(tokenize_caption("a 90-degree turn"), (Tokens{"a", "90", "-", "degree", "turn"}));
}

TEST(Tokenizer, JoinsHyphenatedWords) {
  EXPECT_EQ(tokenize_caption("turns counter-clockwise in a T-pose"),
            (Tokens{"turns", "counterclockwise", "in", "a", "tpose"}));
  EXPECT_EQ(tokenize_caption("walks - then runs"), (Tokens{"walks", "-", "then", "runs"}));
}

TEST(Tokenizer, SplitsClitics) {
  EXPECT_EQ(tokenize_caption("the person's arm doesn't move"),
            (Tokens{"the", "person", "'s", "arm", "does", "n't", "move"}));
  EXPECT_EQ(tokenize_caption("'walk' she said"), (Tokens{"'", "walk", "'", "she", "said"}));
}

TEST(Tokenizer, FoldsUnicodePunctuationAndKeepsOtherUtf8) {
  // Curly apostrophe, curly quotes, em dash.
  EXPECT_EQ(tokenize_caption("the man\xE2\x80\x99s \xE2\x80\x9Cwave\xE2\x80\x9D\xE2\x80\x94twice"),
            (Tokens{"the", "man", "'s", "\"", "wave", "\"", "-", "twice"}));
  // "Café" with a capital É: stays one word, lower-cased, valid UTF-8.
  EXPECT_EQ(tokenize_caption("CAF\xC3\x89 dance"), (Tokens{"caf\xC3\xA9", "dance"}));
  EXPECT_TRUE(tokenize_caption("").empty());
  EXPECT_TRUE(tokenize_caption("   \t\n").empty());
}

TEST(Tokenizer, ClassifiesTokens) {
  EXPECT_TRUE(moddm::is_alphabetic_token("walk"));
  EXPECT_FALSE(moddm::is_alphabetic_token("'s"));
  EXPECT_FALSE(moddm::is_alphabetic_token("2"));
  EXPECT_TRUE(moddm::is_numeric_token("3.5"));
  EXPECT_FALSE(moddm::is_numeric_token("two"));
}
