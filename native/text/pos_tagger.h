// HumanML3D-style part-of-speech lines ("a/DET man/NOUN kick/VERB ...") without a statistical tagger: closed-class
// words from native/data/phrases/closed_class.tsv, open-class words from WordNet's sense tag counts, corrected
// by a few context rules (after a determiner a noun, after a subject a verb, after "to" a verb).
#pragma once
#include <string>
#include <vector>

#include "text/wordnet.h"

namespace moddm {

struct TaggedWord {
  std::string word;   // as tokenized (lower case)
  std::string lemma;  // WordNet base form for nouns and verbs (except "left", as HumanML3D), else the word
  std::string tag;    // spaCy universal tag: NOUN VERB ADJ ADV ADP DET PRON NUM CCONJ SCONJ PART AUX INTJ
};

// The universal tag of a closed-class word ("DET" for "his", "INTJ" for "hello"), "" for an open-class word.
std::string closed_class_tag(const std::string& word);

// Tags the alphabetic tokens of a caption; numbers and punctuation are dropped, as HumanML3D's text_process.py
// drops every token that is not purely alphabetic.
std::vector<TaggedWord> tag_caption(const std::string& caption, const WordNetLexicon& lexicon);

// The tag of every token of tokenize_caption(caption), "" for the numbers and punctuation tag_caption drops.
std::vector<std::string> tag_tokens(const std::string& caption, const WordNetLexicon& lexicon);

// The `word/POS ...` field of a HumanML3D text line (`caption#word/POS ...#start#end`), with lemmas for nouns
// and verbs: "a person walks forward." -> "a/DET person/NOUN walk/VERB forward/ADV".
std::string humanml3d_token_line(const std::string& caption, const WordNetLexicon& lexicon);
// Same with WordNetLexicon::shared().
std::string humanml3d_token_line(const std::string& caption);

}  // namespace moddm
