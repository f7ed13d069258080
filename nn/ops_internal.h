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

[[noreturn]] inline void fail(const char* op, const std::string& what) {
  throw std::invalid_argument(std::string(op) + ": " + what);
}

// Builds the node of one op call: decides whether a gradient is needed, makes the
// output (with a zeroed gradient buffer when it is), and pushes the node at the end.
template <typename T>
class Recorder {
 public:
  Recorder(Tape<T>& tp, Op op, std::initializer_list<Tensor<T>> ins) : tp_(tp) {
    node_.op = op;
    bool any = false;
    for (const Tensor<T>& t : ins) {
      if (node_.n_in == kMaxInputs) fail(op_name(op), "too many inputs");
      node_.in[node_.n_in++] = t;
      any = any || t.grad != nullptr;
    }
    active_ = tp.grad_enabled() && any;
    if (active_) t0_ = Clock::now();
  }
  bool active() const { return active_; }
  Node<T>& node() { return node_; }
  Tensor<T> output(const Shape& s) {
    Tensor<T> t = tp_.empty(s);
    if (active_) t.grad = tp_.alloc_zeroed(s.numel());
    node_.out = t;
    return t;
  }
  Tensor<T> finish(double flops) {
    if (active_) {
      node_.flops = flops;
      node_.fwd_seconds = std::chrono::duration<double>(Clock::now() - t0_).count();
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
inline void gemm_any(bool reference, bool ta, bool tb, int M, int N, int K, const T* A, int lda,
              const T* B, int ldb, T beta, T* C, int ldc) {
  if (reference)
    gemm_reference<T>(ta, tb, M, N, K, T(1), A, lda, B, ldb, beta, C, ldc);
  else
    gemm<T>(ta, tb, M, N, K, T(1), A, lda, B, ldb, beta, C, ldc);
}

constexpr int64_t kGrain = 1 << 14;  // elementwise loops below this run serially


}  // namespace internal

// Backward functions of the ops defined outside ops.cpp (called by backward_node).
template <typename T> void rodrigues_backward(const Node<T>& n);
template <typename T> void kinematic_chain_backward(Tape<T>& tp, const Node<T>& n);
template <typename T> void skin_backward(Tape<T>& tp, const Node<T>& n);

}  // namespace nn
