#include <gtest/gtest.h>

#include "models/motion_generator.h"

namespace moddm {
namespace {

// Every new token is sampled by exactly one window, windows respect the model's limits, and each window sees
// the context it is promised.
void expect_valid_plan(const std::vector<TimelineWindow>& plan, int64_t before, const std::vector<int64_t>& segments,
                       int64_t after, int64_t max_tokens, int64_t min_tokens, int64_t context) {
  int64_t total_new = 0;
  for (int64_t n : segments) total_new += n;
  const int64_t total = before + total_new + after;
  int64_t next = before;
  std::vector<int64_t> segment_start{before};
  for (int64_t n : segments) segment_start.push_back(segment_start.back() + n);
  for (const TimelineWindow& w : plan) {
    EXPECT_EQ(w.first_new, next) << "windows sample the timeline left to right, without gaps or overlaps";
    EXPECT_LT(w.first_new, w.end_new);
    EXPECT_LE(w.begin, w.first_new);
    EXPECT_GE(w.end, w.end_new);
    EXPECT_GE(w.begin, 0);
    EXPECT_LE(w.end, total);
    EXPECT_LE(w.end - w.begin, max_tokens);
    EXPECT_GE(w.end - w.begin, min_tokens);
    EXPECT_GE(w.first_new - w.begin, std::min(context, w.first_new)) << "left context";
    ASSERT_LT(w.segment, segments.size());
    EXPECT_GE(w.first_new, segment_start[w.segment]);
    EXPECT_LE(w.end_new, segment_start[w.segment + 1]) << "a window samples one caption only";
    next = w.end_new;
  }
  EXPECT_EQ(next, before + total_new);
  if (after > 0) EXPECT_GE(plan.back().end - plan.back().end_new, std::min(context, after)) << "right context";
}

TEST(Timeline, OneShortMotionIsOneWindowWithNothingGiven) {
  auto plan = plan_timeline(0, {30}, 0, 49, 10, 8);
  ASSERT_EQ(plan.size(), 1u);
  EXPECT_EQ(plan[0].begin, 0);
  EXPECT_EQ(plan[0].end, 30);
  EXPECT_EQ(plan[0].first_new, 0);
  EXPECT_EQ(plan[0].end_new, 30);
}

TEST(Timeline, LongMotionsAndManySegmentsFitTheWindows) {
  const std::vector<std::vector<int64_t>> cases{{150}, {30, 30, 30, 30, 30}, {3, 3, 3, 3}, {1}, {200, 2, 60}};
  for (int64_t before : {0, 5, 40})
    for (int64_t after : {0, 3, 20})
      for (const auto& segments : cases) {
        int64_t total = before + after;
        for (int64_t n : segments) total += n;
        if (total < 10) continue;
        SCOPED_TRACE("before " + std::to_string(before) + " after " + std::to_string(after) + " segments " +
                     std::to_string(segments.size()) + " first " + std::to_string(segments[0]));
        expect_valid_plan(plan_timeline(before, segments, after, 49, 10, 8), before, segments, after, 49, 10, 8);
      }
}

TEST(Timeline, LongSegmentsSplitIntoNearEqualParts) {
  auto plan = plan_timeline(0, {150}, 0, 49, 10, 8);
  ASSERT_EQ(plan.size(), 4u);  // windows of 49 with 8 of context hold 41 new tokens: 150 needs four
  for (const TimelineWindow& w : plan) EXPECT_NEAR(double(w.end_new - w.first_new), 150.0 / 4, 1.0);
}

TEST(Timeline, ASegmentLongerThanItsPiecesIsSampledInNearEqualPieces) {
  // 25 tokens (5 s) of a clause whose training clips last 16 tokens: two pieces, the second continuing the first.
  auto plan = plan_timeline(0, {25}, 0, 49, 10, 2, {16});
  ASSERT_EQ(plan.size(), 2u);
  EXPECT_EQ(plan[0].end_new - plan[0].first_new, 13);
  EXPECT_EQ(plan[1].end_new - plan[1].first_new, 12);
  EXPECT_EQ(plan[1].first_new - plan[1].begin, 2) << "the second piece sees the end of the first";
  EXPECT_EQ(plan_timeline(0, {16}, 0, 49, 10, 2, {16}).size(), 1u) << "no longer than a piece: one window";
  EXPECT_EQ(plan_timeline(0, {25}, 0, 49, 10, 2, {0}).size(), 1u) << "0: no limit";
  // Each segment keeps its own pieces; they never make a window shorter than the model's minimum.
  const std::vector<int64_t> segments{40, 30, 7}, pieces{10, 0, 10};
  for (int64_t before : {0, 5})
    for (int64_t after : {0, 6}) {
      auto chained = plan_timeline(before, segments, after, 49, 10, 2, pieces);
      expect_valid_plan(chained, before, segments, after, 49, 10, 2);
      for (const TimelineWindow& w : chained)
        if (pieces[w.segment] > 0) EXPECT_LE(w.end_new - w.first_new, pieces[w.segment]);
    }
  EXPECT_THROW(plan_timeline(0, {25}, 0, 49, 10, 2, {16, 16}), std::invalid_argument);  // one per segment
  EXPECT_THROW(plan_timeline(0, {25}, 0, 49, 10, 2, {-1}), std::invalid_argument);
}

TEST(Timeline, InBetweeningSeesBothSides) {
  auto plan = plan_timeline(20, {10}, 20, 49, 10, 8);
  ASSERT_EQ(plan.size(), 1u);
  EXPECT_EQ(plan[0].begin, 12);
  EXPECT_EQ(plan[0].first_new, 20);
  EXPECT_EQ(plan[0].end_new, 30);
  EXPECT_EQ(plan[0].end, 38);
}

TEST(Timeline, RefusesWhatCannotBeGenerated) {
  EXPECT_THROW(plan_timeline(0, {5}, 0, 49, 10, 8), std::invalid_argument);  // shorter than the model's minimum
  EXPECT_THROW(plan_timeline(0, {}, 0, 49, 10, 8), std::invalid_argument);
  EXPECT_THROW(plan_timeline(0, {20, 0}, 0, 49, 10, 8), std::invalid_argument);
  EXPECT_THROW(plan_timeline(-1, {20}, 0, 49, 10, 8), std::invalid_argument);
  EXPECT_NO_THROW(plan_timeline(8, {2}, 0, 49, 10, 8));  // a short continuation is fine: the window takes context
}

}  // namespace
}  // namespace moddm
