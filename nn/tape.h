// nn/tape.h — reverse-mode autograd on a linear tape.
//
// Every op (nn/ops.h) computes its output immediately. If gradients are enabled and
// at least one input requires a gradient, the op appends one Node to the tape: its
// op's descriptor (name and backward), its inputs, its output, and whatever it saved
// for backward. Nodes are in creation order, which is already a topological order, so
// backward() is a single reverse loop in which each node *adds* into its inputs'
// gradients. Nothing is
// recorded when no input needs a gradient, or inside a NoGrad scope (sampling,
// evaluation): those passes are tape-free.
//
// Tensors made by a tape live in its arena; reset() rewinds both, once per training
// step or sampler call, so hot loops make no heap allocations.
//
// The gradient buffers of op outputs (grad_buffer) are zeroed late: backward() zeroes each
// right before the first node of the reverse loop that adds into it (its last reader in
// forward order), or at the start when nothing reads it; not at all when that node's op
// writes the whole buffer (OpDef::assigns: a linear's input gradient, GELU's, attention's). Zeroed in the forward pass, a
// buffer would be written to memory then, and read back from memory in the backward
// pass; zeroed just before use it is still in cache when the first addition reads it.
// Until backward() runs, such a buffer holds whatever the arena held.
//
// Where the time goes: attach a TapeProfile (set_profile) and every recorded op's forward
// and every node's backward is timed and added to its op kind's totals. Without one the
// tape reads no clock at all.
#pragma once

#include <cstdint>
#include <iosfwd>
#include <vector>

#include "nn/tensor.h"

namespace nn {

template <typename T>
struct Node;
template <typename T>
class Tape;

// One node's backward: adds into node.in[i].grad where non-null; scratch space comes
// from the tape's arena.
template <typename T>
using BackwardFn = void (*)(Tape<T>& tp, const Node<T>& node);

// What the tape knows of an op: its name (for print) and its backward at each precision.
// Each op defines its descriptor once, next to its forward and backward (NN_OP in
// nn/ops_internal.h), and every node points at its op's descriptor.
struct OpDef {
  const char* name;
  BackwardFn<float> backward_f;
  BackwardFn<double> backward_d;
  // Bit k: the backward writes every element of in[k].grad, and may assign it instead of
  // adding when the node's `fresh` bit k says nothing has added into it yet.
  unsigned assigns = 0;
  void backward(Tape<float>& tp, const Node<float>& n) const { backward_f(tp, n); }
  void backward(Tape<double>& tp, const Node<double>& n) const { backward_d(tp, n); }
};

// Every op's descriptor, in registration order (unspecified across files): the ops of
// each op file that is linked in add theirs at start-up. register_op returns true.
const std::vector<const OpDef*>& registered_ops();
bool register_op(const OpDef& op);

constexpr int kMaxInputs = 8;

// A user-defined op's backward: adds into ins[i].grad where non-null.
template <typename T>
using CustomBackward = void (*)(const Node<T>& node);

template <typename T>
struct Node {
  const OpDef* op = nullptr;
  int n_in = 0;
  Tensor<T> in[kMaxInputs];
  Tensor<T> out;
  int iarg[kMaxDims] = {0, 0, 0, 0};  // op-specific integers (axis, flags, heads, perm)
  double farg[2] = {0, 0};            // op-specific reals (scale, eps)
  T* saved = nullptr;                 // op-specific buffer (softmax output, LN stats, P)
  const int* index = nullptr;         // gather_rows: the row indices
  CustomBackward<T> custom = nullptr;
  void* ctx = nullptr;  // custom: the user's context
  // Set by backward() for this node's backward call only: bit k when in[k].grad is a buffer
  // nothing has added into yet and the op assigns it (OpDef::assigns; the tape then skips
  // zeroing it).
  unsigned fresh = 0;
  double flops = 0;                         // forward FLOPs (approximate for elementwise ops)
  double fwd_seconds = 0, bwd_seconds = 0;  // measured only while a TapeProfile is attached
};

// Wall-clock seconds and calls per op kind, forward and backward, summed over every tape
// step it was attached to. The forward time of an op runs from its Recorder's start to
// the push of its node (output allocation and the zeroing of its gradient included); the
// backward time is the node's backward call. Ops recorded without a gradient (NoGrad,
// constant inputs) make no node and are not timed. One profile per tape: a profile is not
// safe to share between tapes that run at the same time (merge them afterwards).
struct OpTime {
  const OpDef* op = nullptr;
  long forward_calls = 0, backward_calls = 0;
  double forward_seconds = 0, backward_seconds = 0;
};

class TapeProfile {
 public:
  void add_forward(const OpDef& op, double seconds);
  void add_backward(const OpDef& op, double seconds);
  void merge(const TapeProfile& other);  // adds other's totals into this one
  void clear() { ops_.clear(); }
  // The op kinds seen, most time first: the backward's when by_backward, else the forward's.
  std::vector<OpTime> sorted(bool by_backward) const;
  double forward_seconds() const;
  double backward_seconds() const;
  // The `top` op kinds of the backward, then of the forward: calls, milliseconds (divided
  // by `per`, e.g. the number of training steps) and share of that pass's total.
  void print(std::ostream& os, int top, double per = 1) const;

