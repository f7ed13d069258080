// The benchmark programme (make bench): one binary, one section per library.
#pragma once

#include <algorithm>
#include <chrono>
#include <functional>
#include <vector>

#include "phd/model/pointdit.h"

namespace bench {

// Median wall time of f over at least `reps` runs and at least min_total seconds.
inline double median_seconds(const std::function<void()>& f, int reps, double min_total = 0.5) {
  std::vector<double> t;
  double total = 0;
  f();  // warm-up
  while (int(t.size()) < reps || (total < min_total && t.size() < 1000)) {
    const auto t0 = std::chrono::steady_clock::now();
    f();
    const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    t.push_back(s);
    total += s;
  }
  std::sort(t.begin(), t.end());
  return t[t.size() / 2];
}

// The shipped weights' network configuration (weights/pointdit.safetensors' metadata), which
// the benches of PointDiT, phd_train's step and the PyTorch baseline measure.
phd::PointDiTConfig shipped_config();

void run_nn();
void run_body();
void run_synth();
void run_pointdit();
void run_train();
// Seconds per phd_train step at the shipped configuration (bench_train.cpp); -1 without the
// shipped pose dataset. validation_seconds: one validation round's, when not null.
double train_step_seconds(int micro_batches, int steps, double* validation_seconds = nullptr, bool print = false);
void run_fitter();
void run_sequence();
void run_summary();
void run_video();  // not in "all": minutes of work and gigabytes of overlays

}  // namespace bench
