// nn/progress.h — the project's one progress display, on stderr.
//
// On a terminal: one line redrawn in place, "label [#####.....]  45%  120/240  12.3/s
// ETA 0:10". Elsewhere (logs, CI): a line at most every 5 seconds, and finish()'s at the end.
// A caller-supplied note (e.g. "loss 0.123") is appended.
#pragma once

#include <chrono>
#include <string>

namespace nn {

class ProgressBar {
 public:
  ProgressBar(std::string label, long total, std::string unit = "");
  ~ProgressBar();
  void update(long done, const std::string& note = "");
  void finish(const std::string& note = "");  // prints the final line once (with the last update's note if none)
  double elapsed() const;

 private:
  std::string label_, unit_, note_;
  long total_, done_ = 0;
  bool tty_, finished_ = false;
  std::chrono::steady_clock::time_point start_, last_;
  void draw(const std::string& note, bool final);
};

}  // namespace nn
