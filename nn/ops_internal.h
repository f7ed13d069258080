// nn/ops_internal.h — what the op implementations share (not a public header).
#pragma once

#include <chrono>
#include <cstring>
#include <initializer_list>
#include <stdexcept>
#include <string>

#include "nn/kernels.h"
#include "nn/tape.h"

namespace nn {
namespace internal {

using Clock = std::chrono::steady_clock;

[[noreturn]] inline void fail(const char* op, const std::string& what) { throw std::invalid_argument(std::string(op) + ": " + what); }

// Builds the node of one op call: decides whether a gradient is needed, makes the
// output (with a gradient buffer when it is, zeroed late: nn/tape.h), and pushes the node
// at the end.
template <typename T>
class Recorder {
 public:
  Recorder(Tape<T>& tp, const OpDef& op, std::initializer_list<Tensor<T>> ins) : tp_(tp) {
    node_.op = &op;
    bool any = false;
    for (const Tensor<T>& t : ins) {
      if (node_.n_in == kMaxInputs) fail(op.name, "too many inputs");
      node_.in[node_.n_in++] = t;
      any = any || t.grad != nullptr;
    }
    active_ = tp.grad_enabled() && any;
    if (active_ && tp.profile()) t0_ = Clock::now();
  }
  bool active() const { return active_; }
  Node<T>& node() { return node_; }
  Tensor<T> output(const Shape& s) {
    Tensor<T> t = tp_.empty(s);
    if (active_) t.grad = tp_.grad_buffer(s.numel());
    node_.out = t;
    return t;
  }
  Tensor<T> finish(double flops) {
    if (active_) {
      node_.flops = flops;
      if (TapeProfile* p = tp_.profile()) {
        node_.fwd_seconds = std::chrono::duration<double>(Clock::now() - t0_).count();
        p->add_forward(*node_.op, node_.fwd_seconds);
      }
      tp_.push(node_);
    }
    return node_.out;
  }

 private:
  Tape<T>& tp_;
  Node<T> node_;
  bool active_ = false;
  Clock::time_point t0_;
};

template <typename T>
inline void gemm_any(bool reference, bool ta, bool tb, int M, int N, int K, const T* A, int lda, const T* B, int ldb, T beta, T* C,
                     int ldc) {
  if (reference)
    gemm_reference<T>(ta, tb, M, N, K, T(1), A, lda, B, ldb, beta, C, ldc);
  else
    gemm<T>(ta, tb, M, N, K, T(1), A, lda, B, ldb, beta, C, ldc);
}

constexpr int64_t kGrain = 1 << 14;  // elementwise loops below this run serially

// One axis of a shape seen as [outer, n, inner] (sum, mean, slice, concat).
struct AxisSplit {
  int64_t outer, n, inner;
};
inline AxisSplit split_at(const Shape& s, int axis) {
  AxisSplit a{1, s.d[axis], 1};
  for (int d = 0; d < axis; ++d) a.outer *= s.d[d];
  for (int d = axis + 1; d < s.ndim; ++d) a.inner *= s.d[d];
  return a;
}
// axis, or axis + ndim when negative; fails when out of range.
inline int normalise_axis(const char* op, const Shape& s, int axis) {
  const int a = axis < 0 ? axis + s.ndim : axis;
  if (a < 0 || a >= s.ndim) fail(op, "axis " + std::to_string(axis) + " out of range for " + s.str());
  return a;
}

}  // namespace internal

// Defines `def`, the descriptor of the op called `name`, and lists it in the registry
// (nn/tape.h). `backward` names a function template called as backward(tape, node) (T
// deduced), e.g. matmul_backward or unary_backward<ExpF>; it must be declared before
// this line, and the op's forward, which records `def`, must come after it.
#define NN_OP(def, name, backward) NN_OP_ASSIGNING(def, name, backward, 0u)
// The same, for an op whose backward writes every element of the input gradients of the
// bits of `assigns` (OpDef::assigns) and assigns them when the node says they are fresh.
#define NN_OP_ASSIGNING(def, name, backward, assigns)                                                 \
  constexpr OpDef def{name, [](Tape<float>& tp_, const Node<float>& n_) { backward(tp_, n_); },       \
                      [](Tape<double>& tp_, const Node<double>& n_) { backward(tp_, n_); }, assigns}; \
  [[maybe_unused]] const bool def##_registered = register_op(def)

}  // namespace nn
