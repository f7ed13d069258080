// Rectified flow: the schedule, and the sampler with exact velocity fields whose answer
// is known (a point mass, and a Gaussian), from noise and re-noised.
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>

#include "phd/model/flow.h"

using namespace phd;

TEST_CASE("the shifted schedule runs from 1 to 0 and spends its steps near the noise", "[flow]") {
  FlowSchedule s;
  CHECK(s.level(0) == 1.0);
  CHECK(s.level(s.steps) == 0.0);
  for (int i = 0; i < s.steps; ++i) CHECK(s.level(i + 1) < s.level(i));
  CHECK(s.level(2) == Approx(0.818).margin(0.001));
  CHECK(s.level(3) == Approx(0.667).margin(0.001));
  // shift 3, 5 steps: a re-noising request of 0.75 (unshifted 0.5) starts at exactly 0.75
  // and runs 3 steps, as the released code's begin index 2 of 5 (docs/method.md §4).
  CHECK(s.unshifted(0.75) == 0.5);
  CHECK(s.renoise_steps(0.75) == 3);
  CHECK(s.level_from(0.75, 3, 0) == 0.75);
  CHECK(s.level_from(0.75, 3, 1) == Approx(0.6));
  CHECK(s.level_from(0.75, 3, 2) == Approx(0.375));
  CHECK(s.level_from(0.75, 3, 3) == 0.0);
  // From a level of the grid, the grid's own remaining levels; from 1, the whole grid bit for bit.
  for (int i = 0; i <= s.steps; ++i) {
    CHECK(s.renoise_steps(s.level(i)) == std::max(1, s.steps - i));
    CHECK(s.level_from(1.0, s.steps, i) == s.level(i));
    if (i < s.steps)
      for (int j = 0; j <= s.steps - i; ++j) CHECK(s.level_from(s.level(i), s.steps - i, j) == Approx(s.level(i + j)).margin(1e-12));
  }
  CHECK(s.renoise_steps(0.01) == 1);
  nn::Rng rng(1);
  double m = 0;
  for (int i = 0; i < 20000; ++i) m += sample_level(rng);
  CHECK(m / 20000 == Approx(0.5).margin(0.01));
  // Shifted like the sampler (k = 3): P(s > 0.9) = P(u > 0.75) = P(N > ln 3) = 13.6 %,
  // against 1.4 % unshifted (docs/method.md §4).
  int high[2] = {0, 0};
  for (int i = 0; i < 20000; ++i) {
    high[0] += sample_level(rng) > 0.9;
    high[1] += sample_level(rng, 3.0) > 0.9;
  }
  CHECK(high[0] / 20000.0 == Approx(0.014).margin(0.004));
  CHECK(high[1] / 20000.0 == Approx(0.136).margin(0.01));
}

TEST_CASE("Euler sampling with the exact velocity reaches the data", "[flow]") {
  // Data = one point mass x0: the exact velocity is (x - x0) / s, and every Euler step
  // of a straight-line flow is exact.
  const std::vector<float> x0 = {0.5f, -1.25f, 2.0f};
  Velocity exact = [&](const std::vector<float>& x, double s, bool, std::vector<float>* v) {
    for (size_t k = 0; k < x.size(); ++k) (*v)[k] = float((x[k] - x0[k]) / s);
  };
  nn::Rng rng(2);
  for (int steps : {1, 5, 20}) {
    SamplerOptions o;
    o.schedule.steps = steps;
    o.guidance = 1.0;
    int calls = 0;
    const std::vector<float> y = sample(exact, 3, o, rng, nullptr, &calls);
    CHECK(calls == steps);
    for (int k = 0; k < 3; ++k) CHECK(y[size_t(k)] == Approx(x0[size_t(k)]).margin(1e-5));
  }
  // Re-noised from a nearby cloud at 0.75: the network sees exactly 0.75, then 0.6 and
  // 0.375 (3 steps), and the first input is 0.75 eps + 0.25 init.
  SamplerOptions o;
  o.start_level = 0.75;
  int calls = 0;
  std::vector<double> seen;
  std::vector<float> first;
  Velocity recording = [&](const std::vector<float>& x, double s, bool c, std::vector<float>* v) {
    if (c) seen.push_back(s);
    if (first.empty()) first = x;
    exact(x, s, c, v);
  };
  const std::vector<float> init = {0.4f, -1.0f, 2.1f}, noise = {0.3f, -0.7f, 1.1f};
  const std::vector<float> y = sample(recording, 3, o, rng, &init, &calls, &noise);
  CHECK(calls == 3 * 2);  // three steps, guidance doubles the calls
  REQUIRE(seen.size() == 3);
  CHECK(seen[0] == 0.75);
  CHECK(seen[1] == Approx(0.6));
  CHECK(seen[2] == Approx(0.375));
  for (int k = 0; k < 3; ++k) CHECK(first[size_t(k)] == float(0.75 * noise[size_t(k)] + 0.25 * init[size_t(k)]));
  for (int k = 0; k < 3; ++k) CHECK(y[size_t(k)] == Approx(x0[size_t(k)]).margin(1e-4));
}

