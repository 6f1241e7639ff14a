// Caption tokenizer shared by the vocabulary, the POS line writer and the text encoder.
#pragma once
#include <string>
#include <vector>

namespace moddm {

// Splits a caption into lower-case tokens:
// - punctuation marks are tokens of their own; unicode quotes and dashes are folded to ASCII first;
// - numbers stay whole ("2", "3.5", "1,000"); number words ("two", "twice") are ordinary words;
// - hyphens inside words are removed, as HumanML3D does ("counter-clockwise" -> "counterclockwise",
//   "t-pose" -> "tpose"); a hyphen next to a digit separates ("90-degree" -> "90" "degree");
// - clitics split the way spaCy does ("person's" -> "person" "'s", "don't" -> "do" "n't");
// - bytes of other UTF-8 characters are kept inside words (Latin-1 capitals are lower-cased).
std::vector<std::string> tokenize_caption(const std::string& caption);

// True when every byte of the token is an ASCII letter (HumanML3D keeps only such tokens in its POS line).
bool is_alphabetic_token(const std::string& token);

// True for "2", "3.5", "1,000".
bool is_numeric_token(const std::string& token);

}  // namespace moddm
