// nn/gradcheck.h — finite-difference gradient checks in double precision.
//
// For f: inputs -> output, draws a fixed random cotangent w (one per output element)
// and compares the tape's vector-Jacobian product (the gradient of sum(w * f)) with
// central differences (f(x + h) - f(x - h)) / 2h, element by element. An element
// passes when |analytic - numeric| <= tol * max(1, |analytic|, |numeric|).
#pragma once

#include <functional>
#include <string>
#include <vector>

#include "nn/tape.h"

namespace nn {

using GradFn = std::function<Tensor<double>(Tape<double>&, const std::vector<Tensor<double>>&)>;

struct GradInput {
  Shape shape;
  std::vector<double> values;
  bool requires_grad = true;
};

struct GradCheckResult {
  bool ok = false;
  double max_error = 0;  // the largest scaled error over every checked element
  int worst_input = -1;
  int64_t worst_index = -1;
  double analytic = 0, numeric = 0;  // at the worst element
  std::vector<const OpDef*> ops;     // the ops the tape recorded
  std::string message() const;
};

GradCheckResult grad_check(const GradFn& f, const std::vector<GradInput>& inputs, double h = 1e-6, double tol = 1e-6, uint64_t seed = 1);

}  // namespace nn
