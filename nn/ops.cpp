// nn/ops.cpp — forward and backward of every op, side by side.
#include "nn/ops.h"

#include <chrono>
#include <cmath>
#include <cstring>
#include <stdexcept>
#include <string>
#include <type_traits>

#include "nn/kernels.h"
#include "nn/ops_internal.h"
#include "nn/parallel.h"
#include "nn/simd_avx2.h"

namespace nn {

using internal::Recorder;
using internal::fail;
using internal::gemm_any;
using internal::kGrain;

// ---------------------------------------------------------------------------
// matmul: a [..., M, K] · b [..., K, N]; iarg = {ta, tb}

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
  Recorder<T> r(tp, Op::Matmul, {a, b});
  r.node().iarg[0] = ta;
  r.node().iarg[1] = tb;
  Tensor<T> y = r.output(os);
  const int lda = ta ? M : K, ldb = tb ? K : N;
  const bool ref = tp.reference_kernels;
  parallel_for(batch, [&](int64_t i) {
    gemm_any<T>(ref, ta, tb, M, N, K, a.data + i * M * K, lda, b.data + (shared_b ? 0 : i * K * N),
                ldb, T(0), y.data + i * M * N, N);
  });
  return r.finish(2.0 * batch * M * N * K);
}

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
      else      // dA [K,M] += op(B) G^T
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
      else      // dB [N,K] += G^T op(A)
        gemm_any<T>(ref, true, ta, N, K, M, gi, N, ai, lda, T(1), gbi, K);
    };
    if (shared_b)  // every batch element adds into the same dB: in order, one at a time
      for (int64_t i = 0; i < batch; ++i) one(i);
    else
      parallel_for(batch, one);
  }
}

// ---------------------------------------------------------------------------
// linear: x [..., in] · W[out, in]^T + bias[out]

template <typename T>
Tensor<T> linear(Tape<T>& tp, const Tensor<T>& x, const Tensor<T>& W,
                 const typename NonDeduced<Tensor<T>>::type* bias) {
  if (W.ndim() != 2) fail("linear", "weight must be [out, in], got " + W.shape.str());
  const int in = W.dim(1), out = W.dim(0);
  if (x.ndim() < 1 || x.dim(-1) != in) fail("linear", "input " + x.shape.str() + " does not match weight " + W.shape.str());
  if (bias && (bias->ndim() != 1 || bias->dim(0) != out)) fail("linear", "bias " + bias->shape.str() + " does not match weight " + W.shape.str());
  const int64_t rows = x.numel() / in;
  Shape os = x.shape;
  os.dim(-1) = out;
  Recorder<T> r = bias ? Recorder<T>(tp, Op::Linear, {x, W, *bias}) : Recorder<T>(tp, Op::Linear, {x, W});
  Tensor<T> y = r.output(os);
  if (bias && !tp.reference_kernels) {
    gemm_bias<T>(false, true, int(rows), out, in, x.data, in, W.data, in, bias->data, y.data, out);
    return r.finish(2.0 * rows * in * out);
  }
  gemm_any<T>(tp.reference_kernels, false, true, int(rows), out, in, x.data, in, W.data, in, T(0), y.data, out);
  if (bias) {
    const T* bv = bias->data;
    parallel_for(rows, [&](int64_t i) {
      T* yr = y.data + i * out;
      for (int j = 0; j < out; ++j) yr[j] += bv[j];
    }, 64);
  }
  return r.finish(2.0 * rows * in * out);
}

template <typename T>
static void linear_backward(Tape<T>& tp, const Node<T>& n) {
  const Tensor<T>& x = n.in[0];
  const Tensor<T>& W = n.in[1];
  const int in = W.dim(1), out = W.dim(0);
  const int rows = int(x.numel() / in);
  const T* g = n.out.grad;
  const bool ref = tp.reference_kernels;
  if (x.grad) gemm_any<T>(ref, false, false, rows, in, out, g, out, W.data, in, T(1), x.grad, in);
  if (W.grad) gemm_any<T>(ref, true, false, out, in, rows, g, out, x.data, in, T(1), W.grad, in);
  if (n.n_in > 2 && n.in[2].grad) {
    T* gb = n.in[2].grad;
    parallel_for(out, [&](int64_t j) {
      double s = 0;
      for (int i = 0; i < rows; ++i) s += g[int64_t(i) * out + j];
      gb[j] += T(s);
    }, 256);
  }
}


// ---------------------------------------------------------------------------
// Broadcasting binary ops: add, sub, mul, div

