#include <gtest/gtest.h>

#include "motion/progress.h"

namespace moddm {
namespace {

TEST(Progress, ResumedWorkIsTimedFromItsFirstReport) {
  // Picked up at step 3,000 of 6,000; 10 steps in the 10 s since then: 1 step/s, 2,990 s to go.
  const ProgressEstimate e = estimate_progress(3000, 0.5, 3010, 10.5, 6000);
  EXPECT_DOUBLE_EQ(e.rate, 1.0);
  EXPECT_DOUBLE_EQ(e.eta_seconds, 2990.0);
}

TEST(Progress, NoEstimateBeforeASecondReport) {
  const ProgressEstimate e = estimate_progress(3000, 0.5, 3000, 0.5, 6000);
  EXPECT_EQ(e.rate, 0.0);
  EXPECT_LT(e.eta_seconds, 0.0);
  EXPECT_EQ(format_duration(e.eta_seconds), "--:--");
}

TEST(Progress, CancellingCallbackThrowsCancelled) {
  const ProgressFn stop = [](int64_t, int64_t, const std::string&) { return false; };
  EXPECT_THROW(report_progress(stop, 1, 2), Cancelled);
  EXPECT_NO_THROW(report_progress(ProgressFn{}, 1, 2));
}

TEST(Progress, BarOfWorkStoppedPartWayEndsWhereItStopped) {
  ProgressBar bar("train", 3000);
  testing::internal::CaptureStderr();
  bar.update(97);
  bar.finish("interrupted");
  const std::string out = testing::internal::GetCapturedStderr();
  EXPECT_NE(out.find("97/3000"), std::string::npos) << out;
  EXPECT_EQ(out.find("3000/3000"), std::string::npos) << out;
}

}  // namespace
}  // namespace moddm
