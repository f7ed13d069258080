// nn/ops_custom.cpp — the user-defined op: a forward computed by the caller, a backward it gives.
#include "nn/ops.h"

#include "nn/ops_internal.h"

namespace nn {

using internal::fail;
using internal::Recorder;

// ---------------------------------------------------------------------------
// custom

template <typename T>
static void custom_backward(Tape<T>&, const Node<T>& n) {
  n.custom(n);
}

NN_OP(op_custom, "custom", custom_backward);

template <typename T>
Tensor<T> custom(Tape<T>& tp, std::initializer_list<Tensor<T>> ins, Tensor<T> out, CustomBackward<T> backward, void* ctx, double flops) {
  Recorder<T> r(tp, op_custom, ins);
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

#define NN_CUSTOM_OPS(T) template Tensor<T> custom(Tape<T>&, std::initializer_list<Tensor<T>>, Tensor<T>, CustomBackward<T>, void*, double);
NN_CUSTOM_OPS(float)
NN_CUSTOM_OPS(double)
#undef NN_CUSTOM_OPS

}  // namespace nn
