// nn/ops_attention.cpp — multi-head self-attention as one op (the kernels are in nn/kernels.h).
#include "nn/ops.h"

#include <algorithm>
#include <string>

#include "nn/kernels.h"
#include "nn/ops_internal.h"

namespace nn {

using internal::fail;
using internal::Recorder;

// ---------------------------------------------------------------------------
// attention: qkv [B, N, 3D] -> [B, N, D]; iarg = {heads}; saved = P [B, H, N, N]

template <typename T>
static void attention_backward_node(Tape<T>& tp, const Node<T>& n) {
  const Tensor<T>& qkv = n.in[0];
  if (!qkv.grad) return;
  const int B = qkv.dim(0), N = qkv.dim(1), D = qkv.dim(2) / 3, H = n.iarg[0];
  const bool fresh = n.fresh & 1u;  // qkv's gradient assigned, not added to (nn/tape.h)
  if (!tp.reference_kernels) return attention_backward(qkv.data, n.saved, n.out.grad, qkv.grad, B, N, D, H, !fresh);
  if (fresh) std::fill(qkv.grad, qkv.grad + qkv.numel(), T(0));
  attention_backward_reference(qkv.data, n.saved, n.out.grad, qkv.grad, tp.arena().template alloc<T>(int64_t(B) * H * N * N), B, N, D, H);
}

NN_OP_ASSIGNING(op_attention, "attention", attention_backward_node, 1u);  // every element of dqkv

template <typename T>
Tensor<T> attention(Tape<T>& tp, const Tensor<T>& qkv, int heads) {
  if (qkv.ndim() != 3 || qkv.dim(2) % 3 != 0) fail("attention", "qkv must be [B, N, 3D], got " + qkv.shape.str());
  const int B = qkv.dim(0), N = qkv.dim(1), D = qkv.dim(2) / 3;
  if (heads <= 0 || D % heads != 0)
    fail("attention", "width " + std::to_string(D) + " is not divisible by " + std::to_string(heads) + " heads");
  Recorder<T> r(tp, op_attention, {qkv});
  r.node().iarg[0] = heads;
  Tensor<T> y = r.output(Shape{B, N, D});
  // P is needed by backward; without a tape it is per-call scratch.
  T* P = tp.arena().template alloc<T>(int64_t(B) * heads * N * N);
  r.node().saved = P;
  if (tp.reference_kernels)
    attention_forward_reference(qkv.data, y.data, P, B, N, D, heads);
  else
    attention_forward(qkv.data, y.data, P, B, N, D, heads);
  return r.finish(4.0 * B * double(N) * N * D + 5.0 * B * heads * double(N) * N);
}

// ---------------------------------------------------------------------------

#define NN_ATTENTION_OPS(T) template Tensor<T> attention(Tape<T>&, const Tensor<T>&, int);
NN_ATTENTION_OPS(float)
NN_ATTENTION_OPS(double)
#undef NN_ATTENTION_OPS

}  // namespace nn
