// nn/ops_elementwise.cpp — the elementwise ops: broadcasting add, sub, mul, div; exp, log, ..., gelu; scale.
#include "nn/ops.h"

#include <cmath>
#include <type_traits>

#include "nn/kernels.h"
#include "nn/ops_internal.h"
#include "nn/parallel.h"
#include "nn/simd_avx2.h"

namespace nn {

using internal::fail;
using internal::kGrain;
using internal::Recorder;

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

Bcast make_bcast(const char* op, const Shape& a, const Shape& b) {
  Bcast bc;
  bc.same = a == b;
  const Shape pa = a.padded4(), pb = b.padded4();
  bc.out.ndim = a.ndim > b.ndim ? a.ndim : b.ndim;
  for (int d = 0; d < 4; ++d) {
    const int x = pa.d[d], y = pb.d[d];
    if (x != y && x != 1 && y != 1) fail(op, "shapes " + a.str() + " and " + b.str() + " do not broadcast");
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
    parallel_for(
        n, [&](int64_t i) { f(i, i, i); }, kGrain);
    return;
  }
  const int64_t rows = int64_t(o[0]) * o[1] * o[2];
  parallel_for(
      rows,
      [&](int64_t r) {
        const int64_t i2 = r % o[2], i1 = (r / o[2]) % o[1], i0 = r / (int64_t(o[2]) * o[1]);
        const int64_t a0 = i0 * bc.sa[0] + i1 * bc.sa[1] + i2 * bc.sa[2];
        const int64_t b0 = i0 * bc.sb[0] + i1 * bc.sb[1] + i2 * bc.sb[2];
        for (int64_t i3 = 0; i3 < o[3]; ++i3) f(r * o[3] + i3, a0 + i3 * bc.sa[3], b0 + i3 * bc.sb[3]);
      },
      kGrain / (o[3] > 0 ? o[3] : 1));
}

// The result coordinates [lo[d], hi[d]) along dims d < dims that read element `index` of
// X's first `dims` dims (padded shape px, strides sx): all of a broadcast dim, else one.
void reader_range(int64_t index, int dims, const Shape& px, const int64_t* sx, const int* o, int* lo, int* hi) {
  for (int d = dims - 1; d >= 0; --d) {
    const int c = int(index % px.d[d]);
    index /= px.d[d];
    const bool broadcast = sx[d] == 0 && o[d] != 1;
    lo[d] = broadcast ? 0 : c;
    hi[d] = broadcast ? o[d] : c + 1;
  }
}

// For operand X (strides sx, padded shape px): gx[ix] += sum over the result
// elements that read X[ix] of contrib(oi, ia, ib). Parallel over X's elements, so
// each gradient element has one writer and a fixed summation order.
template <typename T, class F>
void bcast_reduce(const Bcast& bc, const Shape& px, const int64_t* sx, T* gx, F&& contrib) {
  if (bc.same) {
    parallel_for(
        int64_t(bc.o[0]) * bc.o[1] * bc.o[2] * bc.o[3], [&](int64_t i) { gx[i] += contrib(i, i, i); }, kGrain);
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
    parallel_for(
        rows,
        [&](int64_t r) {
          int lo[3], hi[3];
          reader_range(r, 3, px, sx, o, lo, hi);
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
                  for (int c = c0; c < c1; ++c) acc[c - c0] += double(contrib(orow + c, arow + c * bc.sa[3], brow + c * bc.sb[3]));
                }
            for (int c = c0; c < c1; ++c) gx[r * L + c] += T(acc[c - c0]);
          }
        },
        1 + kGrain / 16 / (int64_t(L) * (int64_t(o[0]) * o[1] * o[2] * o[3] / px.numel()) + 1));
    return;
  }
  parallel_for(
      px.numel(),
      [&](int64_t ix) {
        int lo[4], hi[4];
        reader_range(ix, 4, px, sx, o, lo, hi);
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
      },
      kGrain / 16);
}

