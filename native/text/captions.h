// Captions for motion clips that carry content + style labels (the Bandai-Namco mocap sets), generated from
// the phrase tables contents.tsv, styles.tsv and templates.tsv, and left/right mirroring of captions.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

namespace moddm {

// Strips a "dataset-N_" prefix: "dataset-2_walk-turn-left" -> "walk-turn-left".
std::string strip_dataset_prefix(const std::string& label);

// `count` distinct captions for a clip, e.g. ("walk", "active") -> "a person walks forward energetically",
// "someone strides ahead, full of energy", "an energetic walk". Labels may carry the dataset prefix. The same
// seed gives the same captions on every platform. Throws std::invalid_argument naming a label that has no
// phrasings, or when the tables cannot give `count` distinct captions.
std::vector<std::string> captions_for_labels(const std::string& content, const std::string& style, uint64_t seed,
                                             int count);

// Content and style labels the tables cover (without prefix), in table order.
std::vector<std::string> caption_content_labels();
std::vector<std::string> caption_style_labels();

// The caption of the mirrored motion: left <-> right, leftward <-> rightward, clockwise <-> counterclockwise
// ("counter-clockwise", "anticlockwise"), inside hyphenated words too ("left-hand"); capitalisation is kept.
// "right" meaning "just" ("right after", "right away", "all right") is left alone.
std::string mirror_caption(const std::string& caption);

}  // namespace moddm
