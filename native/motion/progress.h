// Progress reporting for long work: library functions take a ProgressFn; the CLI passes a ProgressBar,
// Python a callback, Blender a report. Returning false from the callback cancels the work.
#pragma once
#include <chrono>
#include <cstdint>
#include <functional>
#include <stdexcept>
#include <string>

namespace moddm {

using ProgressFn = std::function<bool(int64_t done, int64_t total, const std::string& status)>;

// Thrown by long-running work when its ProgressFn asked to stop.
struct Cancelled : std::runtime_error {
  Cancelled() : std::runtime_error("cancelled by the user") {}
};

// Calls `progress` if set and throws Cancelled when it returns false.
void report_progress(const ProgressFn& progress, int64_t done, int64_t total, const std::string& status = {});

// A terminal progress bar: `label [#####.....] 50/100 12.3 it/s ETA 0:04 status`, redrawn at most 10 times a
// second; prints plain lines instead when stderr is not a terminal.
class ProgressBar {
 public:
  ProgressBar(std::string label, int64_t total);
  void update(int64_t done, const std::string& status = {});
  // Draws the last reported count: work stopped part-way shows where it stopped.
  void finish(const std::string& status = {});
  ProgressFn callback();

 private:
  void draw(int64_t done, const std::string& status, bool final);
  std::string label_;
  int64_t total_;
  bool tty_;
  std::chrono::steady_clock::time_point start_, last_draw_;
  int64_t first_done_ = -1;  // the first report, from which speed and ETA are measured
  double first_seconds_ = 0;
  int last_percent_logged_ = -1;
  int64_t last_done_ = 0;
};

std::string format_duration(double seconds);

// Speed and remaining time measured from the first report (first_done at first_seconds), so that work resumed
// part-way, such as a training run picked up at step 3,000 of 6,000, does not count as done in no time.
struct ProgressEstimate {
  double rate = 0;          // items per second; 0 until a second report
  double eta_seconds = -1;  // negative while unknown
};
ProgressEstimate estimate_progress(int64_t first_done, double first_seconds, int64_t done, double seconds,
                                   int64_t total);

}  // namespace moddm