namespace {

struct Bcast {
  Shape out;             // result shape (unpadded)
  int o[4];              // result shape padded to 4 dims
  int64_t sa[4], sb[4];  // operand strides along the 4 result dims (0 where broadcast)
  bool same;             // a, b and the result have one shape
};

void strides_for(const Shape& p, const int* o, int64_t* s) {
  int64_t c = 1;
  for (int d = 3; d >= 0; --d) {
    s[d] = (p.d[d] == 1 && o[d] != 1) ? 0 : c;
    c *= p.d[d];
  }
}

Bcast make_bcast(Op op, const Shape& a, const Shape& b) {
  Bcast bc;
  bc.same = a == b;
  const Shape pa = a.padded4(), pb = b.padded4();
  bc.out.ndim = a.ndim > b.ndim ? a.ndim : b.ndim;
  for (int d = 0; d < 4; ++d) {
    const int x = pa.d[d], y = pb.d[d];
    if (x != y && x != 1 && y != 1)
      fail(op_name(op), "shapes " + a.str() + " and " + b.str() + " do not broadcast");
    bc.o[d] = x == 1 ? y : x;
  }
  for (int d = 0; d < bc.out.ndim; ++d) bc.out.d[d] = bc.o[4 - bc.out.ndim + d];
  strides_for(pa, bc.o, bc.sa);
  strides_for(pb, bc.o, bc.sb);
  return bc;
}

// f(oi, ia, ib) for every result element oi, with the operand indices it reads.
// Parallel over result rows; one writer per result element.
template <class F>
void bcast_for_each(const Bcast& bc, F&& f) {
  const int* o = bc.o;
  const int64_t n = int64_t(o[0]) * o[1] * o[2] * o[3];
  if (bc.same) {
    parallel_for(n, [&](int64_t i) { f(i, i, i); }, kGrain);
    return;
  }
  const int64_t rows = int64_t(o[0]) * o[1] * o[2];
  parallel_for(rows, [&](int64_t r) {
    const int64_t i2 = r % o[2], i1 = (r / o[2]) % o[1], i0 = r / (int64_t(o[2]) * o[1]);
    const int64_t a0 = i0 * bc.sa[0] + i1 * bc.sa[1] + i2 * bc.sa[2];
    const int64_t b0 = i0 * bc.sb[0] + i1 * bc.sb[1] + i2 * bc.sb[2];
    for (int64_t i3 = 0; i3 < o[3]; ++i3) f(r * o[3] + i3, a0 + i3 * bc.sa[3], b0 + i3 * bc.sb[3]);
  }, kGrain / (o[3] > 0 ? o[3] : 1));
}

// For operand X (strides sx, padded shape px): gx[ix] += sum over the result
// elements that read X[ix] of contrib(oi, ia, ib). Parallel over X's elements, so
// each gradient element has one writer and a fixed summation order.
template <typename T, class F>
void bcast_reduce(const Bcast& bc, const Shape& px, const int64_t* sx, T* gx, F&& contrib) {
  if (bc.same) {
    parallel_for(int64_t(bc.o[0]) * bc.o[1] * bc.o[2] * bc.o[3],
                 [&](int64_t i) { gx[i] += contrib(i, i, i); }, kGrain);
    return;
  }
  const int* o = bc.o;
  const bool is_a = sx == bc.sa;
  if (px.numel() == int64_t(o[0]) * o[1] * o[2] * o[3]) {
    // X is not broadcast: each result element is X's only reader of one element.
    bcast_for_each(bc, [&](int64_t oi, int64_t ia, int64_t ib) { gx[is_a ? ia : ib] += contrib(oi, ia, ib); });
    return;
  }
  int64_t ostride[4];
  ostride[3] = 1;
  for (int d = 2; d >= 0; --d) ostride[d] = ostride[d + 1] * o[d + 1];
  const bool last_broadcast = sx[3] == 0 && o[3] != 1;
  if (!last_broadcast) {
    // Rows of X along the last dimension: sum over the broadcast dimensions in the same
    // (lexicographic) order as the general loop below, a row at a time.
    const int L = o[3];
    if (px.numel() == 0) return;
    const int64_t rows = px.numel() / L;
    parallel_for(rows, [&](int64_t r) {
      int lo[3], hi[3];
      int64_t rem = r;
      for (int d = 2; d >= 0; --d) {
        const int c = int(rem % px.d[d]);
        rem /= px.d[d];
        const bool broadcast = sx[d] == 0 && o[d] != 1;
        lo[d] = broadcast ? 0 : c;
        hi[d] = broadcast ? o[d] : c + 1;
      }
      double acc[256];
      for (int c0 = 0; c0 < L; c0 += 256) {
        const int c1 = L - c0 < 256 ? L : c0 + 256;
        for (int c = c0; c < c1; ++c) acc[c - c0] = 0;
        for (int i0 = lo[0]; i0 < hi[0]; ++i0)
          for (int i1 = lo[1]; i1 < hi[1]; ++i1)
            for (int i2 = lo[2]; i2 < hi[2]; ++i2) {
              const int64_t orow = i0 * ostride[0] + i1 * ostride[1] + i2 * ostride[2];
              const int64_t arow = i0 * bc.sa[0] + i1 * bc.sa[1] + i2 * bc.sa[2];
              const int64_t brow = i0 * bc.sb[0] + i1 * bc.sb[1] + i2 * bc.sb[2];
              for (int c = c0; c < c1; ++c)
                acc[c - c0] += double(contrib(orow + c, arow + c * bc.sa[3], brow + c * bc.sb[3]));
            }
        for (int c = c0; c < c1; ++c) gx[r * L + c] += T(acc[c - c0]);
      }
    }, 1 + kGrain / 16 / (int64_t(L) * (int64_t(o[0]) * o[1] * o[2] * o[3] / px.numel()) + 1));
    return;
  }
  parallel_for(px.numel(), [&](int64_t ix) {
    int lo[4], hi[4];
    int64_t rem = ix;
    for (int d = 3; d >= 0; --d) {
      const int c = int(rem % px.d[d]);
      rem /= px.d[d];
      const bool broadcast = sx[d] == 0 && o[d] != 1;
      lo[d] = broadcast ? 0 : c;
      hi[d] = broadcast ? o[d] : c + 1;
    }
    double s = 0;
    for (int i0 = lo[0]; i0 < hi[0]; ++i0)
      for (int i1 = lo[1]; i1 < hi[1]; ++i1)
        for (int i2 = lo[2]; i2 < hi[2]; ++i2)
          for (int i3 = lo[3]; i3 < hi[3]; ++i3) {
            const int64_t oi = i0 * ostride[0] + i1 * ostride[1] + i2 * ostride[2] + i3;
            const int64_t ia = i0 * bc.sa[0] + i1 * bc.sa[1] + i2 * bc.sa[2] + i3 * bc.sa[3];
            const int64_t ib = i0 * bc.sb[0] + i1 * bc.sb[1] + i2 * bc.sb[2] + i3 * bc.sb[3];
            s += double(contrib(oi, ia, ib));
          }
    gx[ix] += T(s);
  }, kGrain / 16);
}

template <typename T>
Tensor<T> binary(Tape<T>& tp, Op op, const Tensor<T>& a, const Tensor<T>& b) {
  const Bcast bc = make_bcast(op, a.shape, b.shape);
  Recorder<T> r(tp, op, {a, b});
  Tensor<T> y = r.output(bc.out);
  const T* A = a.data;
  const T* B = b.data;
  T* Y = y.data;
  switch (op) {
    case Op::Add: bcast_for_each(bc, [&](int64_t o, int64_t i, int64_t j) { Y[o] = A[i] + B[j]; }); break;
    case Op::Sub: bcast_for_each(bc, [&](int64_t o, int64_t i, int64_t j) { Y[o] = A[i] - B[j]; }); break;
    case Op::Mul: bcast_for_each(bc, [&](int64_t o, int64_t i, int64_t j) { Y[o] = A[i] * B[j]; }); break;
    case Op::Div: bcast_for_each(bc, [&](int64_t o, int64_t i, int64_t j) { Y[o] = A[i] / B[j]; }); break;
    default: fail(op_name(op), "not a binary op");
  }
  return r.finish(double(y.numel()));
}

template <typename T>
void binary_backward(const Node<T>& n) {
  const Tensor<T>& a = n.in[0];
  const Tensor<T>& b = n.in[1];
  const Bcast bc = make_bcast(n.op, a.shape, b.shape);
  const T* A = a.data;
  const T* B = b.data;
  const T* G = n.out.grad;
  const Shape pa = a.shape.padded4(), pb = b.shape.padded4();
  if (a.grad) {
    switch (n.op) {
      case Op::Add:
      case Op::Sub: bcast_reduce(bc, pa, bc.sa, a.grad, [&](int64_t o, int64_t, int64_t) { return G[o]; }); break;
      case Op::Mul: bcast_reduce(bc, pa, bc.sa, a.grad, [&](int64_t o, int64_t, int64_t j) { return G[o] * B[j]; }); break;
      case Op::Div: bcast_reduce(bc, pa, bc.sa, a.grad, [&](int64_t o, int64_t, int64_t j) { return G[o] / B[j]; }); break;
      default: break;
    }
  }
  if (b.grad) {
    switch (n.op) {
      case Op::Add: bcast_reduce(bc, pb, bc.sb, b.grad, [&](int64_t o, int64_t, int64_t) { return G[o]; }); break;
      case Op::Sub: bcast_reduce(bc, pb, bc.sb, b.grad, [&](int64_t o, int64_t, int64_t) { return -G[o]; }); break;
      case Op::Mul: bcast_reduce(bc, pb, bc.sb, b.grad, [&](int64_t o, int64_t i, int64_t) { return G[o] * A[i]; }); break;
      case Op::Div:
        bcast_reduce(bc, pb, bc.sb, b.grad, [&](int64_t o, int64_t i, int64_t j) { return -G[o] * A[i] / (B[j] * B[j]); });
        break;
      default: break;
    }
  }
}

}  // namespace

