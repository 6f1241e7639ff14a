// The timeline planner: which sampling windows generate a timeline of segments between given motion, each window
// within the denoiser's length and seeing the tokens around it.
#pragma once
#include <cstddef>
#include <cstdint>
#include <vector>

namespace moddm {

// One sampling pass of a timeline: tokens [begin, end) are shown to the model, [first_new, end_new) of them are
// sampled under segment `segment`'s caption and the rest are given.
struct TimelineWindow {
  int64_t begin = 0, end = 0, first_new = 0, end_new = 0;
  size_t segment = 0;
};

// The windows that sample `segment_tokens` new tokens per segment between `before` and `after` given tokens,
// left to right: each holds at most max_tokens and at least min_tokens, with up to `context` given or already
// sampled tokens on its left, and the last one up to `context` of the `after` tokens on its right. Segments
// longer than a window, or than their entry of piece_tokens (when given: one per segment, 0 for no limit), are
// sampled in near-equal parts, each continuing the one before.
std::vector<TimelineWindow> plan_timeline(int64_t before, const std::vector<int64_t>& segment_tokens, int64_t after,
                                          int64_t max_tokens, int64_t min_tokens, int64_t context,
                                          const std::vector<int64_t>& piece_tokens = {});

}  // namespace moddm