 private:
  OpTime& entry(const OpDef& op);
  std::vector<OpTime> ops_;  // in order of first appearance (a few dozen kinds: a linear search)
};

template <typename T>
class Tape {
 public:
  explicit Tape(size_t arena_bytes = size_t(64) << 20);

  // Tensors in the arena. empty(): uninitialised data. zeros(): zeroed data.
  // leaf(): zeroed data and, if requires_grad, a zeroed gradient: an input to fit.
  Tensor<T> empty(const Shape& s);
  Tensor<T> zeros(const Shape& s);
  Tensor<T> leaf(const Shape& s, bool requires_grad = true);
  Tensor<T> constant(const Shape& s, const T* src);  // copy of src, no gradient
  T* alloc_zeroed(int64_t n);
  // An op output's gradient buffer: n values, zero by the time backward() reads or adds
  // into it (see above).
  T* grad_buffer(int64_t n);

  bool grad_enabled() const { return grad_enabled_; }
  void set_grad_enabled(bool on) { grad_enabled_ = on; }
  // When set, ops call the naive reference kernels instead of the fast ones.
  bool reference_kernels = false;
  // Per-op-kind timing into `p` (not owned; nullptr, the default: no timing).
  void set_profile(TapeProfile* p) { profile_ = p; }
  TapeProfile* profile() const { return profile_; }

  // Seeds d(loss)/d(loss) = 1 (loss must have one element) and runs the tape backward.
  void backward(const Tensor<T>& loss);
  // Vector-Jacobian product: adds seed (out.numel() values) into out.grad and runs
  // the tape backward.
  void backward(const Tensor<T>& out, const T* seed);
  // Forgets all nodes and rewinds the arena (invalidates every tensor made by it).
  void reset();

  const std::vector<Node<T>>& nodes() const { return nodes_; }
  Arena& arena() { return arena_; }
  // One line per node: index, op, input shapes -> output shape, MFLOP, forward and
  // backward milliseconds (zero unless a profile was attached); then totals.
  void print(std::ostream& os) const;

  // Used by the ops.
  void push(const Node<T>& n) { nodes_.push_back(n); }

 private:
  Arena arena_;
  std::vector<Node<T>> nodes_;
  bool grad_enabled_ = true;
  TapeProfile* profile_ = nullptr;
  struct Buffer {
    T* p;
    int64_t n;
    int64_t last_reader;  // backward(): the node that zeroes it (-1: at the start)
  };
  std::vector<Buffer> unzeroed_;  // grad_buffer()s not zeroed yet
  // backward(): finds each unzeroed buffer's last reader, zeroes those without one (and
  // out's), and leaves the rest in zeroing_, sorted by last reader, latest first.
  void schedule_zeroing(const T* out_grad);
  void start_buffer(Node<T>& n, const Buffer& b);
  std::vector<Buffer> zeroing_;
  std::vector<std::pair<const T*, size_t>> by_address_;  // (kept to reuse their memory)
};

// Disables recording for its lifetime.
template <typename T>
class NoGrad {
 public:
  explicit NoGrad(Tape<T>& t) : t_(t), prev_(t.grad_enabled()) { t.set_grad_enabled(false); }
  ~NoGrad() { t_.set_grad_enabled(prev_); }
  NoGrad(const NoGrad&) = delete;
  NoGrad& operator=(const NoGrad&) = delete;

 private:
  Tape<T>& t_;
  bool prev_;
};

}  // namespace nn