template <typename T> Tensor<T> add(Tape<T>& tp, const Tensor<T>& a, const Tensor<T>& b) { return binary(tp, Op::Add, a, b); }
template <typename T> Tensor<T> sub(Tape<T>& tp, const Tensor<T>& a, const Tensor<T>& b) { return binary(tp, Op::Sub, a, b); }
template <typename T> Tensor<T> mul(Tape<T>& tp, const Tensor<T>& a, const Tensor<T>& b) { return binary(tp, Op::Mul, a, b); }
template <typename T> Tensor<T> div(Tape<T>& tp, const Tensor<T>& a, const Tensor<T>& b) { return binary(tp, Op::Div, a, b); }

// ---------------------------------------------------------------------------
// Elementwise unary ops. Each is a pair f(x) and f'(x) given x and y = f(x).

namespace {

template <typename T> struct ExpF     { static T f(T x) { return std::exp(x); }  static T df(T, T y) { return y; } };
template <typename T> struct LogF     { static T f(T x) { return std::log(x); }  static T df(T x, T) { return T(1) / x; } };
template <typename T> struct SqrtF    { static T f(T x) { return std::sqrt(x); } static T df(T, T y) { return T(0.5) / y; } };
template <typename T> struct AbsF     { static T f(T x) { return std::abs(x); }  static T df(T x, T) { return T((x > 0) - (x < 0)); } };
template <typename T> struct SquareF  { static T f(T x) { return x * x; }        static T df(T x, T) { return T(2) * x; } };
template <typename T> struct TanhF    { static T f(T x) { return std::tanh(x); } static T df(T, T y) { return T(1) - y * y; } };
template <typename T> struct SigmoidF {
  static T f(T x) { return x >= 0 ? T(1) / (T(1) + std::exp(-x)) : std::exp(x) / (T(1) + std::exp(x)); }
  static T df(T, T y) { return y * (T(1) - y); }
};
template <typename T> struct SiluF {
  static T f(T x) { return x * SigmoidF<T>::f(x); }
  static T df(T x, T) { const T s = SigmoidF<T>::f(x); return s * (T(1) + x * (T(1) - s)); }
};
// GELU, tanh form: 0.5 x (1 + tanh(u)), u = sqrt(2/pi) (x + 0.044715 x^3), with
// tanh(u) = 1 - 2 / (exp(2u) + 1): one exp (vectorised, exp_array) instead of libm's
// slower tanh (exact in exact arithmetic, within a few ulp of tanh in absolute terms,
// right at +-inf). Evaluated in blocks: the exps of a block first, then the rest.
template <typename T> struct Gelu {
  static constexpr double kC = 0.7978845608028654;  // sqrt(2 / pi)
  static constexpr double kA = 0.044715;
  static constexpr int64_t kBlock = 512;
  static T arg2(T x) { return T(2 * kC) * (x + T(kA) * x * x * x); }  // 2u
  // exp2u[] = exp(2u(x)) of each x of the block.
  static void exps(const T* x, T* e, int64_t n) {
    for (int64_t j = 0; j < n; ++j) e[j] = arg2(x[j]);
    exp_array(e, e, n);
  }
  static T f(T x, T e) { return T(0.5) * x * (T(2) - T(2) / (e + T(1))); }
  static T df(T x, T e) {
    const T t = T(1) - T(2) / (e + T(1));
    return T(0.5) * (T(1) + t) + T(0.5) * x * (T(1) - t * t) * T(kC) * (T(1) + T(3 * kA) * x * x);
  }
};

template <typename T>
void gelu_backward(const Node<T>& nd) {
  const Tensor<T>& x = nd.in[0];
  if (!x.grad) return;
  const int64_t n = x.numel(), B = Gelu<T>::kBlock, blocks = (n + B - 1) / B;
  parallel_for(blocks, [&](int64_t b) {
    T e[Gelu<T>::kBlock] = {};  // (zeroed: only e[0, m) is used, but the compiler cannot see that)
    const int64_t i0 = b * B, m = n - i0 < B ? n - i0 : B;
    Gelu<T>::exps(x.data + i0, e, m);
    for (int64_t j = 0; j < m; ++j) x.grad[i0 + j] += nd.out.grad[i0 + j] * Gelu<T>::df(x.data[i0 + j], e[j]);
  }, kGrain / B);
}

template <typename T, template <typename> class F>
Tensor<T> unary(Tape<T>& tp, Op op, const Tensor<T>& x, double flops_per_element) {
  Recorder<T> r(tp, op, {x});
  Tensor<T> y = r.output(x.shape);
  const T* X = x.data;
  T* Y = y.data;
  parallel_for(x.numel(), [&](int64_t i) { Y[i] = F<T>::f(X[i]); }, kGrain);
  return r.finish(flops_per_element * double(x.numel()));
}

template <typename T, template <typename> class F>
void unary_backward(const Node<T>& n) {
  const Tensor<T>& x = n.in[0];
  if (!x.grad) return;
  const T* X = x.data;
  const T* Y = n.out.data;
  const T* G = n.out.grad;
  T* GX = x.grad;
  parallel_for(x.numel(), [&](int64_t i) { GX[i] += G[i] * F<T>::df(X[i], Y[i]); }, kGrain);
}

}  // namespace

template <typename T>
Tensor<T> gelu(Tape<T>& tp, const Tensor<T>& x) {
  Recorder<T> r(tp, Op::Gelu, {x});
  Tensor<T> y = r.output(x.shape);
  const int64_t n = x.numel(), B = Gelu<T>::kBlock, blocks = (n + B - 1) / B;
  const bool simd = std::is_same<T, float>::value && !tp.reference_kernels && avx2::available();
  parallel_for(blocks, [&](int64_t b) {
    const int64_t i0 = b * B, m = n - i0 < B ? n - i0 : B;
    if (simd) return avx2::gelu(reinterpret_cast<const float*>(x.data + i0), reinterpret_cast<float*>(y.data + i0), m);
    T e[Gelu<T>::kBlock] = {};  // (zeroed: only e[0, m) is used, but the compiler cannot see that)
    Gelu<T>::exps(x.data + i0, e, m);
    for (int64_t j = 0; j < m; ++j) y.data[i0 + j] = Gelu<T>::f(x.data[i0 + j], e[j]);
  }, kGrain / B);
  return r.finish(8.0 * double(n));
}

