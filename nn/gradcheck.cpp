#include "nn/gradcheck.h"

#include <cmath>
#include <cstdio>
#include <cstring>

#include "nn/rng.h"

namespace nn {

std::string GradCheckResult::message() const {
  char buf[256];
  std::snprintf(buf, sizeof buf, "%s: max scaled error %.3g at input %d element %lld (analytic %.10g, numeric %.10g)", ok ? "ok" : "FAILED",
                max_error, worst_input, (long long)worst_index, analytic, numeric);
  return buf;
}

GradCheckResult grad_check(const GradFn& f, const std::vector<GradInput>& inputs, double h, double tol, uint64_t seed) {
  GradCheckResult res;
  Tape<double> tp;
  std::vector<Tensor<double>> xs;
  for (const GradInput& in : inputs) {
    Tensor<double> t = tp.leaf(in.shape, in.requires_grad);
    std::memcpy(t.data, in.values.data(), sizeof(double) * size_t(t.numel()));
    xs.push_back(t);
  }
  Tensor<double> y = f(tp, xs);
  Rng rng(seed);
  std::vector<double> w(size_t(y.numel()));
  for (double& v : w) v = rng.normal();
  tp.backward(y, w.data());
  for (const Node<double>& n : tp.nodes()) res.ops.push_back(n.op);

  // f(x) . w, evaluated tape-free on a scratch tape.
  Tape<double> scratch(size_t(1) << 20);
  scratch.set_grad_enabled(false);
  std::vector<Tensor<double>> probe;
  for (const GradInput& in : inputs) probe.push_back(Tensor<double>{nullptr, nullptr, in.shape});
  std::vector<std::vector<double>> vals;
  for (const GradInput& in : inputs) vals.push_back(in.values);
  auto objective = [&]() {
    scratch.reset();
    for (size_t i = 0; i < inputs.size(); ++i) probe[i] = scratch.constant(inputs[i].shape, vals[i].data());
    Tensor<double> out = f(scratch, probe);
    double s = 0;
    for (int64_t k = 0; k < out.numel(); ++k) s += out.data[k] * w[size_t(k)];
    return s;
  };

  for (size_t i = 0; i < inputs.size(); ++i) {
    if (!inputs[i].requires_grad) continue;
    for (int64_t k = 0; k < xs[i].numel(); ++k) {
      const double x0 = vals[i][size_t(k)];
      vals[i][size_t(k)] = x0 + h;
      const double fp = objective();
      vals[i][size_t(k)] = x0 - h;
      const double fm = objective();
      vals[i][size_t(k)] = x0;
      const double numeric = (fp - fm) / (2 * h);
      const double analytic = xs[i].grad[k];
      const double scale = std::fmax(1.0, std::fmax(std::fabs(analytic), std::fabs(numeric)));
      double err = std::fabs(analytic - numeric) / scale;
      if (std::isnan(err)) err = INFINITY;
      if (res.worst_input < 0 || err > res.max_error) {
        res.max_error = err;
        res.worst_input = int(i);
        res.worst_index = k;
        res.analytic = analytic;
        res.numeric = numeric;
      }
    }
  }
  res.ok = res.max_error <= tol;
  return res;
}

}  // namespace nn
