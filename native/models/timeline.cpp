#include "models/timeline.h"

#include <algorithm>
#include <stdexcept>
#include <string>

namespace moddm {

std::vector<TimelineWindow> plan_timeline(int64_t before, const std::vector<int64_t>& segment_tokens, int64_t after,
                                          int64_t max_tokens, int64_t min_tokens, int64_t context,
                                          const std::vector<int64_t>& piece_tokens) {
  if (before < 0 || after < 0 || context < 0 || min_tokens < 1 || max_tokens < min_tokens)
    throw std::invalid_argument("timeline: bad token counts");
  if (segment_tokens.empty()) throw std::invalid_argument("timeline: nothing to generate (no segments)");
  if (!piece_tokens.empty() && piece_tokens.size() != segment_tokens.size())
    throw std::invalid_argument("timeline: needs one piece length per segment");
  for (int64_t n : piece_tokens)
    if (n < 0) throw std::invalid_argument("timeline: a piece length must be 0 (no limit) or positive");
  int64_t total = before + after;
  for (int64_t n : segment_tokens) {
    if (n < 1) throw std::invalid_argument("timeline: every segment needs at least one token");
    total += n;
  }
  if (total < min_tokens)
    throw std::invalid_argument("the motion would be " + std::to_string(total) + " tokens long, shorter than the " +
                                std::to_string(min_tokens) + " this model generates at least; ask for a longer duration");
  context = std::min(context, (max_tokens - 1) / 2);  // leaves every window room for a new token between contexts
  std::vector<TimelineWindow> windows;
  int64_t pos = before;
  for (size_t s = 0; s < segment_tokens.size(); ++s) {
    const bool last_segment = s + 1 == segment_tokens.size();
    const int64_t right_context = last_segment ? std::min(context, after) : 0;
    const int64_t piece = piece_tokens.empty() || piece_tokens[s] == 0 ? max_tokens : piece_tokens[s];
    for (int64_t left_to_do = segment_tokens[s]; left_to_do > 0;) {
      int64_t left = std::min(context, pos);
      int64_t chunk = left_to_do;
      if (left + chunk + right_context > max_tokens || chunk > piece) {
        // Near-equal parts: each holds max_tokens - context new tokens (at most a piece), the last one also its
        // right context.
        const int64_t middle = std::min(max_tokens - context, piece);
        const int64_t last = std::min(max_tokens - context - right_context, piece);
        const int64_t parts = 1 + (std::max<int64_t>(left_to_do - last, 0) + middle - 1) / middle;
        chunk = std::min((left_to_do + parts - 1) / parts, max_tokens - left);
      }
      int64_t right = chunk == left_to_do ? right_context : 0;
      // Too short a window takes more of the given motion on its left, then on its right, then samples ahead
      // of its part (those tokens are sampled again by the next window).
      int64_t missing = std::max<int64_t>(0, min_tokens - (left + chunk + right));
      const int64_t more_left = std::min(missing, pos - left);
      left += more_left;
      missing -= more_left;
      TimelineWindow w;
      w.begin = pos - left;
      w.first_new = pos;
      w.end_new = pos + chunk;
      w.end = std::min(total, w.end_new + right + missing);
      w.begin = std::max<int64_t>(0, std::min(w.begin, w.end - min_tokens));
      w.segment = s;
      windows.push_back(w);
      pos += chunk;
      left_to_do -= chunk;
    }
  }
  return windows;
}

}  // namespace moddm
