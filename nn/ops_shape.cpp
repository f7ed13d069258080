// nn/ops_shape.cpp — the shape ops: reshape (a view), permute and transpose, slice, concat,
// gather_rows (copies).
#include "nn/ops.h"

#include <cstring>
#include <string>

#include "nn/ops_internal.h"
#include "nn/parallel.h"

namespace nn {

using internal::AxisSplit;
using internal::fail;
using internal::normalise_axis;
using internal::Recorder;
using internal::split_at;

// ---------------------------------------------------------------------------
// reshape: a view (shares data and gradient); its node exists only to be printed.

// Nothing to do: the view shares its gradient buffer with its input.
template <typename T>
static void reshape_backward(Tape<T>&, const Node<T>&) {}

NN_OP(op_reshape, "reshape", reshape_backward);

template <typename T>
Tensor<T> reshape(Tape<T>& tp, const Tensor<T>& x, const Shape& s) {
  if (s.numel() != x.numel()) fail("reshape", "cannot view " + x.shape.str() + " as " + s.str());
  Tensor<T> y = x;
  y.shape = s;
  if (tp.grad_enabled() && x.grad) {
    Node<T> n;
    n.op = &op_reshape;
    n.n_in = 1;
    n.in[0] = x;
    n.out = y;
    if (tp.profile()) tp.profile()->add_forward(op_reshape, 0);  // counted; no work to time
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
  parallel_for(
      rows,
      [&](int64_t r) {
        const int64_t i2 = r % q.out[2], i1 = (r / q.out[2]) % q.out[1], i0 = r / (int64_t(q.out[2]) * q.out[1]);
        const int64_t base = i0 * q.in_stride[0] + i1 * q.in_stride[1] + i2 * q.in_stride[2];
        for (int64_t i3 = 0; i3 < q.out[3]; ++i3) f(r * q.out[3] + i3, base + i3 * q.in_stride[3]);
      },
      64);
}
}  // namespace

template <typename T>
static void permute_backward(Tape<T>&, const Node<T>& n) {
  const Tensor<T>& x = n.in[0];
  if (!x.grad) return;
  const Perm4 q = make_perm(x.shape, n.iarg);
  perm_for_each(q, [&](int64_t o, int64_t i) { x.grad[i] += n.out.grad[o]; });  // a bijection: one writer
}

NN_OP(op_permute, "permute", permute_backward);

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
  Recorder<T> r(tp, op_permute, {x});
  for (int d = 0; d < 4; ++d) r.node().iarg[d] = pv[d];
  Tensor<T> y = r.output(os);
  const Perm4 q = make_perm(x.shape, pv);
  perm_for_each(q, [&](int64_t o, int64_t i) { y.data[o] = x.data[i]; });
  return r.finish(0);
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
static void slice_backward(Tape<T>&, const Node<T>& n) {
  const Tensor<T>& x = n.in[0];
  if (!x.grad) return;
  const AxisSplit sp = split_at(x.shape, n.iarg[0]);
  const int start = n.iarg[1];
  const int64_t len = int64_t(n.iarg[2] - start) * sp.inner;
  parallel_for(
      sp.outer,
      [&](int64_t o) {
        T* gx = x.grad + (o * sp.n + start) * sp.inner;
        const T* g = n.out.grad + o * len;
        for (int64_t j = 0; j < len; ++j) gx[j] += g[j];
      },
      64);
}

NN_OP(op_slice, "slice", slice_backward);

template <typename T>
Tensor<T> slice(Tape<T>& tp, const Tensor<T>& x, int axis, int start, int end) {
  axis = normalise_axis("slice", x.shape, axis);
  if (start < 0 || end > x.shape.d[axis] || start > end)
    fail("slice", "range " + std::to_string(start) + ".." + std::to_string(end) + " out of bounds for axis " + std::to_string(axis) +
                      " of " + x.shape.str());
  const AxisSplit sp = split_at(x.shape, axis);
  Shape os = x.shape;
  os.d[axis] = end - start;
  Recorder<T> r(tp, op_slice, {x});
  r.node().iarg[0] = axis;
  r.node().iarg[1] = start;
  r.node().iarg[2] = end;
  Tensor<T> y = r.output(os);
  const int64_t len = int64_t(end - start) * sp.inner;
  parallel_for(
      sp.outer, [&](int64_t o) { std::memcpy(y.data + o * len, x.data + (o * sp.n + start) * sp.inner, sizeof(T) * size_t(len)); }, 64);
  return r.finish(0);
}

// ---------------------------------------------------------------------------
// concat: iarg = {axis}

template <typename T>
static void concat_backward(Tape<T>&, const Node<T>& n) {
  const int axis = n.iarg[0];
  const AxisSplit so = split_at(n.out.shape, axis);
  int64_t at = 0;
  for (int k = 0; k < n.n_in; ++k) {
    const Tensor<T>& t = n.in[k];
    const int64_t len = int64_t(t.shape.d[axis]) * so.inner;
    if (t.grad)
      parallel_for(
          so.outer,
          [&](int64_t o) {
            const T* g = n.out.grad + o * so.n * so.inner + at;
            T* gt = t.grad + o * len;
            for (int64_t j = 0; j < len; ++j) gt[j] += g[j];
          },
          64);
    at += len;
  }
}

NN_OP(op_concat, "concat", concat_backward);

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
  Recorder<T> r(tp, op_concat, xs);
  r.node().iarg[0] = axis;
  Tensor<T> y = r.output(os);
  const AxisSplit so = split_at(os, axis);
  int64_t at = 0;
  for (const Tensor<T>& t : xs) {
    const int64_t len = int64_t(t.shape.d[axis]) * so.inner;
    parallel_for(
        so.outer, [&](int64_t o) { std::memcpy(y.data + o * so.n * so.inner + at, t.data + o * len, sizeof(T) * size_t(len)); }, 64);
    at += len;
  }
  return r.finish(0);
}

