// phd/model/flow.h — rectified flow for the point prior (docs/method.md §4).
//
// Forward process: x_s = (1 - s) x0 + s eps, eps ~ N(0, I), s in [0, 1].
// The network predicts the flow direction v = eps - x0 (x0-preconditioned: the clean
// estimate is x0_hat = x_s - s v, and the loss is MSE(x0_hat, x0)).
// Sampling: Euler steps x <- x + (s_next - s) v over the shifted schedule
// s' = k s / (1 + (k - 1) s) of T uniform steps from 1 to 0 (k = the shift), with
// classifier-free guidance v = v_u + g (v_c - v_u) (v_u: shape zeroed). Re-noising for
// distillation starts from a clean cloud x at exactly s_start: x_s = s eps + (1 - s) x,
// then runs the steps that s_start leaves of the T-step schedule (renoise_steps), evenly
// spaced in unshifted time from s_start's down to 0 (docs/method.md §4).
#pragma once

#include <functional>
#include <vector>

#include "nn/rng.h"

namespace phd {

struct FlowSchedule {
  int steps = 5;
  double shift = 3.0;
  // Level i of the T + 1 levels, from 1 (noise) to 0 (clean).
  double level(int i) const;
  // The unshifted time u of level s (the shift's inverse: s = k u / (1 + (k - 1) u)).
  double unshifted(double s) const;
  // The steps a re-noised start at s runs: T u(s) rounded to the nearest (halves up), at
  // least 1. The shift 3, 5 steps and s = 0.75 (u = 0.5) give 3, as in the released code
  // (begin index 2 of 5); a level of the grid gives the steps the grid has left below it.
  int renoise_steps(double s) const;
  // Level i of the n-step grid from s: exactly s at i = 0, 0 at i = n, between them the
  // shifted u(s) (1 - i / n). From s = 1 with n = T it is level(i).
  double level_from(double s, int n, int i) const;
};

// v = velocity(x, s, conditional): the network's output for the points x [n values] at
// level s; conditional = false asks for the shape-free (guidance) branch.
using Velocity = std::function<void(const std::vector<float>& x, double s, bool conditional, std::vector<float>* v)>;

struct SamplerOptions {
  FlowSchedule schedule;
  double guidance = 1.5;     // g; 1 = no guidance (one network call per step)
  double start_level = 1.0;  // 1: from noise; < 1: re-noise `init` to this level
};

// Runs the sampler. init: the clean cloud to re-noise (ignored when start_level >= 1).
// Returns the clean estimate. Deterministic in rng.
// noise: the starting draws eps [n] to use instead of drawing them from rng (a batch of
// frames, each with its own stream).
std::vector<float> sample(const Velocity& velocity, size_t n, const SamplerOptions& opt, nn::Rng& rng,
                          const std::vector<float>* init = nullptr, int* network_calls = nullptr,
                          const std::vector<float>* noise = nullptr);

// Training draws: u = sigmoid(N(0, 1)) (logit-normal), then s = k u / (1 + (k - 1) u), the
// sampler's shift (k = 1: the plain logit-normal; k = 3: the levels the shifted schedule
// visits, as the authors train).
double sample_level(nn::Rng& rng, double shift = 1.0);

}  // namespace phd
