#include "motion/progress.h"

#include <cstdio>
#include <unistd.h>

namespace moddm {

void report_progress(const ProgressFn& progress, int64_t done, int64_t total, const std::string& status) {
  if (progress && !progress(done, total, status)) throw Cancelled();
}

std::string format_duration(double seconds) {
  if (!(seconds >= 0) || seconds > 1e7) return "--:--";
  long s = static_cast<long>(seconds + 0.5);
  char buf[32];
  if (s >= 3600) std::snprintf(buf, sizeof buf, "%ld:%02ld:%02ld", s / 3600, (s / 60) % 60, s % 60);
  else std::snprintf(buf, sizeof buf, "%ld:%02ld", s / 60, s % 60);
  return buf;
}

ProgressEstimate estimate_progress(int64_t first_done, double first_seconds, int64_t done, double seconds,
                                   int64_t total) {
  ProgressEstimate e;
  const double span = seconds - first_seconds;
  if (span > 0 && done > first_done) {
    e.rate = static_cast<double>(done - first_done) / span;
    e.eta_seconds = static_cast<double>(total - done) / e.rate;
  }
  return e;
}

ProgressBar::ProgressBar(std::string label, int64_t total)
    : label_(std::move(label)), total_(total), tty_(isatty(fileno(stderr))),
      start_(std::chrono::steady_clock::now()), last_draw_(start_ - std::chrono::seconds(1)) {}

void ProgressBar::update(int64_t done, const std::string& status) {
  last_done_ = done;
  auto now = std::chrono::steady_clock::now();
  if (now - last_draw_ < std::chrono::milliseconds(100)) return;
  last_draw_ = now;
  draw(done, status, false);
}

void ProgressBar::finish(const std::string& status) { draw(last_done_, status, true); }

ProgressFn ProgressBar::callback() {
  return [this](int64_t done, int64_t total, const std::string& status) {
    total_ = total;
    update(done, status);
    return true;
  };
}

void ProgressBar::draw(int64_t done, const std::string& status, bool final) {
  const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  const double fraction = total_ > 0 ? static_cast<double>(done) / static_cast<double>(total_) : 0.0;
  if (first_done_ < 0) {
    first_done_ = done;
    first_seconds_ = elapsed;
  }
  const ProgressEstimate estimate = estimate_progress(first_done_, first_seconds_, done, elapsed, total_);
  const int width = 30;
  const int filled = static_cast<int>(fraction * width + 0.5);
  std::string bar(filled, '#');
  bar.append(width - filled, '.');
  // Slow work (seconds per motion) reads better as s/it than as "0.0 it/s".
  char speed[32];
  if (estimate.rate > 0 && estimate.rate < 1)
    std::snprintf(speed, sizeof speed, "%.1f s/it", 1.0 / estimate.rate);
  else
    std::snprintf(speed, sizeof speed, "%.1f it/s", estimate.rate);
  char line[512];
  std::snprintf(line, sizeof line, "%s [%s] %lld/%lld %s %s %s %s", label_.c_str(), bar.c_str(),
                static_cast<long long>(done), static_cast<long long>(total_), speed,
                final ? "took" : "ETA", format_duration(final ? elapsed : estimate.eta_seconds).c_str(), status.c_str());
  if (tty_) {
    std::fprintf(stderr, "\r%s\033[K%s", line, final ? "\n" : "");
  } else {
    // Logs get a line per 10 % so that nohup output stays readable.
    const int percent = static_cast<int>(fraction * 10);
    if (!final && percent == last_percent_logged_) return;
    last_percent_logged_ = percent;
    std::fprintf(stderr, "%s\n", line);
  }
  std::fflush(stderr);
}

}  // namespace moddm
