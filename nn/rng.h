// nn/rng.h — explicit random-number state.
//
// Generator: xoshiro256** (Blackman & Vigna, 2018), 256-bit state, seeded by
// running splitmix64 on the 64-bit seed. Every consumer owns its Rng; nothing global.
// Draws:
//   next_u64()        uniform 64-bit integer
//   uniform()         double in [0, 1) from the top 53 bits
//   uniform(lo, hi)   double in [lo, hi)
//   normal()          standard normal, Box–Muller (the second value of a pair is kept)
//   below(n)          integer in [0, n), unbiased (Lemire's multiply-and-reject)
// The same seed gives the same sequence on every platform and thread count.
#pragma once

#include <cstdint>

namespace nn {

class Rng {
 public:
  explicit Rng(uint64_t seed = 0x5eed) { seed_with(seed); }
  void seed_with(uint64_t seed);

  uint64_t next_u64();
  double uniform() { return double(next_u64() >> 11) * 0x1.0p-53; }
  double uniform(double lo, double hi) { return lo + (hi - lo) * uniform(); }
  double normal();
  double normal(double mean, double stddev) { return mean + stddev * normal(); }
  uint64_t below(uint64_t n);
  // A child generator whose stream is independent of this one (for per-frame or
  // per-sample streams): seeded from this generator's next output and `stream`.
  Rng split(uint64_t stream);

  struct State {
    uint64_t s[4];
    bool has_spare;
    double spare;
  };
  State state() const { return {{s_[0], s_[1], s_[2], s_[3]}, has_spare_, spare_}; }
  void set_state(const State& st);

 private:
  uint64_t s_[4];
  bool has_spare_ = false;
  double spare_ = 0.0;
};

}  // namespace nn