// ---------------------------------------------------------------------------
// gather_rows: table [V, D], idx [n] -> [n, D]; index = a copy of idx

template <typename T>
static void gather_rows_backward(Tape<T>&, const Node<T>& n) {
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

NN_OP(op_gather_rows, "gather_rows", gather_rows_backward);

template <typename T>
Tensor<T> gather_rows(Tape<T>& tp, const Tensor<T>& table, const int* idx, int n) {
  if (table.ndim() != 2) fail("gather_rows", "table must be [V, D], got " + table.shape.str());
  const int V = table.dim(0), D = table.dim(1);
  for (int i = 0; i < n; ++i)
    if (idx[i] < 0 || idx[i] >= V) fail("gather_rows", "index " + std::to_string(idx[i]) + " out of range for " + table.shape.str());
  Recorder<T> r(tp, op_gather_rows, {table});
  Tensor<T> y = r.output(Shape{n, D});
  if (r.active()) {
    int* copy = tp.arena().template alloc<int>(n);
    std::memcpy(copy, idx, sizeof(int) * size_t(n));
    r.node().index = copy;
  }
  parallel_for(
      n, [&](int64_t i) { std::memcpy(y.data + i * D, table.data + int64_t(idx[i]) * D, sizeof(T) * size_t(D)); }, 64);
  return r.finish(0);
}

// ---------------------------------------------------------------------------

#define NN_SHAPE_OPS(T)                                                               \
  template Tensor<T> reshape(Tape<T>&, const Tensor<T>&, const Shape&);               \
  template Tensor<T> permute(Tape<T>&, const Tensor<T>&, std::initializer_list<int>); \
  template Tensor<T> transpose(Tape<T>&, const Tensor<T>&, int, int);                 \
  template Tensor<T> slice(Tape<T>&, const Tensor<T>&, int, int, int);                \
  template Tensor<T> concat(Tape<T>&, std::initializer_list<Tensor<T>>, int);         \
  template Tensor<T> gather_rows(Tape<T>&, const Tensor<T>&, const int*, int);
NN_SHAPE_OPS(float)
NN_SHAPE_OPS(double)
#undef NN_SHAPE_OPS

}  // namespace nn
