// nn/ops_reduce.cpp — reductions and normalisation: sum, mean, softmax, layer_norm, and the fused
// adaLN pieces of the DiT blocks (modulate_ln, gated_add).
#include "nn/ops.h"

#include <cmath>

#include "nn/ops_internal.h"
#include "nn/parallel.h"

namespace nn {

using internal::AxisSplit;
using internal::fail;
using internal::kGrain;
using internal::normalise_axis;
using internal::Recorder;
using internal::split_at;

// ---------------------------------------------------------------------------
// sum / mean over one axis; iarg = {axis}; farg = {1 or 1/n}

namespace {
template <typename T>
void reduce_backward(Tape<T>&, const Node<T>& n) {
  const Tensor<T>& x = n.in[0];
  if (!x.grad) return;
  const AxisSplit sp = split_at(x.shape, n.iarg[0]);
  const T factor = T(n.farg[0]);
  const T* G = n.out.grad;
  parallel_for(
      x.numel(),
      [&](int64_t j) {
        const int64_t i = j % sp.inner, o = j / (sp.n * sp.inner);
        x.grad[j] += factor * G[o * sp.inner + i];
      },
      kGrain);
}

NN_OP(op_sum, "sum", reduce_backward);
NN_OP(op_mean, "mean", reduce_backward);

template <typename T>
Tensor<T> reduce(Tape<T>& tp, const OpDef& op, const Tensor<T>& x, int axis) {
  axis = normalise_axis(op.name, x.shape, axis);
  const AxisSplit sp = split_at(x.shape, axis);
  Shape os;
  for (int d = 0; d < x.ndim(); ++d)
    if (d != axis) os.d[os.ndim++] = x.shape.d[d];
  if (os.ndim == 0) os = Shape{1};
  Recorder<T> r(tp, op, {x});
  r.node().iarg[0] = axis;
  const double factor = &op == &op_mean ? 1.0 / double(sp.n) : 1.0;
  r.node().farg[0] = factor;
  Tensor<T> y = r.output(os);
  parallel_for(
      sp.outer * sp.inner,
      [&](int64_t oi) {
        const int64_t o = oi / sp.inner, i = oi % sp.inner;
        const T* p = x.data + o * sp.n * sp.inner + i;
        double s = 0;
        for (int64_t k = 0; k < sp.n; ++k) s += double(p[k * sp.inner]);
        y.data[oi] = T(s * factor);
      },
      256);
  return r.finish(double(x.numel()));
}

}  // namespace

template <typename T>
Tensor<T> sum(Tape<T>& tp, const Tensor<T>& x, int axis) {
  return reduce(tp, op_sum, x, axis);
}
template <typename T>
Tensor<T> mean(Tape<T>& tp, const Tensor<T>& x, int axis) {
  return reduce(tp, op_mean, x, axis);
}
template <typename T>
Tensor<T> sum_all(Tape<T>& tp, const Tensor<T>& x) {
  return reduce(tp, op_sum, reshape(tp, x, Shape{int(x.numel())}), 0);
}
template <typename T>
Tensor<T> mean_all(Tape<T>& tp, const Tensor<T>& x) {
  return reduce(tp, op_mean, reshape(tp, x, Shape{int(x.numel())}), 0);
}

// ---------------------------------------------------------------------------
// softmax over the last axis; saved = nothing (the output is kept in out.data)

template <typename T>
static void softmax_backward(Tape<T>&, const Node<T>& n) {
  const Tensor<T>& x = n.in[0];
  if (!x.grad) return;
  const int64_t C = x.dim(-1), rows = x.numel() / C;
  parallel_for(
      rows,
      [&](int64_t i) {
        const T* y = n.out.data + i * C;
        const T* g = n.out.grad + i * C;
        double dot = 0;
        for (int64_t j = 0; j < C; ++j) dot += double(g[j]) * double(y[j]);
        for (int64_t j = 0; j < C; ++j) x.grad[i * C + j] += y[j] * (g[j] - T(dot));
      },
      64);
}

NN_OP(op_softmax, "softmax", softmax_backward);

template <typename T>
Tensor<T> softmax(Tape<T>& tp, const Tensor<T>& x) {
  if (x.ndim() < 1) fail("softmax", "empty shape");
  const int64_t C = x.dim(-1), rows = x.numel() / C;
  Recorder<T> r(tp, op_softmax, {x});
  Tensor<T> y = r.output(x.shape);
  parallel_for(
      rows,
      [&](int64_t i) {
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
      },
      64);
  return r.finish(5.0 * double(x.numel()));
}

// ---------------------------------------------------------------------------
// layer_norm over the last axis; farg = {eps}; saved = [rows, 2] (mean, 1/std)

// Mean and 1 / sqrt(variance + eps) of one row of C values, in double (layer_norm and
// modulate_ln share it, so their normalised values are the same to the bit).
// The sums are vectorised (omp simd: a few partial sums, in an order fixed at compile time,
// so the same on any thread count).
template <typename T>
static void row_stats(const T* xr, int64_t C, double eps, double& m, double& rstd) {
  double sum = 0;
#pragma omp simd reduction(+ : sum)
  for (int64_t j = 0; j < C; ++j) sum += double(xr[j]);
  const double mean = sum / double(C);
  double v = 0;
#pragma omp simd reduction(+ : v)
  for (int64_t j = 0; j < C; ++j) v += (double(xr[j]) - mean) * (double(xr[j]) - mean);
  m = mean;
  rstd = 1.0 / std::sqrt(v / double(C) + eps);
}

template <typename T>
static void layer_norm_backward(Tape<T>&, const Node<T>& n) {
  const Tensor<T>& x = n.in[0];
  if (!x.grad) return;
  const int64_t C = x.dim(-1), rows = x.numel() / C;
  // dx = rstd * (g - mean(g) - xhat * mean(g * xhat)), xhat = the output.
  parallel_for(
      rows,
      [&](int64_t i) {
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
      },
      64);
}

NN_OP(op_layer_norm, "layer_norm", layer_norm_backward);

template <typename T>
Tensor<T> layer_norm(Tape<T>& tp, const Tensor<T>& x, double eps) {
  if (x.ndim() < 1) fail("layer_norm", "empty shape");
  const int64_t C = x.dim(-1), rows = x.numel() / C;
  Recorder<T> r(tp, op_layer_norm, {x});
  r.node().farg[0] = eps;
  Tensor<T> y = r.output(x.shape);
  T* stats = r.active() ? tp.arena().template alloc<T>(2 * rows) : nullptr;
  r.node().saved = stats;
  parallel_for(
      rows,
      [&](int64_t i) {
        const T* xr = x.data + i * C;
        double m, rstd;
        row_stats(xr, C, eps, m, rstd);
        T* yr = y.data + i * C;
#pragma omp simd
        for (int64_t j = 0; j < C; ++j) yr[j] = T((double(xr[j]) - m) * rstd);
        if (stats) {
          stats[2 * i] = T(m);
          stats[2 * i + 1] = T(rstd);
        }
      },
      64);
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

// One row of modulate_ln's backward (token `row` of sample s): xhat and gh = g (1 + scale)
// computed once; shift and scale gradients added (the caller runs a sample's tokens in
// order); then dx = rstd * (gh - mean(gh) - xhat * mean(gh * xhat)), the two means
// vectorised as row_stats' sums. xh: C scratch values.
template <typename T>
static void modulate_ln_row(const Node<T>& n, int64_t s, int64_t row, int64_t C, T* xh) {
  const Tensor<T>& x = n.in[0];
  const Tensor<T>& shift = n.in[1];
  const Tensor<T>& scale = n.in[2];
  const T* g = n.out.grad + row * C;
  const T* xr = x.data + row * C;
  const T* sc = scale.data + s * C;
  const double mean = double(n.saved[2 * row]), rstd = double(n.saved[2 * row + 1]);
#pragma omp simd
  for (int64_t j = 0; j < C; ++j) xh[j] = T((double(xr[j]) - mean) * rstd);
  if (T* gs = shift.grad)
#pragma omp simd
    for (int64_t j = 0; j < C; ++j) gs[s * C + j] += g[j];
  if (T* gs = scale.grad)
#pragma omp simd
    for (int64_t j = 0; j < C; ++j) gs[s * C + j] += g[j] * xh[j];
  if (!x.grad) return;
  double mg = 0, mgx = 0;
#pragma omp simd reduction(+ : mg, mgx)
  for (int64_t j = 0; j < C; ++j) {
    const double gh = double(g[j]) * (double(sc[j]) + 1.0);
    mg += gh;
    mgx += gh * double(xh[j]);
  }
  mg /= double(C);
  mgx /= double(C);
  T* dx = x.grad + row * C;
#pragma omp simd
  for (int64_t j = 0; j < C; ++j) {
    const double gh = double(g[j]) * (double(sc[j]) + 1.0);
    dx[j] += T(rstd * (gh - mg - double(xh[j]) * mgx));
  }
}

// One task per sample (the one writer of its shift and scale gradients), its tokens in
// order: each row's values read once for all three gradients.
template <typename T>
static void modulate_ln_backward(Tape<T>& tp, const Node<T>& n) {
  const Tensor<T>& x = n.in[0];
  const int64_t N = x.dim(0), Tk = x.dim(1), C = x.dim(2);
  if (!x.grad && !n.in[1].grad && !n.in[2].grad) return;
  const Arena::Mark m = tp.arena().mark();
  T* xh = tp.arena().template alloc<T>(N * C);  // per sample: one row's xhat
  parallel_for(N, [&](int64_t s) {
    for (int64_t t = 0; t < Tk; ++t) modulate_ln_row(n, s, s * Tk + t, C, xh + s * C);
  });
  tp.arena().rewind(m);
}

NN_OP(op_modulate_ln, "modulate_ln", modulate_ln_backward);

template <typename T>
Tensor<T> modulate_ln(Tape<T>& tp, const Tensor<T>& x, const Tensor<T>& shift, const Tensor<T>& scale, double eps) {
  check_modulation("modulate_ln", x, shift, &scale);
  const int64_t N = x.dim(0), Tk = x.dim(1), C = x.dim(2);
  Recorder<T> r(tp, op_modulate_ln, {x, shift, scale});
  r.node().farg[0] = eps;
  Tensor<T> y = r.output(x.shape);
  T* stats = r.active() ? tp.arena().template alloc<T>(2 * N * Tk) : nullptr;
  r.node().saved = stats;
  parallel_for(
      N * Tk,
      [&](int64_t i) {
        const T* xr = x.data + i * C;
        const T* sh = shift.data + (i / Tk) * C;
        const T* sc = scale.data + (i / Tk) * C;
        double m, rstd;
        row_stats(xr, C, eps, m, rstd);
        T* yr = y.data + i * C;
#pragma omp simd
        for (int64_t j = 0; j < C; ++j) {
          const T xh = T((double(xr[j]) - m) * rstd);
          yr[j] = xh * (sc[j] + T(1)) + sh[j];  // the order of layer_norm, scale(1, 1), mul, add
        }
        if (stats) {
          stats[2 * i] = T(m);
          stats[2 * i + 1] = T(rstd);
        }
      },
      64);
  return r.finish(8.0 * double(x.numel()));
}

// One task per sample (the one writer of its gate's gradient), its tokens in order: each
// row of the output's gradient read once for all three gradients.
template <typename T>
static void gated_add_backward(Tape<T>&, const Node<T>& n) {
  const Tensor<T>& x = n.in[0];
  const Tensor<T>& gate = n.in[1];
  const Tensor<T>& h = n.in[2];
  const int64_t N = x.dim(0), Tk = x.dim(1), C = x.dim(2);
  parallel_for(N, [&](int64_t s) {
    const T* gt = gate.data + s * C;
    for (int64_t t = 0; t < Tk; ++t) {
      const int64_t o = (s * Tk + t) * C;
      const T* g = n.out.grad + o;
      if (T* gx = x.grad)
#pragma omp simd
        for (int64_t j = 0; j < C; ++j) gx[o + j] += g[j];
      if (T* gh = h.grad)
#pragma omp simd
        for (int64_t j = 0; j < C; ++j) gh[o + j] += gt[j] * g[j];
      if (T* gg = gate.grad)
#pragma omp simd
        for (int64_t j = 0; j < C; ++j) gg[s * C + j] += g[j] * h.data[o + j];
    }
  });
}

NN_OP(op_gated_add, "gated_add", gated_add_backward);

template <typename T>
Tensor<T> gated_add(Tape<T>& tp, const Tensor<T>& x, const Tensor<T>& gate, const Tensor<T>& h) {
  check_modulation<T>("gated_add", x, gate, nullptr);
  if (h.shape != x.shape) fail("gated_add", "h " + h.shape.str() + " does not match x " + x.shape.str());
  const int64_t Tk = x.dim(1), C = x.dim(2);
  Recorder<T> r(tp, op_gated_add, {x, gate, h});
  Tensor<T> y = r.output(x.shape);
  parallel_for(
      x.dim(0) * Tk,
      [&](int64_t row) {
        const T* gr = gate.data + (row / Tk) * C;
#pragma omp simd
        for (int64_t j = 0; j < C; ++j) y.data[row * C + j] = x.data[row * C + j] + gr[j] * h.data[row * C + j];
      },
      64);
  return r.finish(2.0 * double(x.numel()));
}

// ---------------------------------------------------------------------------

#define NN_REDUCE_OPS(T)                                                                                  \
  template Tensor<T> sum(Tape<T>&, const Tensor<T>&, int);                                                \
  template Tensor<T> mean(Tape<T>&, const Tensor<T>&, int);                                               \
  template Tensor<T> sum_all(Tape<T>&, const Tensor<T>&);                                                 \
  template Tensor<T> mean_all(Tape<T>&, const Tensor<T>&);                                                \
  template Tensor<T> softmax(Tape<T>&, const Tensor<T>&);                                                 \
  template Tensor<T> layer_norm(Tape<T>&, const Tensor<T>&, double);                                      \
  template Tensor<T> modulate_ln(Tape<T>&, const Tensor<T>&, const Tensor<T>&, const Tensor<T>&, double); \
  template Tensor<T> gated_add(Tape<T>&, const Tensor<T>&, const Tensor<T>&, const Tensor<T>&);
NN_REDUCE_OPS(float)
NN_REDUCE_OPS(double)
#undef NN_REDUCE_OPS

}  // namespace nn
