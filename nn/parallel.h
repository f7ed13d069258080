// nn/parallel.h — the only place OpenMP is spelled out.
//
// Determinism rule of the project: in every parallel loop each output element has
// exactly one writer, and reductions are cut into chunks of a fixed size (not a
// per-thread share), summed in a fixed order. Results are then bit-identical for any
// thread count, and with OMP=0.
#pragma once

#include <cstdint>
#include <vector>

#ifdef _OPENMP
#include <omp.h>
#endif

namespace nn {

// Runs f(i) for i in [0, n); in parallel when n >= min_parallel.
template <class F>
inline void parallel_for(int64_t n, F&& f, int64_t min_parallel = 2) {
  (void)min_parallel;  // unused without OpenMP
#ifdef _OPENMP
  // Small loops, one thread, or already inside a parallel region: a plain loop (entering
  // an OpenMP region costs microseconds even when it runs serially).
  if (n >= min_parallel && omp_get_max_threads() > 1 && !omp_in_parallel()) {
#pragma omp parallel for schedule(static)
    for (int64_t i = 0; i < n; ++i) f(i);
    return;
  }
#endif
  for (int64_t i = 0; i < n; ++i) f(i);
}

inline int max_threads() {
#ifdef _OPENMP
  return omp_get_max_threads();
#else
  return 1;
#endif
}

// Sets the thread count of later parallel loops (ignored without OpenMP).
inline void set_threads(int n) {
#ifdef _OPENMP
  omp_set_num_threads(n);
#else
  (void)n;
#endif
}

// Limits the thread count of the parallel loops run by this thread for its lifetime: for
// work made of many small loops (one frame's SHAPify), where waking a second thread per
// loop costs more than it saves.
class ThreadLimit {
 public:
  explicit ThreadLimit(int n) : prev_(max_threads()) {
    if (n < prev_) set_threads(n);
  }
  ~ThreadLimit() { set_threads(prev_); }
  ThreadLimit(const ThreadLimit&) = delete;
  ThreadLimit& operator=(const ThreadLimit&) = delete;

 private:
  int prev_;
};

inline bool in_parallel() {
#ifdef _OPENMP
  return omp_in_parallel() != 0;
#else
  return false;
#endif
}

// Deterministic sum of term(i) over [0, n) in double: fixed chunks of kChunk terms,
// each chunk summed in order, chunk sums added in order.
template <class F>
inline double det_sum(int64_t n, F&& term) {
  constexpr int64_t kChunk = 4096;
  const int64_t chunks = (n + kChunk - 1) / kChunk;
  if (chunks <= 1) {
    double s = 0;
    for (int64_t i = 0; i < n; ++i) s += term(i);
    return s;
  }
  std::vector<double> partial(size_t(chunks), 0.0);
  parallel_for(chunks, [&](int64_t c) {
    double s = 0;
    const int64_t end = (c + 1) * kChunk < n ? (c + 1) * kChunk : n;
    for (int64_t i = c * kChunk; i < end; ++i) s += term(i);
    partial[size_t(c)] = s;
  });
  double s = 0;
  for (double v : partial) s += v;
  return s;
}

}  // namespace nn