template <typename T> Tensor<T> exp(Tape<T>& tp, const Tensor<T>& x) { return unary<T, ExpF>(tp, Op::Exp, x, 1); }
template <typename T> Tensor<T> log(Tape<T>& tp, const Tensor<T>& x) { return unary<T, LogF>(tp, Op::Log, x, 1); }
template <typename T> Tensor<T> sqrt(Tape<T>& tp, const Tensor<T>& x) { return unary<T, SqrtF>(tp, Op::Sqrt, x, 1); }
template <typename T> Tensor<T> abs(Tape<T>& tp, const Tensor<T>& x) { return unary<T, AbsF>(tp, Op::Abs, x, 1); }
template <typename T> Tensor<T> square(Tape<T>& tp, const Tensor<T>& x) { return unary<T, SquareF>(tp, Op::Square, x, 1); }
template <typename T> Tensor<T> tanh(Tape<T>& tp, const Tensor<T>& x) { return unary<T, TanhF>(tp, Op::Tanh, x, 1); }
template <typename T> Tensor<T> sigmoid(Tape<T>& tp, const Tensor<T>& x) { return unary<T, SigmoidF>(tp, Op::Sigmoid, x, 4); }
template <typename T> Tensor<T> silu(Tape<T>& tp, const Tensor<T>& x) { return unary<T, SiluF>(tp, Op::Silu, x, 5); }

// ---------------------------------------------------------------------------
// scale: alpha * x + beta; farg = {alpha, beta}

template <typename T>
Tensor<T> scale(Tape<T>& tp, const Tensor<T>& x, double alpha, double beta) {
  Recorder<T> r(tp, Op::Scale, {x});
  r.node().farg[0] = alpha;
  r.node().farg[1] = beta;
  Tensor<T> y = r.output(x.shape);
  const T a = T(alpha), b = T(beta);
  parallel_for(x.numel(), [&](int64_t i) { y.data[i] = a * x.data[i] + b; }, kGrain);
  return r.finish(2.0 * double(x.numel()));
}

template <typename T>
static void scale_backward(const Node<T>& n) {
  const Tensor<T>& x = n.in[0];
  if (!x.grad) return;
  const T a = T(n.farg[0]);
  parallel_for(x.numel(), [&](int64_t i) { x.grad[i] += a * n.out.grad[i]; }, kGrain);
}

// ---------------------------------------------------------------------------
// sum / mean over one axis; iarg = {axis}; farg = {1 or 1/n}

namespace {
struct AxisSplit {
  int64_t outer, n, inner;
};
AxisSplit split_at(const Shape& s, int axis) {
  AxisSplit a{1, s.d[axis], 1};
  for (int d = 0; d < axis; ++d) a.outer *= s.d[d];
  for (int d = axis + 1; d < s.ndim; ++d) a.inner *= s.d[d];
  return a;
}
int normalise_axis(const char* op, const Shape& s, int axis) {
  const int a = axis < 0 ? axis + s.ndim : axis;
  if (a < 0 || a >= s.ndim) fail(op, "axis " + std::to_string(axis) + " out of range for " + s.str());
  return a;
}

template <typename T>
Tensor<T> reduce(Tape<T>& tp, Op op, const Tensor<T>& x, int axis) {
  axis = normalise_axis(op_name(op), x.shape, axis);
  const AxisSplit sp = split_at(x.shape, axis);
  Shape os;
  for (int d = 0; d < x.ndim(); ++d)
    if (d != axis) os.d[os.ndim++] = x.shape.d[d];
  if (os.ndim == 0) os = Shape{1};
  Recorder<T> r(tp, op, {x});
  r.node().iarg[0] = axis;
  const double factor = op == Op::Mean ? 1.0 / double(sp.n) : 1.0;
  r.node().farg[0] = factor;
  Tensor<T> y = r.output(os);
  parallel_for(sp.outer * sp.inner, [&](int64_t oi) {
    const int64_t o = oi / sp.inner, i = oi % sp.inner;
    const T* p = x.data + o * sp.n * sp.inner + i;
    double s = 0;
    for (int64_t k = 0; k < sp.n; ++k) s += double(p[k * sp.inner]);
    y.data[oi] = T(s * factor);
  }, 256);
  return r.finish(double(x.numel()));
}

template <typename T>
void reduce_backward(const Node<T>& n) {
  const Tensor<T>& x = n.in[0];
  if (!x.grad) return;
  const AxisSplit sp = split_at(x.shape, n.iarg[0]);
  const T factor = T(n.farg[0]);
  const T* G = n.out.grad;
  parallel_for(x.numel(), [&](int64_t j) {
    const int64_t i = j % sp.inner, o = j / (sp.n * sp.inner);
    x.grad[j] += factor * G[o * sp.inner + i];
  }, kGrain);
}
}  // namespace

template <typename T> Tensor<T> sum(Tape<T>& tp, const Tensor<T>& x, int axis) { return reduce(tp, Op::Sum, x, axis); }
template <typename T> Tensor<T> mean(Tape<T>& tp, const Tensor<T>& x, int axis) { return reduce(tp, Op::Mean, x, axis); }
template <typename T> Tensor<T> sum_all(Tape<T>& tp, const Tensor<T>& x) {
  return reduce(tp, Op::Sum, reshape(tp, x, Shape{int(x.numel())}), 0);
}
template <typename T> Tensor<T> mean_all(Tape<T>& tp, const Tensor<T>& x) {
  return reduce(tp, Op::Mean, reshape(tp, x, Shape{int(x.numel())}), 0);
}

// ---------------------------------------------------------------------------
// softmax over the last axis; saved = nothing (the output is kept in out.data)

template <typename T>
Tensor<T> softmax(Tape<T>& tp, const Tensor<T>& x) {
  if (x.ndim() < 1) fail("softmax", "empty shape");
  const int64_t C = x.dim(-1), rows = x.numel() / C;
  Recorder<T> r(tp, Op::Softmax, {x});
  Tensor<T> y = r.output(x.shape);
  parallel_for(rows, [&](int64_t i) {
    const T* xr = x.data + i * C;
    T* yr = y.data + i * C;
    T m = xr[0];
    for (int64_t j = 1; j < C; ++j) m = xr[j] > m ? xr[j] : m;
    double s = 0;
    for (int64_t j = 0; j < C; ++j) {
      yr[j] = std::exp(xr[j] - m);
      s += double(yr[j]);
    }
    const T inv = T(1.0 / s);
    for (int64_t j = 0; j < C; ++j) yr[j] *= inv;
  }, 64);
  return r.finish(5.0 * double(x.numel()));
}

template <typename T>
static void softmax_backward(const Node<T>& n) {
  const Tensor<T>& x = n.in[0];
  if (!x.grad) return;
  const int64_t C = x.dim(-1), rows = x.numel() / C;
  parallel_for(rows, [&](int64_t i) {
    const T* y = n.out.data + i * C;
    const T* g = n.out.grad + i * C;
    double dot = 0;
    for (int64_t j = 0; j < C; ++j) dot += double(g[j]) * double(y[j]);
    for (int64_t j = 0; j < C; ++j) x.grad[i * C + j] += y[j] * (g[j] - T(dot));
  }, 64);
}

// ---------------------------------------------------------------------------
// layer_norm over the last axis; farg = {eps}; saved = [rows, 2] (mean, 1/std)