// Each binary op is f(a, b) and the gradient's share for each operand, da and db, given
// the output's gradient g.
template <typename T>
struct AddF {
  static T f(T a, T b) { return a + b; }
  static T da(T g, T, T) { return g; }
  static T db(T g, T, T) { return g; }
};
template <typename T>
struct SubF {
  static T f(T a, T b) { return a - b; }
  static T da(T g, T, T) { return g; }
  static T db(T g, T, T) { return -g; }
};
template <typename T>
struct MulF {
  static T f(T a, T b) { return a * b; }
  static T da(T g, T, T b) { return g * b; }
  static T db(T g, T a, T) { return g * a; }
};
template <typename T>
struct DivF {
  static T f(T a, T b) { return a / b; }
  static T da(T g, T, T b) { return g / b; }
  static T db(T g, T a, T b) { return -g * a / (b * b); }
};

template <template <typename> class F, typename T>
void binary_backward(Tape<T>&, const Node<T>& n) {
  const Tensor<T>& a = n.in[0];
  const Tensor<T>& b = n.in[1];
  const Bcast bc = make_bcast(n.op->name, a.shape, b.shape);
  const T* A = a.data;
  const T* B = b.data;
  const T* G = n.out.grad;
  if (a.grad)
    bcast_reduce(bc, a.shape.padded4(), bc.sa, a.grad, [&](int64_t o, int64_t i, int64_t j) { return F<T>::da(G[o], A[i], B[j]); });
  if (b.grad)
    bcast_reduce(bc, b.shape.padded4(), bc.sb, b.grad, [&](int64_t o, int64_t i, int64_t j) { return F<T>::db(G[o], A[i], B[j]); });
}

template <template <typename> class F, typename T>
Tensor<T> binary(Tape<T>& tp, const OpDef& op, const Tensor<T>& a, const Tensor<T>& b) {
  const Bcast bc = make_bcast(op.name, a.shape, b.shape);
  Recorder<T> r(tp, op, {a, b});
  Tensor<T> y = r.output(bc.out);
  const T* A = a.data;
  const T* B = b.data;
  T* Y = y.data;
  bcast_for_each(bc, [&](int64_t o, int64_t i, int64_t j) { Y[o] = F<T>::f(A[i], B[j]); });
  return r.finish(double(y.numel()));
}

NN_OP(op_add, "add", binary_backward<AddF>);
NN_OP(op_sub, "sub", binary_backward<SubF>);
NN_OP(op_mul, "mul", binary_backward<MulF>);
NN_OP(op_div, "div", binary_backward<DivF>);

}  // namespace

template <typename T>
Tensor<T> add(Tape<T>& tp, const Tensor<T>& a, const Tensor<T>& b) {
  return binary<AddF>(tp, op_add, a, b);
}
template <typename T>
Tensor<T> sub(Tape<T>& tp, const Tensor<T>& a, const Tensor<T>& b) {
  return binary<SubF>(tp, op_sub, a, b);
}
template <typename T>
Tensor<T> mul(Tape<T>& tp, const Tensor<T>& a, const Tensor<T>& b) {
  return binary<MulF>(tp, op_mul, a, b);
}
template <typename T>
Tensor<T> div(Tape<T>& tp, const Tensor<T>& a, const Tensor<T>& b) {
  return binary<DivF>(tp, op_div, a, b);
}

// ---------------------------------------------------------------------------
// Elementwise unary ops. Each is a pair f(x) and f'(x) given x and y = f(x).

