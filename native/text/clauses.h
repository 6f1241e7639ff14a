// Splitting a prompt that chains actions into its clauses, in time order, so that each clause can be generated
// as its own segment of one motion. The rule is plain and documented (README, "Chained actions"):
// - a clause ends at ";" or before "then", "and then", "after that", "afterwards" / "afterward" or "before"
//   ("waves before sitting down" keeps its order: the wave comes first); a comma or "and" directly in front
//   of the connective goes with it;
// - a later clause that does not open with a subject of its own (a determiner or a pronoun: "the man", "she")
//   borrows the first clause's subject, the words in front of its first verb ("a person"), so that every clause
//   reads like a caption of its own ("..., then waves with the right hand" -> "a person waves with the right
//   hand").
#pragma once
#include <string>
#include <vector>

#include "text/wordnet.h"

namespace moddm {

// The clauses of `prompt` in time order, each as space-separated lower-case tokens; a prompt without connectives
// is one clause (an empty prompt gives one empty clause). Without a lexicon the subjects are not borrowed.
std::vector<std::string> split_clauses(const std::string& prompt, const WordNetLexicon* lexicon);

}  // namespace moddm