// Mean and 1 / sqrt(variance + eps) of one row of C values, in double (layer_norm and
// modulate_ln share it, so their normalised values are the same to the bit).
template <typename T>
static void row_stats(const T* xr, int64_t C, double eps, double& m, double& rstd) {
  m = 0;
  for (int64_t j = 0; j < C; ++j) m += double(xr[j]);
  m /= double(C);
  double v = 0;
  for (int64_t j = 0; j < C; ++j) v += (double(xr[j]) - m) * (double(xr[j]) - m);
  v /= double(C);
  rstd = 1.0 / std::sqrt(v + eps);
}

template <typename T>
Tensor<T> layer_norm(Tape<T>& tp, const Tensor<T>& x, double eps) {
  if (x.ndim() < 1) fail("layer_norm", "empty shape");
  const int64_t C = x.dim(-1), rows = x.numel() / C;
  Recorder<T> r(tp, Op::LayerNorm, {x});
  r.node().farg[0] = eps;
  Tensor<T> y = r.output(x.shape);
  T* stats = r.active() ? tp.arena().template alloc<T>(2 * rows) : nullptr;
  r.node().saved = stats;
  parallel_for(rows, [&](int64_t i) {
    const T* xr = x.data + i * C;
    double m, rstd;
    row_stats(xr, C, eps, m, rstd);
    T* yr = y.data + i * C;
    for (int64_t j = 0; j < C; ++j) yr[j] = T((double(xr[j]) - m) * rstd);
    if (stats) {
      stats[2 * i] = T(m);
      stats[2 * i + 1] = T(rstd);
    }
  }, 64);
  return r.finish(5.0 * double(x.numel()));
}

// ---------------------------------------------------------------------------
// modulate_ln: y = xhat * (1 + scale) + shift, xhat = layer_norm(x); saved = (mean, rstd)
// per row; farg = {eps}. gated_add: y = x + gate * h.

namespace {
template <typename T>
void check_modulation(const char* op, const Tensor<T>& x, const Tensor<T>& a, const Tensor<T>* b) {
  if (x.ndim() != 3) fail(op, "x must be [N, T, D], got " + x.shape.str());
  const Shape want{x.dim(0), x.dim(2)};
  if (a.shape != want || (b && b->shape != want)) fail(op, "modulation must be [N, D] = " + want.str() + " for x " + x.shape.str());
}
}  // namespace

template <typename T>
Tensor<T> modulate_ln(Tape<T>& tp, const Tensor<T>& x, const Tensor<T>& shift, const Tensor<T>& scale, double eps) {
  check_modulation("modulate_ln", x, shift, &scale);
  const int64_t N = x.dim(0), Tk = x.dim(1), C = x.dim(2);
  Recorder<T> r(tp, Op::ModulateLN, {x, shift, scale});
  r.node().farg[0] = eps;
  Tensor<T> y = r.output(x.shape);
  T* stats = r.active() ? tp.arena().template alloc<T>(2 * N * Tk) : nullptr;
  r.node().saved = stats;
  parallel_for(N * Tk, [&](int64_t i) {
    const T* xr = x.data + i * C;
    const T* sh = shift.data + (i / Tk) * C;
    const T* sc = scale.data + (i / Tk) * C;
    double m, rstd;
    row_stats(xr, C, eps, m, rstd);
    T* yr = y.data + i * C;
    for (int64_t j = 0; j < C; ++j) {
      const T xh = T((double(xr[j]) - m) * rstd);
      yr[j] = xh * (sc[j] + T(1)) + sh[j];  // the order of layer_norm, scale(1, 1), mul, add
    }
    if (stats) {
      stats[2 * i] = T(m);
      stats[2 * i + 1] = T(rstd);
    }
  }, 64);
  return r.finish(8.0 * double(x.numel()));
}

template <typename T>
static void modulate_ln_backward(const Node<T>& n) {
  const Tensor<T>& x = n.in[0];
  const Tensor<T>& shift = n.in[1];
  const Tensor<T>& scale = n.in[2];
  const int64_t N = x.dim(0), Tk = x.dim(1), C = x.dim(2);
  const T* g = n.out.grad;
  auto xhat = [&](int64_t row, int64_t j) {
    return T((double(x.data[row * C + j]) - double(n.saved[2 * row])) * double(n.saved[2 * row + 1]));
  };
  // shift and scale: one writer per sample, the tokens summed in order.
  if (shift.grad || scale.grad)
    parallel_for(N, [&](int64_t s) {
      for (int64_t t = 0; t < Tk; ++t) {
        const int64_t row = s * Tk + t;
        for (int64_t j = 0; j < C; ++j) {
          const T gj = g[row * C + j];
          if (shift.grad) shift.grad[s * C + j] += gj;
          if (scale.grad) scale.grad[s * C + j] += gj * xhat(row, j);
        }
      }
    });
  if (!x.grad) return;
  // dx = rstd * (gh - mean(gh) - xhat * mean(gh * xhat)), gh = g * (1 + scale).
  parallel_for(N * Tk, [&](int64_t row) {
    const T* sc = scale.data + (row / Tk) * C;
    const double rstd = double(n.saved[2 * row + 1]);
    double mg = 0, mgx = 0;
    for (int64_t j = 0; j < C; ++j) {
      const double gh = double(g[row * C + j]) * (double(sc[j]) + 1.0);
      mg += gh;
      mgx += gh * double(xhat(row, j));
    }
    mg /= double(C);
    mgx /= double(C);
    for (int64_t j = 0; j < C; ++j) {
      const double gh = double(g[row * C + j]) * (double(sc[j]) + 1.0);
      x.grad[row * C + j] += T(rstd * (gh - mg - double(xhat(row, j)) * mgx));
    }
  }, 64);
}

template <typename T>
Tensor<T> gated_add(Tape<T>& tp, const Tensor<T>& x, const Tensor<T>& gate, const Tensor<T>& h) {
  check_modulation<T>("gated_add", x, gate, nullptr);
  if (h.shape != x.shape) fail("gated_add", "h " + h.shape.str() + " does not match x " + x.shape.str());
  const int64_t Tk = x.dim(1), C = x.dim(2);
  Recorder<T> r(tp, Op::GatedAdd, {x, gate, h});
  Tensor<T> y = r.output(x.shape);
  parallel_for(x.dim(0) * Tk, [&](int64_t row) {
    const T* gr = gate.data + (row / Tk) * C;
    for (int64_t j = 0; j < C; ++j) y.data[row * C + j] = x.data[row * C + j] + gr[j] * h.data[row * C + j];
  }, 64);
  return r.finish(2.0 * double(x.numel()));
}

template <typename T>
static void gated_add_backward(const Node<T>& n) {
  const Tensor<T>& x = n.in[0];
  const Tensor<T>& gate = n.in[1];
  const Tensor<T>& h = n.in[2];
  const int64_t N = x.dim(0), Tk = x.dim(1), C = x.dim(2);
  const T* g = n.out.grad;
  if (x.grad) parallel_for(x.numel(), [&](int64_t i) { x.grad[i] += g[i]; }, kGrain);
  if (h.grad)
    parallel_for(N * Tk, [&](int64_t row) {
      const T* gr = gate.data + (row / Tk) * C;
      for (int64_t j = 0; j < C; ++j) h.grad[row * C + j] += gr[j] * g[row * C + j];
    }, 64);
  if (gate.grad)
    parallel_for(N, [&](int64_t s) {
      for (int64_t t = 0; t < Tk; ++t)
        for (int64_t j = 0; j < C; ++j) gate.grad[s * C + j] += g[(s * Tk + t) * C + j] * h.data[(s * Tk + t) * C + j];
    });
}

