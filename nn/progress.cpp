#include "nn/progress.h"

#include <cstdio>

#include <unistd.h>

namespace nn {

ProgressBar::ProgressBar(std::string label, long total, std::string unit)
    : label_(std::move(label)), unit_(std::move(unit)), total_(total), tty_(isatty(2) != 0) {
  start_ = last_ = std::chrono::steady_clock::now();
}

ProgressBar::~ProgressBar() {
  if (!finished_ && done_ > 0 && tty_) std::fputc('\n', stderr);
}

double ProgressBar::elapsed() const { return std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count(); }

void ProgressBar::update(long done, const std::string& note) {
  done_ = done;
  note_ = note;
  // Off a terminal the end's line is finish()'s: drawing it here too printed the end twice.
  if (!tty_ && done >= total_) return;
  const auto now = std::chrono::steady_clock::now();
  const double since = std::chrono::duration<double>(now - last_).count();
  if (since < (tty_ ? 0.1 : 5.0) && done < total_) return;
  last_ = now;
  draw(note, false);
}

void ProgressBar::finish(const std::string& note) {
  if (finished_) return;
  finished_ = true;
  draw(note.empty() ? note_ : note, true);
}

void ProgressBar::draw(const std::string& note, bool final) {
  const double t = elapsed();
  const double rate = t > 0 ? done_ / t : 0;
  const double frac = total_ > 0 ? double(done_) / double(total_) : 1.0;
  char eta[32] = "";
  if (!final && rate > 0 && total_ > done_) {
    const long s = long((total_ - done_) / rate + 0.5);
    std::snprintf(eta, sizeof eta, " ETA %ld:%02ld", s / 60, s % 60);
  } else if (final) {
    std::snprintf(eta, sizeof eta, " in %.1fs", t);
  }
  char bar[26];
  const int fill = int(frac * 24 + 0.5);
  for (int i = 0; i < 24; ++i) bar[i] = i < fill ? '#' : '.';
  bar[24] = 0;
  std::fprintf(stderr, "%s%s [%s] %3.0f%% %ld/%ld %.1f%s/s%s%s%s%s", tty_ ? "\r\033[K" : "", label_.c_str(), bar, frac * 100, done_, total_,
               rate, unit_.empty() ? "" : (" " + unit_).c_str(), eta, note.empty() ? "" : "  ", note.c_str(), (!tty_ || final) ? "\n" : "");
  std::fflush(stderr);
}

}  // namespace nn
