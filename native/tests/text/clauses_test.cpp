#include "text/clauses.h"

#include <gtest/gtest.h>

#include "wordnet_support.h"

using namespace moddm;
using Clauses = std::vector<std::string>;

TEST(Clauses, SplitsAtEachDocumentedConnectiveInTimeOrder) {
  EXPECT_EQ(split_clauses("a person walks forward", nullptr), Clauses{"a person walks forward"});
  EXPECT_EQ(split_clauses("A person walks forward, then waves.", nullptr),
            (Clauses{"a person walks forward", "waves"}));
  EXPECT_EQ(split_clauses("jumps and then runs; bows after that kicks, afterwards dances", nullptr),
            (Clauses{"jumps", "runs", "bows", "kicks", "dances"}));
  EXPECT_EQ(split_clauses("someone waves before sitting down", nullptr), (Clauses{"someone waves", "sitting down"}));
  EXPECT_EQ(split_clauses("then walks;; ", nullptr), Clauses{"walks"});
  EXPECT_EQ(split_clauses("", nullptr), Clauses{""});
}

TEST(Clauses, LaterClausesBorrowTheFirstSubject) {
  REQUIRE_WORDNET(wn);
  EXPECT_EQ(split_clauses("a person walks forward, then waves with the right hand", wn),
            (Clauses{"a person walks forward", "a person waves with the right hand"}));
  EXPECT_EQ(split_clauses("the old man jogs and then he stops; turns left", wn),
            (Clauses{"the old man jogs", "he stops", "the old man turns left"}));
  EXPECT_EQ(split_clauses("walk forward, then turn", wn), (Clauses{"walk forward", "turn"}));
}