template <typename T>
static void layer_norm_backward(const Node<T>& n) {
  const Tensor<T>& x = n.in[0];
  if (!x.grad) return;
  const int64_t C = x.dim(-1), rows = x.numel() / C;
  // dx = rstd * (g - mean(g) - xhat * mean(g * xhat)), xhat = the output.
  parallel_for(rows, [&](int64_t i) {
    const T* g = n.out.grad + i * C;
    const T* xh = n.out.data + i * C;
    const double rstd = double(n.saved[2 * i + 1]);
    double mg = 0, mgx = 0;
    for (int64_t j = 0; j < C; ++j) {
      mg += double(g[j]);
      mgx += double(g[j]) * double(xh[j]);
    }
    mg /= double(C);
    mgx /= double(C);
    for (int64_t j = 0; j < C; ++j) x.grad[i * C + j] += T(rstd * (double(g[j]) - mg - double(xh[j]) * mgx));
  }, 64);
}

// ---------------------------------------------------------------------------
// reshape: a view (shares data and gradient); its node exists only to be printed.

template <typename T>
Tensor<T> reshape(Tape<T>& tp, const Tensor<T>& x, const Shape& s) {
  if (s.numel() != x.numel()) fail("reshape", "cannot view " + x.shape.str() + " as " + s.str());
  Tensor<T> y = x;
  y.shape = s;
  if (tp.grad_enabled() && x.grad) {
    Node<T> n;
    n.op = Op::Reshape;
    n.n_in = 1;
    n.in[0] = x;
    n.out = y;
    tp.push(n);
  }
  return y;
}

// ---------------------------------------------------------------------------
// permute: iarg = the permutation padded to 4 dims

namespace {
struct Perm4 {
  int p[4];
  int out[4];
  int64_t in_stride[4];  // stride in x of the input dim that result dim d reads
};
Perm4 make_perm(const Shape& xs, const int* perm) {
  const Shape px = xs.padded4();
  const int pad = 4 - xs.ndim;
  int64_t st[4];
  st[3] = 1;
  for (int d = 2; d >= 0; --d) st[d] = st[d + 1] * px.d[d + 1];
  Perm4 q;
  for (int d = 0; d < 4; ++d) {
    q.p[d] = d < pad ? d : pad + perm[d - pad];
    q.out[d] = px.d[q.p[d]];
    q.in_stride[d] = st[q.p[d]];
  }
  return q;
}
// f(result index, input index) for every element; parallel over result rows.
template <class F>
void perm_for_each(const Perm4& q, F&& f) {
  const int64_t rows = int64_t(q.out[0]) * q.out[1] * q.out[2];
  parallel_for(rows, [&](int64_t r) {
    const int64_t i2 = r % q.out[2], i1 = (r / q.out[2]) % q.out[1], i0 = r / (int64_t(q.out[2]) * q.out[1]);
    const int64_t base = i0 * q.in_stride[0] + i1 * q.in_stride[1] + i2 * q.in_stride[2];
    for (int64_t i3 = 0; i3 < q.out[3]; ++i3) f(r * q.out[3] + i3, base + i3 * q.in_stride[3]);
  }, 64);
}
}  // namespace

template <typename T>
Tensor<T> permute(Tape<T>& tp, const Tensor<T>& x, std::initializer_list<int> perm) {
  if (int(perm.size()) != x.ndim()) fail("permute", "permutation length differs from the rank of " + x.shape.str());
  int pv[4] = {0, 0, 0, 0};
  bool seen[4] = {false, false, false, false};
  int k = 0;
  for (int v : perm) {
    if (v < 0 || v >= x.ndim() || seen[v]) fail("permute", "not a permutation of the dims of " + x.shape.str());
    seen[v] = true;
    pv[k++] = v;
  }
  Shape os = x.shape;
  for (int d = 0; d < x.ndim(); ++d) os.d[d] = x.shape.d[pv[d]];
  Recorder<T> r(tp, Op::Permute, {x});
  for (int d = 0; d < 4; ++d) r.node().iarg[d] = pv[d];
  Tensor<T> y = r.output(os);
  const Perm4 q = make_perm(x.shape, pv);
  perm_for_each(q, [&](int64_t o, int64_t i) { y.data[o] = x.data[i]; });
  return r.finish(0);
}

template <typename T>
static void permute_backward(const Node<T>& n) {
  const Tensor<T>& x = n.in[0];
  if (!x.grad) return;
  const Perm4 q = make_perm(x.shape, n.iarg);
  perm_for_each(q, [&](int64_t o, int64_t i) { x.grad[i] += n.out.grad[o]; });  // a bijection: one writer
}

template <typename T>
Tensor<T> transpose(Tape<T>& tp, const Tensor<T>& x, int d0, int d1) {
  d0 = normalise_axis("transpose", x.shape, d0);
  d1 = normalise_axis("transpose", x.shape, d1);
  int p[4] = {0, 1, 2, 3};
  p[d0] = d1;
  p[d1] = d0;
  switch (x.ndim()) {
    case 2: return permute(tp, x, {p[0], p[1]});
    case 3: return permute(tp, x, {p[0], p[1], p[2]});
    case 4: return permute(tp, x, {p[0], p[1], p[2], p[3]});
    default: return permute(tp, x, {p[0]});
  }
}

// ---------------------------------------------------------------------------
// slice: iarg = {axis, start, end}

template <typename T>
Tensor<T> slice(Tape<T>& tp, const Tensor<T>& x, int axis, int start, int end) {
  axis = normalise_axis("slice", x.shape, axis);
  if (start < 0 || end > x.shape.d[axis] || start > end)
    fail("slice", "range " + std::to_string(start) + ".." + std::to_string(end) + " out of bounds for axis " + std::to_string(axis) + " of " + x.shape.str());
  const AxisSplit sp = split_at(x.shape, axis);
  Shape os = x.shape;
  os.d[axis] = end - start;
  Recorder<T> r(tp, Op::Slice, {x});
  r.node().iarg[0] = axis;
  r.node().iarg[1] = start;
  r.node().iarg[2] = end;
  Tensor<T> y = r.output(os);
  const int64_t len = int64_t(end - start) * sp.inner;
  parallel_for(sp.outer, [&](int64_t o) {
    std::memcpy(y.data + o * len, x.data + (o * sp.n + start) * sp.inner, sizeof(T) * size_t(len));
  }, 64);
  return r.finish(0);
}

template <typename T>
static void slice_backward(const Node<T>& n) {
  const Tensor<T>& x = n.in[0];
  if (!x.grad) return;
  const AxisSplit sp = split_at(x.shape, n.iarg[0]);
  const int start = n.iarg[1];
  const int64_t len = int64_t(n.iarg[2] - start) * sp.inner;
  parallel_for(sp.outer, [&](int64_t o) {
    T* gx = x.grad + (o * sp.n + start) * sp.inner;
    const T* g = n.out.grad + o * len;
    for (int64_t j = 0; j < len; ++j) gx[j] += g[j];
  }, 64);
}

