#include "nn/tape.h"

#include <chrono>
#include <cstdio>
#include <cstring>
#include <ostream>
#include <stdexcept>
#include <string>

namespace nn {

static const char* const kOpNames[] = {
    "matmul",  "linear",     "add",    "sub",     "mul",      "div",         "scale",
    "exp",     "log",        "sqrt",   "abs",     "square",   "tanh",        "sigmoid",
    "silu",    "gelu",       "sum",    "mean",    "softmax",  "layer_norm",  "modulate_ln", "gated_add", "reshape",
    "permute", "slice",      "concat", "gather_rows", "attention", "mse_loss", "l1_loss",
    "rodrigues", "kinematic_chain", "skin", "custom"};
static_assert(sizeof(kOpNames) / sizeof(kOpNames[0]) == size_t(Op::kCount),
              "every op needs a name (and a row in tests/nn/test_gradcheck.cpp)");

const char* op_name(Op op) { return kOpNames[int(op)]; }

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
void Tape<T>::backward(const Tensor<T>& out, const T* seed) {
  if (!out.grad) throw std::invalid_argument("backward: the output does not depend on anything that requires a gradient");
  for (int64_t i = 0; i < out.numel(); ++i) out.grad[i] += seed[i];
  using clock = std::chrono::steady_clock;
  for (size_t i = nodes_.size(); i-- > 0;) {
    Node<T>& n = nodes_[i];
    const auto t0 = clock::now();
    backward_node(*this, n);
    n.bwd_seconds = std::chrono::duration<double>(clock::now() - t0).count();
  }
}

template <typename T>
void Tape<T>::reset() {
  nodes_.clear();
  arena_.reset();
}

template <typename T>
void Tape<T>::print(std::ostream& os) const {
  char line[512];
  double flops = 0, fwd = 0, bwd = 0;
  std::snprintf(line, sizeof line, "%5s  %-12s %-44s %-16s %10s %9s %9s\n", "#", "op", "inputs",
                "output", "MFLOP", "fwd ms", "bwd ms");
  os << line;
  for (size_t i = 0; i < nodes_.size(); ++i) {
    const Node<T>& n = nodes_[i];
    std::string ins;
    for (int k = 0; k < n.n_in; ++k) {
      if (k) ins += " ";
      ins += n.in[k].shape.str();
    }
    std::snprintf(line, sizeof line, "%5zu  %-12s %-44s %-16s %10.3f %9.3f %9.3f\n", i,
                  op_name(n.op), ins.c_str(), n.out.shape.str().c_str(), n.flops * 1e-6,
                  n.fwd_seconds * 1e3, n.bwd_seconds * 1e3);
    os << line;
    flops += n.flops;
    fwd += n.fwd_seconds;
    bwd += n.bwd_seconds;
  }
  std::snprintf(line, sizeof line, "%5s  %-12s %-44s %-16s %10.3f %9.3f %9.3f\n", "", "total",
                (std::to_string(nodes_.size()) + " nodes").c_str(), "", flops * 1e-6, fwd * 1e3,
                bwd * 1e3);
  os << line;
}

template class Tape<float>;
template class Tape<double>;

}  // namespace nn
