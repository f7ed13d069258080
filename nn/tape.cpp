// nn/tape.cpp — the tape: its arena tensors, the backward loop, the printer and the op registry.
#include "nn/tape.h"

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <ostream>
#include <stdexcept>
#include <string>
#include <utility>

namespace nn {

// Filled at start-up by the ops' NN_OP lines: a function-local static, so it exists
// before the first registration whatever the order the files are initialised in.
static std::vector<const OpDef*>& op_registry() {
  static std::vector<const OpDef*> ops;
  return ops;
}

const std::vector<const OpDef*>& registered_ops() { return op_registry(); }

bool register_op(const OpDef& op) {
  op_registry().push_back(&op);
  return true;
}

template <typename T>
Tape<T>::Tape(size_t arena_bytes) : arena_(arena_bytes) {
  nodes_.reserve(1024);
}

template <typename T>
Tensor<T> Tape<T>::empty(const Shape& s) {
  Tensor<T> t;
  t.shape = s;
  t.data = arena_.alloc<T>(s.numel());
  return t;
}

template <typename T>
T* Tape<T>::alloc_zeroed(int64_t n) {
  T* p = arena_.alloc<T>(n);
  std::memset(p, 0, sizeof(T) * size_t(n));
  return p;
}

template <typename T>
T* Tape<T>::grad_buffer(int64_t n) {
  T* p = arena_.alloc<T>(n);
  unzeroed_.push_back(Buffer{p, n, -1});
  return p;
}

template <typename T>
Tensor<T> Tape<T>::zeros(const Shape& s) {
  Tensor<T> t;
  t.shape = s;
  t.data = alloc_zeroed(s.numel());
  return t;
}

template <typename T>
Tensor<T> Tape<T>::leaf(const Shape& s, bool requires_grad) {
  Tensor<T> t = zeros(s);
  if (requires_grad) t.grad = alloc_zeroed(s.numel());
  return t;
}

template <typename T>
Tensor<T> Tape<T>::constant(const Shape& s, const T* src) {
  Tensor<T> t = empty(s);
  std::memcpy(t.data, src, sizeof(T) * size_t(s.numel()));
  return t;
}

template <typename T>
void Tape<T>::backward(const Tensor<T>& loss) {
  if (loss.numel() != 1) throw std::invalid_argument("backward: loss must have one element, got " + loss.shape.str());
  if (!loss.grad) throw std::invalid_argument("backward: the loss does not depend on anything that requires a gradient");
  const T one = T(1);
  backward(loss, &one);
}

template <typename T>
void Tape<T>::schedule_zeroing(const T* out_grad) {
  // The buffers by address (a view, reshape, shares its input's buffer: the same entry).
  by_address_.clear();
  for (size_t b = 0; b < unzeroed_.size(); ++b) by_address_.emplace_back(unzeroed_[b].p, b);
  std::sort(by_address_.begin(), by_address_.end());
  for (size_t i = 0; i < nodes_.size(); ++i)
    for (int k = 0; k < nodes_[i].n_in; ++k) {
      const T* g = nodes_[i].in[k].grad;
      const auto it = std::lower_bound(by_address_.begin(), by_address_.end(), std::make_pair(g, size_t(0)));
      if (it != by_address_.end() && it->first == g) unzeroed_[it->second].last_reader = int64_t(i);
    }
  zeroing_.clear();
  for (const Buffer& b : unzeroed_) {
    if (b.last_reader < 0 || b.p == out_grad)
      std::memset(b.p, 0, sizeof(T) * size_t(b.n));
    else
      zeroing_.push_back(b);
  }
  unzeroed_.clear();
  std::stable_sort(zeroing_.begin(), zeroing_.end(), [](const Buffer& a, const Buffer& b) { return a.last_reader > b.last_reader; });
}

// Readies buffer b for node n, its first writer in the reverse loop: marked fresh when n's op
// assigns the input it is the gradient of (and no other input of n shares it), else zeroed.
template <typename T>
void Tape<T>::start_buffer(Node<T>& n, const Buffer& b) {
  int only = -1, uses = 0;
  for (int k = 0; k < n.n_in; ++k)
    if (n.in[k].grad == b.p) {
      only = k;
      ++uses;
    }
  if (uses == 1 && (n.op->assigns >> only & 1u) && n.in[only].numel() == b.n) {
    n.fresh |= 1u << only;
    return;
  }
  std::memset(b.p, 0, sizeof(T) * size_t(b.n));
}

// Stands for the late zeroing of gradient buffers in a TapeProfile.
static const OpDef kZeroing{"(grad zeroing)", nullptr, nullptr};

template <typename T>
void Tape<T>::backward(const Tensor<T>& out, const T* seed) {
  if (!out.grad) throw std::invalid_argument("backward: the output does not depend on anything that requires a gradient");
  schedule_zeroing(out.grad);
  const std::vector<Buffer>& zeroing = zeroing_;
  for (int64_t i = 0; i < out.numel(); ++i) out.grad[i] += seed[i];
  using clock = std::chrono::steady_clock;
  size_t z = 0;
  for (size_t i = nodes_.size(); i-- > 0;) {
    Node<T>& n = nodes_[i];
    const auto t0 = profile_ ? clock::now() : clock::time_point();
    const size_t z0 = z;
    for (; z < zeroing.size() && zeroing[z].last_reader == int64_t(i); ++z) start_buffer(n, zeroing[z]);
    if (!profile_) {
      n.op->backward(*this, n);
      n.fresh = 0;
      continue;
    }
    const auto t1 = clock::now();
    n.op->backward(*this, n);
    n.fresh = 0;
    n.bwd_seconds = std::chrono::duration<double>(clock::now() - t1).count();
    if (z > z0) profile_->add_backward(kZeroing, std::chrono::duration<double>(t1 - t0).count());  // a call: a node's buffers
    profile_->add_backward(*n.op, n.bwd_seconds);
  }
}

template <typename T>
void Tape<T>::reset() {
  nodes_.clear();
  unzeroed_.clear();
  arena_.reset();
}

template <typename T>
void Tape<T>::print(std::ostream& os) const {
  char line[512];
  double flops = 0, fwd = 0, bwd = 0;
  std::snprintf(line, sizeof line, "%5s  %-12s %-44s %-16s %10s %9s %9s\n", "#", "op", "inputs", "output", "MFLOP", "fwd ms", "bwd ms");
  os << line;
  for (size_t i = 0; i < nodes_.size(); ++i) {
    const Node<T>& n = nodes_[i];
    std::string ins;
    for (int k = 0; k < n.n_in; ++k) {
      if (k) ins += " ";
      ins += n.in[k].shape.str();
    }
    std::snprintf(line, sizeof line, "%5zu  %-12s %-44s %-16s %10.3f %9.3f %9.3f\n", i, n.op->name, ins.c_str(), n.out.shape.str().c_str(),
                  n.flops * 1e-6, n.fwd_seconds * 1e3, n.bwd_seconds * 1e3);
    os << line;
    flops += n.flops;
    fwd += n.fwd_seconds;
    bwd += n.bwd_seconds;
  }
  std::snprintf(line, sizeof line, "%5s  %-12s %-44s %-16s %10.3f %9.3f %9.3f\n", "", "total",
                (std::to_string(nodes_.size()) + " nodes").c_str(), "", flops * 1e-6, fwd * 1e3, bwd * 1e3);
  os << line;
}

// ---------------------------------------------------------------------------
// TapeProfile

OpTime& TapeProfile::entry(const OpDef& op) {
  for (OpTime& t : ops_)
    if (t.op == &op) return t;
  ops_.push_back(OpTime{&op, 0, 0, 0, 0});
  return ops_.back();
}

void TapeProfile::add_forward(const OpDef& op, double seconds) {
  OpTime& t = entry(op);
  ++t.forward_calls;
  t.forward_seconds += seconds;
}

void TapeProfile::add_backward(const OpDef& op, double seconds) {
  OpTime& t = entry(op);
  ++t.backward_calls;
  t.backward_seconds += seconds;
}

void TapeProfile::merge(const TapeProfile& other) {
  for (const OpTime& o : other.ops_) {
    OpTime& t = entry(*o.op);
    t.forward_calls += o.forward_calls;
    t.backward_calls += o.backward_calls;
    t.forward_seconds += o.forward_seconds;
    t.backward_seconds += o.backward_seconds;
  }
}

std::vector<OpTime> TapeProfile::sorted(bool by_backward) const {
  std::vector<OpTime> v = ops_;
  std::stable_sort(v.begin(), v.end(), [by_backward](const OpTime& a, const OpTime& b) {
    return by_backward ? a.backward_seconds > b.backward_seconds : a.forward_seconds > b.forward_seconds;
  });
  return v;
}

double TapeProfile::forward_seconds() const {
  double s = 0;
  for (const OpTime& t : ops_) s += t.forward_seconds;
  return s;
}

double TapeProfile::backward_seconds() const {
  double s = 0;
  for (const OpTime& t : ops_) s += t.backward_seconds;
  return s;
}

void TapeProfile::print(std::ostream& os, int top, double per) const {
  char line[160];
  for (const bool backward : {true, false}) {
    const double total = backward ? backward_seconds() : forward_seconds();
    std::snprintf(line, sizeof line, "  %s by op kind: %.2f ms in all\n", backward ? "backward" : "forward", 1e3 * total / per);
    os << line;
    const std::vector<OpTime> v = sorted(backward);
    for (size_t i = 0; i < v.size() && int(i) < top; ++i) {
      const double s = backward ? v[i].backward_seconds : v[i].forward_seconds;
      const double calls = double(backward ? v[i].backward_calls : v[i].forward_calls);
      std::snprintf(line, sizeof line, "    %-14s %8.1f calls %9.2f ms %5.1f %%\n", v[i].op->name, calls / per, 1e3 * s / per,
                    total > 0 ? 100 * s / total : 0.0);
      os << line;
    }
  }
}

template class Tape<float>;
template class Tape<double>;

}  // namespace nn