// ---------------------------------------------------------------------------
// concat: iarg = {axis}

template <typename T>
Tensor<T> concat(Tape<T>& tp, std::initializer_list<Tensor<T>> xs, int axis) {
  if (xs.size() == 0) fail("concat", "no inputs");
  const Tensor<T>& first = *xs.begin();
  axis = normalise_axis("concat", first.shape, axis);
  Shape os = first.shape;
  os.d[axis] = 0;
  for (const Tensor<T>& t : xs) {
    bool ok = t.ndim() == first.ndim();
    for (int d = 0; ok && d < t.ndim(); ++d) ok = d == axis || t.shape.d[d] == first.shape.d[d];
    if (!ok) fail("concat", "shapes " + first.shape.str() + " and " + t.shape.str() + " differ outside axis " + std::to_string(axis));
    os.d[axis] += t.shape.d[axis];
  }
  Recorder<T> r(tp, Op::Concat, xs);
  r.node().iarg[0] = axis;
  Tensor<T> y = r.output(os);
  const AxisSplit so = split_at(os, axis);
  int64_t at = 0;
  for (const Tensor<T>& t : xs) {
    const int64_t len = int64_t(t.shape.d[axis]) * so.inner;
    parallel_for(so.outer, [&](int64_t o) {
      std::memcpy(y.data + o * so.n * so.inner + at, t.data + o * len, sizeof(T) * size_t(len));
    }, 64);
    at += len;
  }
  return r.finish(0);
}

template <typename T>
static void concat_backward(const Node<T>& n) {
  const int axis = n.iarg[0];
  const AxisSplit so = split_at(n.out.shape, axis);
  int64_t at = 0;
  for (int k = 0; k < n.n_in; ++k) {
    const Tensor<T>& t = n.in[k];
    const int64_t len = int64_t(t.shape.d[axis]) * so.inner;
    if (t.grad)
      parallel_for(so.outer, [&](int64_t o) {
        const T* g = n.out.grad + o * so.n * so.inner + at;
        T* gt = t.grad + o * len;
        for (int64_t j = 0; j < len; ++j) gt[j] += g[j];
      }, 64);
    at += len;
  }
}

// ---------------------------------------------------------------------------
// gather_rows: table [V, D], idx [n] -> [n, D]; index = a copy of idx

template <typename T>
Tensor<T> gather_rows(Tape<T>& tp, const Tensor<T>& table, const int* idx, int n) {
  if (table.ndim() != 2) fail("gather_rows", "table must be [V, D], got " + table.shape.str());
  const int V = table.dim(0), D = table.dim(1);
  for (int i = 0; i < n; ++i)
    if (idx[i] < 0 || idx[i] >= V) fail("gather_rows", "index " + std::to_string(idx[i]) + " out of range for " + table.shape.str());
  Recorder<T> r(tp, Op::GatherRows, {table});
  Tensor<T> y = r.output(Shape{n, D});
  if (r.active()) {
    int* copy = tp.arena().template alloc<int>(n);
    std::memcpy(copy, idx, sizeof(int) * size_t(n));
    r.node().index = copy;
  }
  parallel_for(n, [&](int64_t i) {
    std::memcpy(y.data + i * D, table.data + int64_t(idx[i]) * D, sizeof(T) * size_t(D));
  }, 64);
  return r.finish(0);
}

template <typename T>
static void gather_rows_backward(const Node<T>& n) {
  const Tensor<T>& table = n.in[0];
  if (!table.grad) return;
  const int D = table.dim(1), rows = n.out.dim(0);
  // Rows may repeat: accumulate in index order, one row at a time (single writer).
  for (int i = 0; i < rows; ++i) {
    T* gt = table.grad + int64_t(n.index[i]) * D;
    const T* g = n.out.grad + int64_t(i) * D;
    for (int j = 0; j < D; ++j) gt[j] += g[j];
  }
}

// ---------------------------------------------------------------------------
// attention: qkv [B, N, 3D] -> [B, N, D]; iarg = {heads}; saved = P [B, H, N, N]

