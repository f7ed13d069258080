#include "phd/model/flow.h"

#include <cmath>
#include <stdexcept>

namespace phd {

double FlowSchedule::level(int i) const {
  const double s = 1.0 - double(i) / steps;
  return shift * s / (1 + (shift - 1) * s);
}

int FlowSchedule::first_step_at_or_below(double s) const {
  for (int i = 0; i <= steps; ++i)
    if (level(i) <= s + 1e-12) return i;
  return steps;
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
  int first = 0;
  double s = 1.0;
  if (opt.start_level < 1.0) {
    if (!init || init->size() != n) throw std::invalid_argument("sampler: re-noising needs a clean cloud of the same size");
    first = opt.schedule.first_step_at_or_below(opt.start_level);
    s = opt.schedule.level(first);
    for (size_t k = 0; k < n; ++k) x[k] = float(s * eps(k) + (1 - s) * (*init)[k]);
  } else {
    for (size_t k = 0; k < n; ++k) x[k] = float(eps(k));
  }
  int calls = 0;
  for (int i = first; i < opt.schedule.steps; ++i) {
    s = opt.schedule.level(i);
    const double next = opt.schedule.level(i + 1);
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