namespace {

template <typename T>
struct ExpF {
  static T f(T x) { return std::exp(x); }
  static T df(T, T y) { return y; }
};
template <typename T>
struct LogF {
  static T f(T x) { return std::log(x); }
  static T df(T x, T) { return T(1) / x; }
};
template <typename T>
struct SqrtF {
  static T f(T x) { return std::sqrt(x); }
  static T df(T, T y) { return T(0.5) / y; }
};
template <typename T>
struct AbsF {
  static T f(T x) { return std::abs(x); }
  static T df(T x, T) { return T((x > 0) - (x < 0)); }
};
template <typename T>
struct SquareF {
  static T f(T x) { return x * x; }
  static T df(T x, T) { return T(2) * x; }
};
template <typename T>
struct TanhF {
  static T f(T x) { return std::tanh(x); }
  static T df(T, T y) { return T(1) - y * y; }
};
template <typename T>
struct SigmoidF {
  static T f(T x) { return x >= 0 ? T(1) / (T(1) + std::exp(-x)) : std::exp(x) / (T(1) + std::exp(x)); }
  static T df(T, T y) { return y * (T(1) - y); }
};
template <typename T>
struct SiluF {
  static T f(T x) { return x * SigmoidF<T>::f(x); }
  static T df(T x, T) {
    const T s = SigmoidF<T>::f(x);
    return s * (T(1) + x * (T(1) - s));
  }
};
// GELU, tanh form: 0.5 x (1 + tanh(u)), u = sqrt(2/pi) (x + 0.044715 x^3), with
// tanh(u) = 1 - 2 / (exp(2u) + 1): one exp (vectorised, exp_array) instead of libm's
// slower tanh (exact in exact arithmetic, within a few ulp of tanh in absolute terms,
// right at +-inf). Evaluated in blocks: the exps of a block first, then the rest.
template <typename T>
struct Gelu {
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
void gelu_backward(Tape<T>& tp, const Node<T>& nd) {
  const Tensor<T>& x = nd.in[0];
  if (!x.grad) return;
  const int64_t n = x.numel(), B = Gelu<T>::kBlock, blocks = (n + B - 1) / B;
  const bool simd = std::is_same<T, float>::value && !tp.reference_kernels && avx2::available();
  const bool fresh = nd.fresh & 1u;  // x's gradient assigned, not added to (nn/tape.h)
  parallel_for(
      blocks,
      [&](int64_t b) {
        const int64_t i0 = b * B, m = n - i0 < B ? n - i0 : B;
        if (simd)
          return avx2::gelu_backward(reinterpret_cast<const float*>(x.data + i0), reinterpret_cast<const float*>(nd.out.grad + i0),
                                     reinterpret_cast<float*>(x.grad + i0), m, !fresh);
        T e[Gelu<T>::kBlock] = {};  // (zeroed: only e[0, m) is used, but the compiler cannot see that)
        Gelu<T>::exps(x.data + i0, e, m);
        for (int64_t j = 0; j < m; ++j) {
          const T d = nd.out.grad[i0 + j] * Gelu<T>::df(x.data[i0 + j], e[j]);
          x.grad[i0 + j] = fresh ? d : x.grad[i0 + j] + d;
        }
      },
      kGrain / B);
}

template <template <typename> class F, typename T>
void unary_backward(Tape<T>&, const Node<T>& n) {
  const Tensor<T>& x = n.in[0];
  if (!x.grad) return;
  const T* X = x.data;
  const T* Y = n.out.data;
  const T* G = n.out.grad;
  T* GX = x.grad;
  parallel_for(
      x.numel(), [&](int64_t i) { GX[i] += G[i] * F<T>::df(X[i], Y[i]); }, kGrain);
}

template <template <typename> class F, typename T>
Tensor<T> unary(Tape<T>& tp, const OpDef& op, const Tensor<T>& x, double flops_per_element) {
  Recorder<T> r(tp, op, {x});
  Tensor<T> y = r.output(x.shape);
  const T* X = x.data;
  T* Y = y.data;
  parallel_for(
      x.numel(), [&](int64_t i) { Y[i] = F<T>::f(X[i]); }, kGrain);
  return r.finish(flops_per_element * double(x.numel()));
}

NN_OP(op_exp, "exp", unary_backward<ExpF>);
NN_OP(op_log, "log", unary_backward<LogF>);
NN_OP(op_sqrt, "sqrt", unary_backward<SqrtF>);
NN_OP(op_abs, "abs", unary_backward<AbsF>);
NN_OP(op_square, "square", unary_backward<SquareF>);
NN_OP(op_tanh, "tanh", unary_backward<TanhF>);
NN_OP(op_sigmoid, "sigmoid", unary_backward<SigmoidF>);
NN_OP(op_silu, "silu", unary_backward<SiluF>);
NN_OP_ASSIGNING(op_gelu, "gelu", gelu_backward, 1u);

}  // namespace
template <typename T>
Tensor<T> gelu(Tape<T>& tp, const Tensor<T>& x) {
  Recorder<T> r(tp, op_gelu, {x});
  Tensor<T> y = r.output(x.shape);
  const int64_t n = x.numel(), B = Gelu<T>::kBlock, blocks = (n + B - 1) / B;
  const bool simd = std::is_same<T, float>::value && !tp.reference_kernels && avx2::available();
  parallel_for(
      blocks,
      [&](int64_t b) {
        const int64_t i0 = b * B, m = n - i0 < B ? n - i0 : B;
        if (simd) return avx2::gelu(reinterpret_cast<const float*>(x.data + i0), reinterpret_cast<float*>(y.data + i0), m);
        T e[Gelu<T>::kBlock] = {};  // (zeroed: only e[0, m) is used, but the compiler cannot see that)
        Gelu<T>::exps(x.data + i0, e, m);
        for (int64_t j = 0; j < m; ++j) y.data[i0 + j] = Gelu<T>::f(x.data[i0 + j], e[j]);
      },
      kGrain / B);
  return r.finish(8.0 * double(n));
}

template <typename T>
Tensor<T> exp(Tape<T>& tp, const Tensor<T>& x) {
  return unary<ExpF>(tp, op_exp, x, 1);
}
template <typename T>
Tensor<T> log(Tape<T>& tp, const Tensor<T>& x) {
  return unary<LogF>(tp, op_log, x, 1);
}
template <typename T>
Tensor<T> sqrt(Tape<T>& tp, const Tensor<T>& x) {
  return unary<SqrtF>(tp, op_sqrt, x, 1);
}
template <typename T>
Tensor<T> abs(Tape<T>& tp, const Tensor<T>& x) {
  return unary<AbsF>(tp, op_abs, x, 1);
}
template <typename T>
Tensor<T> square(Tape<T>& tp, const Tensor<T>& x) {
  return unary<SquareF>(tp, op_square, x, 1);
}
template <typename T>
Tensor<T> tanh(Tape<T>& tp, const Tensor<T>& x) {
  return unary<TanhF>(tp, op_tanh, x, 1);
}
template <typename T>
Tensor<T> sigmoid(Tape<T>& tp, const Tensor<T>& x) {
  return unary<SigmoidF>(tp, op_sigmoid, x, 4);
}
template <typename T>
Tensor<T> silu(Tape<T>& tp, const Tensor<T>& x) {
  return unary<SiluF>(tp, op_silu, x, 5);
}

// ---------------------------------------------------------------------------
// scale: alpha * x + beta; farg = {alpha, beta}

template <typename T>
static void scale_backward(Tape<T>&, const Node<T>& n) {
  const Tensor<T>& x = n.in[0];
  if (!x.grad) return;
  const T a = T(n.farg[0]);
  parallel_for(
      x.numel(), [&](int64_t i) { x.grad[i] += a * n.out.grad[i]; }, kGrain);
}

NN_OP(op_scale, "scale", scale_backward);

template <typename T>
Tensor<T> scale(Tape<T>& tp, const Tensor<T>& x, double alpha, double beta) {
  Recorder<T> r(tp, op_scale, {x});
  r.node().farg[0] = alpha;
  r.node().farg[1] = beta;
  Tensor<T> y = r.output(x.shape);
  const T a = T(alpha), b = T(beta);
  parallel_for(
      x.numel(), [&](int64_t i) { y.data[i] = a * x.data[i] + b; }, kGrain);
  return r.finish(2.0 * double(x.numel()));
}

// ---------------------------------------------------------------------------

#define NN_ELEMENTWISE_OPS(T)                                           \
  template Tensor<T> add(Tape<T>&, const Tensor<T>&, const Tensor<T>&); \
  template Tensor<T> sub(Tape<T>&, const Tensor<T>&, const Tensor<T>&); \
  template Tensor<T> mul(Tape<T>&, const Tensor<T>&, const Tensor<T>&); \
  template Tensor<T> div(Tape<T>&, const Tensor<T>&, const Tensor<T>&); \
  template Tensor<T> scale(Tape<T>&, const Tensor<T>&, double, double); \
  template Tensor<T> exp(Tape<T>&, const Tensor<T>&);                   \
  template Tensor<T> log(Tape<T>&, const Tensor<T>&);                   \
  template Tensor<T> sqrt(Tape<T>&, const Tensor<T>&);                  \
  template Tensor<T> abs(Tape<T>&, const Tensor<T>&);                   \
  template Tensor<T> square(Tape<T>&, const Tensor<T>&);                \
  template Tensor<T> tanh(Tape<T>&, const Tensor<T>&);                  \
  template Tensor<T> sigmoid(Tape<T>&, const Tensor<T>&);               \
  template Tensor<T> silu(Tape<T>&, const Tensor<T>&);                  \
  template Tensor<T> gelu(Tape<T>&, const Tensor<T>&);
NN_ELEMENTWISE_OPS(float)
NN_ELEMENTWISE_OPS(double)
#undef NN_ELEMENTWISE_OPS

}  // namespace nn