template <typename T>
Tensor<T> attention(Tape<T>& tp, const Tensor<T>& qkv, int heads) {
  if (qkv.ndim() != 3 || qkv.dim(2) % 3 != 0) fail("attention", "qkv must be [B, N, 3D], got " + qkv.shape.str());
  const int B = qkv.dim(0), N = qkv.dim(1), D = qkv.dim(2) / 3;
  if (heads <= 0 || D % heads != 0) fail("attention", "width " + std::to_string(D) + " is not divisible by " + std::to_string(heads) + " heads");
  Recorder<T> r(tp, Op::Attention, {qkv});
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

template <typename T>
static void attention_backward_node(Tape<T>& tp, const Node<T>& n) {
  const Tensor<T>& qkv = n.in[0];
  if (!qkv.grad) return;
  const int B = qkv.dim(0), N = qkv.dim(1), D = qkv.dim(2) / 3, H = n.iarg[0];
  T* scratch = tp.arena().template alloc<T>(int64_t(B) * H * N * N);
  if (tp.reference_kernels)
    attention_backward_reference(qkv.data, n.saved, n.out.grad, qkv.grad, scratch, B, N, D, H);
  else
    attention_backward(qkv.data, n.saved, n.out.grad, qkv.grad, scratch, B, N, D, H);
}

// ---------------------------------------------------------------------------
// mse_loss, l1_loss: mean over all elements of (a-b)^2 or |a-b| -> [1]

namespace {
template <typename T>
Tensor<T> elementwise_loss(Tape<T>& tp, Op op, const Tensor<T>& a, const Tensor<T>& b) {
  if (a.shape != b.shape) fail(op_name(op), "shapes differ: " + a.shape.str() + " and " + b.shape.str());
  Recorder<T> r(tp, op, {a, b});
  Tensor<T> y = r.output(Shape{1});
  const T* A = a.data;
  const T* B = b.data;
  const int64_t n = a.numel();
  const double s = op == Op::MseLoss
                       ? det_sum(n, [&](int64_t i) { const double d = double(A[i]) - double(B[i]); return d * d; })
                       : det_sum(n, [&](int64_t i) { return std::abs(double(A[i]) - double(B[i])); });
  y.data[0] = T(s / double(n));
  return r.finish(3.0 * double(n));
}

template <typename T>
void elementwise_loss_backward(const Node<T>& n) {
  const Tensor<T>& a = n.in[0];
  const Tensor<T>& b = n.in[1];
  const int64_t cnt = a.numel();
  const T g = n.out.grad[0] / T(cnt);
  const bool mse = n.op == Op::MseLoss;
  auto dfa = [&](int64_t i) {
    const T d = a.data[i] - b.data[i];
    return mse ? T(2) * g * d : g * T((d > 0) - (d < 0));
  };
  if (a.grad) parallel_for(cnt, [&](int64_t i) { a.grad[i] += dfa(i); }, kGrain);
  if (b.grad) parallel_for(cnt, [&](int64_t i) { b.grad[i] -= dfa(i); }, kGrain);
}
}  // namespace

template <typename T> Tensor<T> mse_loss(Tape<T>& tp, const Tensor<T>& a, const Tensor<T>& b) { return elementwise_loss(tp, Op::MseLoss, a, b); }
template <typename T> Tensor<T> l1_loss(Tape<T>& tp, const Tensor<T>& a, const Tensor<T>& b) { return elementwise_loss(tp, Op::L1Loss, a, b); }

// ---------------------------------------------------------------------------
// custom

template <typename T>
Tensor<T> custom(Tape<T>& tp, std::initializer_list<Tensor<T>> ins, Tensor<T> out,
                 CustomBackward<T> backward, void* ctx, double flops) {
  Recorder<T> r(tp, Op::Custom, ins);
  if (r.active()) {
    if (!backward) fail("custom", "an input requires a gradient but no backward was given");
    out.grad = tp.alloc_zeroed(out.numel());
    r.node().custom = backward;
    r.node().ctx = ctx;
  }
  r.node().out = out;
  return r.finish(flops);
}

// ---------------------------------------------------------------------------
// The backward dispatch.

template <typename T>
void backward_node(Tape<T>& tp, const Node<T>& n) {
  switch (n.op) {
    case Op::Matmul: matmul_backward(tp, n); break;
    case Op::Linear: linear_backward(tp, n); break;
    case Op::Add:
    case Op::Sub:
    case Op::Mul:
    case Op::Div: binary_backward(n); break;
    case Op::Scale: scale_backward(n); break;
    case Op::Exp: unary_backward<T, ExpF>(n); break;
    case Op::Log: unary_backward<T, LogF>(n); break;
    case Op::Sqrt: unary_backward<T, SqrtF>(n); break;
    case Op::Abs: unary_backward<T, AbsF>(n); break;
    case Op::Square: unary_backward<T, SquareF>(n); break;
    case Op::Tanh: unary_backward<T, TanhF>(n); break;
    case Op::Sigmoid: unary_backward<T, SigmoidF>(n); break;
    case Op::Silu: unary_backward<T, SiluF>(n); break;
    case Op::Gelu: gelu_backward(n); break;
    case Op::Sum:
    case Op::Mean: reduce_backward(n); break;
    case Op::Softmax: softmax_backward(n); break;
    case Op::LayerNorm: layer_norm_backward(n); break;
    case Op::ModulateLN: modulate_ln_backward(n); break;
    case Op::GatedAdd: gated_add_backward(n); break;
    case Op::Reshape: break;  // shares the gradient buffer with its input
    case Op::Permute: permute_backward(n); break;
    case Op::Slice: slice_backward(n); break;
    case Op::Concat: concat_backward(n); break;
    case Op::GatherRows: gather_rows_backward(n); break;
    case Op::Attention: attention_backward_node(tp, n); break;
    case Op::MseLoss:
    case Op::L1Loss: elementwise_loss_backward(n); break;
    case Op::Rodrigues: rodrigues_backward(n); break;
    case Op::KinematicChain: kinematic_chain_backward(tp, n); break;
    case Op::Skin: skin_backward(tp, n); break;
    case Op::Custom: n.custom(n); break;
    case Op::kCount: break;
  }
}

// ---------------------------------------------------------------------------

#define NN_OPS(T)                                                                                   \
  template Tensor<T> matmul(Tape<T>&, const Tensor<T>&, const Tensor<T>&, bool, bool);              \
  template Tensor<T> linear(Tape<T>&, const Tensor<T>&, const Tensor<T>&, const Tensor<T>*);        \
  template Tensor<T> add(Tape<T>&, const Tensor<T>&, const Tensor<T>&);                             \
  template Tensor<T> sub(Tape<T>&, const Tensor<T>&, const Tensor<T>&);                             \
  template Tensor<T> mul(Tape<T>&, const Tensor<T>&, const Tensor<T>&);                             \
  template Tensor<T> div(Tape<T>&, const Tensor<T>&, const Tensor<T>&);                             \
  template Tensor<T> scale(Tape<T>&, const Tensor<T>&, double, double);                             \
  template Tensor<T> exp(Tape<T>&, const Tensor<T>&);                                               \
  template Tensor<T> log(Tape<T>&, const Tensor<T>&);                                               \
  template Tensor<T> sqrt(Tape<T>&, const Tensor<T>&);                                              \
  template Tensor<T> abs(Tape<T>&, const Tensor<T>&);                                               \
  template Tensor<T> square(Tape<T>&, const Tensor<T>&);                                            \
  template Tensor<T> tanh(Tape<T>&, const Tensor<T>&);                                              \
  template Tensor<T> sigmoid(Tape<T>&, const Tensor<T>&);                                           \
  template Tensor<T> silu(Tape<T>&, const Tensor<T>&);                                              \
  template Tensor<T> gelu(Tape<T>&, const Tensor<T>&);                                              \
  template Tensor<T> sum(Tape<T>&, const Tensor<T>&, int);                                          \
  template Tensor<T> mean(Tape<T>&, const Tensor<T>&, int);                                         \
  template Tensor<T> sum_all(Tape<T>&, const Tensor<T>&);                                           \
  template Tensor<T> mean_all(Tape<T>&, const Tensor<T>&);                                          \
  template Tensor<T> softmax(Tape<T>&, const Tensor<T>&);                                           \
  template Tensor<T> layer_norm(Tape<T>&, const Tensor<T>&, double);                                \
  template Tensor<T> modulate_ln(Tape<T>&, const Tensor<T>&, const Tensor<T>&, const Tensor<T>&, double); \
  template Tensor<T> gated_add(Tape<T>&, const Tensor<T>&, const Tensor<T>&, const Tensor<T>&);        \
  template Tensor<T> reshape(Tape<T>&, const Tensor<T>&, const Shape&);                             \
  template Tensor<T> permute(Tape<T>&, const Tensor<T>&, std::initializer_list<int>);               \
  template Tensor<T> transpose(Tape<T>&, const Tensor<T>&, int, int);                               \
  template Tensor<T> slice(Tape<T>&, const Tensor<T>&, int, int, int);                              \
  template Tensor<T> concat(Tape<T>&, std::initializer_list<Tensor<T>>, int);                       \
  template Tensor<T> gather_rows(Tape<T>&, const Tensor<T>&, const int*, int);                      \
  template Tensor<T> attention(Tape<T>&, const Tensor<T>&, int);                                    \
  template Tensor<T> mse_loss(Tape<T>&, const Tensor<T>&, const Tensor<T>&);                        \
  template Tensor<T> l1_loss(Tape<T>&, const Tensor<T>&, const Tensor<T>&);                         \
  template Tensor<T> custom(Tape<T>&, std::initializer_list<Tensor<T>>, Tensor<T>, CustomBackward<T>, \
                            void*, double);                                                         \
  template void backward_node(Tape<T>&, const Node<T>&);
NN_OPS(float)
NN_OPS(double)
#undef NN_OPS

}  // namespace nn