TEST_CASE("re-noised sampling of a Gaussian from exactly the requested level", "[flow]") {
  // Data N(mu, tau^2): a clean cloud drawn from it, re-noised at s and denoised with the
  // exact velocity, is again N(mu, tau^2) (the flow maps the marginal at s to the data),
  // up to the Euler error of the remaining steps; starting at the requested s matters.
  const double mu = -0.5, tau = 0.4;
  Velocity exact = [&](const std::vector<float>& x, double s, bool, std::vector<float>* v) {
    for (size_t k = 0; k < x.size(); ++k) {
      const double var = (1 - s) * (1 - s) * tau * tau + s * s;
      const double e = mu + (1 - s) * tau * tau * (x[k] - (1 - s) * mu) / var;
      (*v)[k] = float((x[k] - e) / s);
    }
  };
  nn::Rng rng(5);
  std::vector<float> init(20000);
  for (float& a : init) a = float(mu + tau * rng.normal());
  for (double start : {0.75, 0.5, 0.3}) {
    SamplerOptions o;
    o.guidance = 1.0;
    o.start_level = start;
    o.schedule.steps = 40;
    o.schedule.shift = 1.0;  // even steps: the Euler error near 0 stays small
    int calls = 0;
    const std::vector<float> y = sample(exact, init.size(), o, rng, &init, &calls);
    CHECK(calls == o.schedule.renoise_steps(start));
    double m = 0, v = 0;
    for (float a : y) m += a;
    m /= double(y.size());
    for (float a : y) v += (a - m) * (a - m);
    const double sd = std::sqrt(v / double(y.size()));
    INFO("start " << start << ": mean " << m << " sd " << sd);
    CHECK(std::abs(m - mu) < 0.02);
    CHECK(std::abs(sd - tau) < 0.02);
  }
}

TEST_CASE("sampling a Gaussian: more steps, smaller error", "[flow]") {
  // Data N(mu, tau^2) per coordinate. The exact velocity of the straight flow is
  // v(x, s) = (x - E[x0 | x_s = x]) / s, with the Gaussian posterior mean
  // E[x0 | x] = mu + (1 - s) tau^2 (x - (1 - s) mu) / ((1 - s)^2 tau^2 + s^2).
  const double mu = 1.5, tau = 0.3;
  Velocity exact = [&](const std::vector<float>& x, double s, bool, std::vector<float>* v) {
    for (size_t k = 0; k < x.size(); ++k) {
      const double var = (1 - s) * (1 - s) * tau * tau + s * s;
      const double e = mu + (1 - s) * tau * tau * (x[k] - (1 - s) * mu) / var;
      (*v)[k] = float((x[k] - e) / s);
    }
  };
  double prev = 1e9;
  for (int steps : {1, 3, 10, 40}) {
    nn::Rng rng(3);
    SamplerOptions o;
    o.schedule.steps = steps;
    o.schedule.shift = 1.0;
    o.guidance = 1.0;
    const std::vector<float> y = sample(exact, 20000, o, rng);
    double m = 0, v = 0;
    for (float a : y) m += a;
    m /= double(y.size());
    for (float a : y) v += (a - m) * (a - m);
    const double sd = std::sqrt(v / double(y.size()));
    const double err = std::abs(m - mu) + std::abs(sd - tau);
    INFO(steps << " steps: mean " << m << " sd " << sd);
    CHECK(err <= prev + 1e-3);
    prev = err;
  }
  CHECK(prev < 0.02);
}
