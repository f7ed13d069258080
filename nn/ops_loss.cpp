// nn/ops_loss.cpp — the losses: mse_loss and l1_loss.
#include "nn/ops.h"

#include <cmath>

#include "nn/kernels.h"
#include "nn/ops_internal.h"
#include "nn/parallel.h"

namespace nn {

using internal::fail;
using internal::kGrain;
using internal::Recorder;

// ---------------------------------------------------------------------------
// mse_loss, l1_loss: mean over all elements of (a-b)^2 or |a-b| -> [1]

namespace {
template <bool Mse, typename T>
void elementwise_loss_backward(Tape<T>&, const Node<T>& n) {
  const Tensor<T>& a = n.in[0];
  const Tensor<T>& b = n.in[1];
  const int64_t cnt = a.numel();
  const T g = n.out.grad[0] / T(cnt);
  auto dfa = [&](int64_t i) {
    const T d = a.data[i] - b.data[i];
    return Mse ? T(2) * g * d : g * T((d > 0) - (d < 0));
  };
  if (a.grad)
    parallel_for(
        cnt, [&](int64_t i) { a.grad[i] += dfa(i); }, kGrain);
  if (b.grad)
    parallel_for(
        cnt, [&](int64_t i) { b.grad[i] -= dfa(i); }, kGrain);
}

NN_OP(op_mse_loss, "mse_loss", elementwise_loss_backward<true>);
NN_OP(op_l1_loss, "l1_loss", elementwise_loss_backward<false>);

template <bool Mse, typename T>
Tensor<T> elementwise_loss(Tape<T>& tp, const OpDef& op, const Tensor<T>& a, const Tensor<T>& b) {
  if (a.shape != b.shape) fail(op.name, "shapes differ: " + a.shape.str() + " and " + b.shape.str());
  Recorder<T> r(tp, op, {a, b});
  Tensor<T> y = r.output(Shape{1});
  const T* A = a.data;
  const T* B = b.data;
  const int64_t n = a.numel();
  const double s = Mse ? det_sum(n,
                                 [&](int64_t i) {
                                   const double d = double(A[i]) - double(B[i]);
                                   return d * d;
                                 })
                       : det_sum(n, [&](int64_t i) { return std::abs(double(A[i]) - double(B[i])); });
  y.data[0] = T(s / double(n));
  return r.finish(3.0 * double(n));
}
}  // namespace

template <typename T>
Tensor<T> mse_loss(Tape<T>& tp, const Tensor<T>& a, const Tensor<T>& b) {
  return elementwise_loss<true>(tp, op_mse_loss, a, b);
}
template <typename T>
Tensor<T> l1_loss(Tape<T>& tp, const Tensor<T>& a, const Tensor<T>& b) {
  return elementwise_loss<false>(tp, op_l1_loss, a, b);
}

// ---------------------------------------------------------------------------

#define NN_LOSS_OPS(T)                                                       \
  template Tensor<T> mse_loss(Tape<T>&, const Tensor<T>&, const Tensor<T>&); \
  template Tensor<T> l1_loss(Tape<T>&, const Tensor<T>&, const Tensor<T>&);
NN_LOSS_OPS(float)
NN_LOSS_OPS(double)
#undef NN_LOSS_OPS

}  // namespace nn
