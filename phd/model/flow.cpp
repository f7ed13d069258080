#include "phd/model/flow.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace phd {

double FlowSchedule::level(int i) const {
  const double s = 1.0 - double(i) / steps;
  return shift * s / (1 + (shift - 1) * s);
}

double FlowSchedule::unshifted(double s) const { return s / (shift - (shift - 1) * s); }

int FlowSchedule::renoise_steps(double s) const {
  const int n = int(std::floor(steps * unshifted(s) + 0.5 + 1e-9));
  return std::max(1, std::min(steps, n));
}

double FlowSchedule::level_from(double s, int n, int i) const {
  if (i <= 0) return s;
  if (i >= n) return 0.0;
  const double u = unshifted(s) * (1.0 - double(i) / n);
  return shift * u / (1 + (shift - 1) * u);
}

double sample_level(nn::Rng& rng, double shift) {
  const double u = 1.0 / (1.0 + std::exp(-rng.normal()));
  return shift == 1.0 ? u : shift * u / (1 + (shift - 1) * u);
}

std::vector<float> sample(const Velocity& velocity, size_t n, const SamplerOptions& opt, nn::Rng& rng, const std::vector<float>* init,
                          int* network_calls, const std::vector<float>* noise) {
  if (opt.schedule.steps < 1) throw std::invalid_argument("sampler: at least one step");
  if (noise && noise->size() != n) throw std::invalid_argument("sampler: the given noise has the wrong size");
  auto eps = [&](size_t k) { return noise ? double((*noise)[k]) : rng.normal(); };
  std::vector<float> x(n), v(n), vu(n);
  // From noise: the T levels of the schedule. Re-noised: exactly start_level, then the
  // steps it leaves (FlowSchedule::renoise_steps) on their own grid.
  const bool renoise = opt.start_level < 1.0;
  const int steps = renoise ? opt.schedule.renoise_steps(opt.start_level) : opt.schedule.steps;
  auto level = [&](int i) { return renoise ? opt.schedule.level_from(opt.start_level, steps, i) : opt.schedule.level(i); };
  if (renoise) {
    if (!init || init->size() != n) throw std::invalid_argument("sampler: re-noising needs a clean cloud of the same size");
    if (!(opt.start_level > 0)) throw std::invalid_argument("sampler: the re-noise level must be in (0, 1]");
    const double s = level(0);
    for (size_t k = 0; k < n; ++k) x[k] = float(s * eps(k) + (1 - s) * (*init)[k]);
  } else {
    for (size_t k = 0; k < n; ++k) x[k] = float(eps(k));
  }
  int calls = 0;
  for (int i = 0; i < steps; ++i) {
    const double s = level(i);
    const double next = level(i + 1);
    velocity(x, s, true, &v);
    ++calls;
    if (opt.guidance != 1.0) {
      velocity(x, s, false, &vu);
      ++calls;
      for (size_t k = 0; k < n; ++k) v[k] = float(vu[k] + opt.guidance * (v[k] - vu[k]));
    }
    for (size_t k = 0; k < n; ++k) x[k] += float((next - s) * v[k]);
  }
  if (network_calls) *network_calls = calls;
  return x;
}

}  // namespace phd
