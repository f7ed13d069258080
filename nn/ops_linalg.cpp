// nn/ops_linalg.cpp — matmul and linear, the GEMM ops.
#include "nn/ops.h"

#include <algorithm>

#include "nn/kernels.h"
#include "nn/ops_internal.h"
#include "nn/parallel.h"

namespace nn {

using internal::fail;
using internal::gemm_any;
using internal::Recorder;

// ---------------------------------------------------------------------------
// matmul: a [..., M, K] · b [..., K, N]; iarg = {ta, tb}

template <typename T>
static void matmul_backward(Tape<T>& tp, const Node<T>& n) {
  const Tensor<T>& a = n.in[0];
  const Tensor<T>& b = n.in[1];
  const bool ta = n.iarg[0], tb = n.iarg[1];
  const int M = ta ? a.dim(-1) : a.dim(-2), K = ta ? a.dim(-2) : a.dim(-1);
  const int N = tb ? b.dim(-2) : b.dim(-1);
  const bool shared_b = b.ndim() == 2;
  const int64_t batch = a.numel() / (int64_t(M) * K);
  const int lda = ta ? M : K, ldb = tb ? K : N;
  const T* g = n.out.grad;
  const bool ref = tp.reference_kernels;
  if (a.grad) {
    parallel_for(batch, [&](int64_t i) {
      const T* bi = b.data + (shared_b ? 0 : i * K * N);
      T* gai = a.grad + i * M * K;
      const T* gi = g + i * M * N;
      if (!ta)  // dA [M,K] += G op(B)^T
        gemm_any<T>(ref, false, !tb, M, K, N, gi, N, bi, ldb, T(1), gai, K);
      else  // dA [K,M] += op(B) G^T
        gemm_any<T>(ref, tb, true, K, M, N, bi, ldb, gi, N, T(1), gai, M);
    });
  }
  if (b.grad) {
    auto one = [&](int64_t i) {
      const T* ai = a.data + i * M * K;
      T* gbi = b.grad + (shared_b ? 0 : i * K * N);
      const T* gi = g + i * M * N;
      if (!tb)  // dB [K,N] += op(A)^T G
        gemm_any<T>(ref, !ta, false, K, N, M, ai, lda, gi, N, T(1), gbi, N);
      else  // dB [N,K] += G^T op(A)
        gemm_any<T>(ref, true, ta, N, K, M, gi, N, ai, lda, T(1), gbi, K);
    };
    if (shared_b)  // every batch element adds into the same dB: in order, one at a time
      for (int64_t i = 0; i < batch; ++i) one(i);
    else
      parallel_for(batch, one);
  }
}

NN_OP(op_matmul, "matmul", matmul_backward);

template <typename T>
Tensor<T> matmul(Tape<T>& tp, const Tensor<T>& a, const Tensor<T>& b, bool ta, bool tb) {
  if (a.ndim() < 2 || b.ndim() < 2) fail("matmul", "inputs need 2 or more dims, got " + a.shape.str() + " and " + b.shape.str());
  const int M = ta ? a.dim(-1) : a.dim(-2), K = ta ? a.dim(-2) : a.dim(-1);
  const int Kb = tb ? b.dim(-1) : b.dim(-2), N = tb ? b.dim(-2) : b.dim(-1);
  if (K != Kb) fail("matmul", "inner dims differ: " + a.shape.str() + " and " + b.shape.str());
  const bool shared_b = b.ndim() == 2;
  if (!shared_b) {
    if (b.ndim() != a.ndim()) fail("matmul", "batch dims differ: " + a.shape.str() + " and " + b.shape.str());
    for (int i = 0; i < a.ndim() - 2; ++i)
      if (a.dim(i) != b.dim(i)) fail("matmul", "batch dims differ: " + a.shape.str() + " and " + b.shape.str());
  }
  Shape os = a.shape;
  os.dim(-2) = M;
  os.dim(-1) = N;
  const int64_t batch = a.numel() / (int64_t(M) * K);
  Recorder<T> r(tp, op_matmul, {a, b});
  r.node().iarg[0] = ta;
  r.node().iarg[1] = tb;
  Tensor<T> y = r.output(os);
  const int lda = ta ? M : K, ldb = tb ? K : N;
  const bool ref = tp.reference_kernels;
  parallel_for(batch, [&](int64_t i) {
    gemm_any<T>(ref, ta, tb, M, N, K, a.data + i * M * K, lda, b.data + (shared_b ? 0 : i * K * N), ldb, T(0), y.data + i * M * N, N);
  });
  return r.finish(2.0 * batch * M * N * K);
}

// ---------------------------------------------------------------------------
// linear: x [..., in] · W[out, in]^T + bias[out]

// gb[j] += the sum over the rows of g [rows, out] of column j, in double, the rows in order.
// The rows are read in order and a block of columns summed at once (a column at a time
// would read every row's cache line once per column); each column's sum is the same
// sequence of additions either way.
template <typename T>
static void bias_backward(Tape<T>& tp, const T* g, int rows, int out, T* gb) {
  constexpr int kCols = 64;
  const Arena::Mark m = tp.arena().mark();
  double* acc = tp.arena().template alloc<double>(out);
  parallel_for((out + kCols - 1) / kCols,
               [&](int64_t b) {
                 const int j0 = int(b) * kCols, j1 = std::min(out, j0 + kCols);
                 double* a = acc + j0;
                 for (int j = 0; j < j1 - j0; ++j) a[j] = 0;
                 for (int i = 0; i < rows; ++i) {
                   const T* gr = g + int64_t(i) * out + j0;
#pragma omp simd
                   for (int j = 0; j < j1 - j0; ++j) a[j] += double(gr[j]);
                 }
                 for (int j = j0; j < j1; ++j) gb[j] += T(acc[j]);
               },
               int64_t(rows) * out >= (1 << 16) ? 2 : out);
  tp.arena().rewind(m);
}

template <typename T>
static void linear_backward(Tape<T>& tp, const Node<T>& n) {
  const Tensor<T>& x = n.in[0];
  const Tensor<T>& W = n.in[1];
  const int in = W.dim(1), out = W.dim(0);
  int64_t leading = 1;  // the rows (no division: in may be 0)
  for (int d = 0; d + 1 < x.ndim(); ++d) leading *= x.dim(d);
  const int rows = int(leading);
  const T* g = n.out.grad;
  const bool ref = tp.reference_kernels;
  if (x.grad) gemm_any<T>(ref, false, false, rows, in, out, g, out, W.data, in, (n.fresh & 1u) ? T(0) : T(1), x.grad, in);
  if (W.grad) gemm_any<T>(ref, true, false, out, in, rows, g, out, x.data, in, T(1), W.grad, in);
  if (n.n_in > 2 && n.in[2].grad) bias_backward(tp, g, rows, out, n.in[2].grad);
}

NN_OP_ASSIGNING(op_linear, "linear", linear_backward, 1u);  // dX: the whole of x's gradient

template <typename T>
Tensor<T> linear(Tape<T>& tp, const Tensor<T>& x, const Tensor<T>& W, const typename NonDeduced<Tensor<T>>::type* bias) {
  if (W.ndim() != 2) fail("linear", "weight must be [out, in], got " + W.shape.str());
  const int in = W.dim(1), out = W.dim(0);
  if (x.ndim() < 1 || x.dim(-1) != in) fail("linear", "input " + x.shape.str() + " does not match weight " + W.shape.str());
  if (bias && (bias->ndim() != 1 || bias->dim(0) != out))
    fail("linear", "bias " + bias->shape.str() + " does not match weight " + W.shape.str());
  int64_t rows = 1;  // the leading dimensions (no division: in may be 0, a layer of no inputs)
  for (int d = 0; d + 1 < x.ndim(); ++d) rows *= x.dim(d);
  Shape os = x.shape;
  os.dim(-1) = out;
  Recorder<T> r = bias ? Recorder<T>(tp, op_linear, {x, W, *bias}) : Recorder<T>(tp, op_linear, {x, W});
  Tensor<T> y = r.output(os);
  if (bias && !tp.reference_kernels) {
    gemm_bias<T>(false, true, int(rows), out, in, x.data, in, W.data, in, bias->data, y.data, out);
    return r.finish(2.0 * rows * in * out);
  }
  gemm_any<T>(tp.reference_kernels, false, true, int(rows), out, in, x.data, in, W.data, in, T(0), y.data, out);
  if (bias) {
    const T* bv = bias->data;
    parallel_for(
        rows,
        [&](int64_t i) {
          T* yr = y.data + i * out;
          for (int j = 0; j < out; ++j) yr[j] += bv[j];
        },
        64);
  }
  return r.finish(2.0 * rows * in * out);
}

// ---------------------------------------------------------------------------

#define NN_LINALG_OPS(T)                                                               \
  template Tensor<T> matmul(Tape<T>&, const Tensor<T>&, const Tensor<T>&, bool, bool); \
  template Tensor<T> linear(Tape<T>&, const Tensor<T>&, const Tensor<T>&, const Tensor<T>*);
NN_LINALG_OPS(float)
NN_LINALG_OPS(double)
#undef NN_LINALG_OPS

}  // namespace nn
