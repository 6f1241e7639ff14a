#include "text/pos_tagger.h"

#include <gtest/gtest.h>

#include "wordnet_support.h"

using namespace moddm;

TEST(HumanML3DTokenLine, LemmatisesAndTagsASimpleCaption) {
  REQUIRE_WORDNET(wn);
  EXPECT_EQ(humanml3d_token_line("A person walks forward.", *wn), "a/DET person/NOUN walk/VERB forward/ADV");
}

TEST(HumanML3DTokenLine, TagsTheHumanML3DExample) {
  REQUIRE_WORDNET(wn);
  // The first caption of HumanML3D's 000000.txt-style lines.
  EXPECT_EQ(humanml3d_token_line("a man kicks something or someone with his left leg.", *wn),
            "a/DET man/NOUN kick/VERB something/PRON or/CCONJ someone/PRON with/ADP his/DET left/ADJ leg/NOUN");
}

TEST(HumanML3DTokenLine, HandlesIrregularFormsDirectionsAndDropsNonWords) {
  REQUIRE_WORDNET(wn);
  EXPECT_EQ(humanml3d_token_line("The man ran 2 laps and turned left.", *wn),
            "the/DET man/NOUN run/VERB lap/NOUN and/CCONJ turn/VERB left/ADV");
  EXPECT_EQ(humanml3d_token_line("someone is walking slowly to the chair", *wn),
            "someone/PRON is/AUX walk/VERB slowly/ADV to/ADP the/DET chair/NOUN");
  EXPECT_EQ(humanml3d_token_line("a person raises both arms to wave", *wn),
            "a/DET person/NOUN raise/VERB both/DET arm/NOUN to/PART wave/VERB");
  EXPECT_EQ(humanml3d_token_line("a person walks in a circle clockwise", *wn),
            "a/DET person/NOUN walk/VERB in/ADP a/DET circle/NOUN clockwise/ADV");
  EXPECT_EQ(humanml3d_token_line("a person waves their left hand", *wn),
            "a/DET person/NOUN wave/VERB their/DET left/ADJ hand/NOUN");
  EXPECT_EQ(humanml3d_token_line("", *wn), "");
  EXPECT_EQ(humanml3d_token_line("?!", *wn), "");
}

TEST(HumanML3DTokenLine, SharedLexiconOverload) {
  REQUIRE_WORDNET(wn);
  EXPECT_EQ(humanml3d_token_line("the person's feet"), humanml3d_token_line("the person's feet", *wn));
  EXPECT_EQ(humanml3d_token_line("the person's feet", *wn), "the/DET person/NOUN foot/NOUN");
}
