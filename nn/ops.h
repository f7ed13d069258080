// nn/ops.h — the tensor ops. Each computes its output now and, when a gradient is
// needed, records one Node pointing at the op's descriptor (nn/tape.h: its name and its
// backward, which adds into the inputs' gradients). Shapes are written [dims]; "..."
// means any leading dims.
//
// Adding an op takes three edits in three files, and no list, enum or switch elsewhere:
//   1. its declaration here;
//   2. in its family's nn/ops_<family>.cpp (linalg, elementwise, reduce, shape, attention,
//      loss, body, custom), side by side: its backward `template <typename T> void
//      x_backward(Tape<T>&, const Node<T>&)`; the line `NN_OP(op_x, "x", x_backward);`
//      (nn/ops_internal.h: the descriptor, which registers the op at start-up); its
//      forward, recording with `Recorder<T> r(tp, op_x, {inputs})`; and its line in the
//      file's instantiation macro at the bottom;
//   3. its row in tests/nn/test_gradcheck.cpp: the suite fails for a registered op
//      without one.
//
// Broadcasting (add, sub, mul, div): shapes are right-aligned and each pair of sizes
// must be equal or one of them 1 (NumPy's rule, up to 4 dims). A gradient flowing
// into a broadcast operand is summed over the broadcast dims.
#pragma once

#include <initializer_list>

#include "nn/tape.h"

namespace nn {

// ---- linear algebra --------------------------------------------------------------
// a [..., M, K] (ta: [..., K, M]) times b [..., K, N] (tb: [..., N, K]) -> [..., M, N].
// b either has a's leading dims or is 2-D (shared by every batch element).
template <typename T>
Tensor<T> matmul(Tape<T>& tp, const Tensor<T>& a, const Tensor<T>& b, bool ta = false, bool tb = false);
// x [..., in], W [out, in] (PyTorch's layout), bias [out] or none -> x W^T + bias [..., out].
template <typename T>
struct NonDeduced {
  using type = T;
};
template <typename T>
Tensor<T> linear(Tape<T>& tp, const Tensor<T>& x, const Tensor<T>& W, const typename NonDeduced<Tensor<T>>::type* bias = nullptr);

// ---- elementwise -----------------------------------------------------------------
template <typename T>
Tensor<T> add(Tape<T>& tp, const Tensor<T>& a, const Tensor<T>& b);
template <typename T>
Tensor<T> sub(Tape<T>& tp, const Tensor<T>& a, const Tensor<T>& b);
template <typename T>
Tensor<T> mul(Tape<T>& tp, const Tensor<T>& a, const Tensor<T>& b);
template <typename T>
Tensor<T> div(Tape<T>& tp, const Tensor<T>& a, const Tensor<T>& b);
// alpha * x + beta
template <typename T>
Tensor<T> scale(Tape<T>& tp, const Tensor<T>& x, double alpha, double beta = 0);
template <typename T>
Tensor<T> exp(Tape<T>& tp, const Tensor<T>& x);
template <typename T>
Tensor<T> log(Tape<T>& tp, const Tensor<T>& x);
template <typename T>
Tensor<T> sqrt(Tape<T>& tp, const Tensor<T>& x);
template <typename T>
Tensor<T> abs(Tape<T>& tp, const Tensor<T>& x);  // d/dx = sign(x), 0 at 0
template <typename T>
Tensor<T> square(Tape<T>& tp, const Tensor<T>& x);
template <typename T>
Tensor<T> tanh(Tape<T>& tp, const Tensor<T>& x);
template <typename T>
Tensor<T> sigmoid(Tape<T>& tp, const Tensor<T>& x);
template <typename T>
Tensor<T> silu(Tape<T>& tp, const Tensor<T>& x);  // x * sigmoid(x)
// tanh approximation: 0.5 x (1 + tanh(sqrt(2/pi) (x + 0.044715 x^3)))
template <typename T>
Tensor<T> gelu(Tape<T>& tp, const Tensor<T>& x);

// ---- reductions and normalisation ------------------------------------------------
// Over one axis, which is removed ([..., n, ...] -> [..., ...]; a 1-D input gives [1]).
template <typename T>
Tensor<T> sum(Tape<T>& tp, const Tensor<T>& x, int axis);
template <typename T>
Tensor<T> mean(Tape<T>& tp, const Tensor<T>& x, int axis);
// Over every element -> [1].
template <typename T>
Tensor<T> sum_all(Tape<T>& tp, const Tensor<T>& x);
template <typename T>
Tensor<T> mean_all(Tape<T>& tp, const Tensor<T>& x);
// Over the last axis.
template <typename T>
Tensor<T> softmax(Tape<T>& tp, const Tensor<T>& x);
// (x - mean) / sqrt(var + eps) over the last axis, no affine parameters.
template <typename T>
Tensor<T> layer_norm(Tape<T>& tp, const Tensor<T>& x, double eps = 1e-6);

// ---- fused adaLN pieces (DiT blocks) -----------------------------------------------
// layer_norm(x) * (1 + scale) + shift with x [N, T, D] and shift, scale [N, D] (one row per
// sample, broadcast over the tokens): the same values, bit for bit, as the five ops it
// replaces (layer_norm, scale, reshape, mul, add), in one pass and one output.
template <typename T>
Tensor<T> modulate_ln(Tape<T>& tp, const Tensor<T>& x, const Tensor<T>& shift, const Tensor<T>& scale, double eps = 1e-6);
// x + gate * h with x, h [N, T, D] and gate [N, D] broadcast over the tokens (a gated
// residual), as add(x, mul(reshape(gate), h)) in one pass.
template <typename T>
Tensor<T> gated_add(Tape<T>& tp, const Tensor<T>& x, const Tensor<T>& gate, const Tensor<T>& h);

// ---- shape -----------------------------------------------------------------------
// A view: shares data and gradient with x (same element count).
template <typename T>
Tensor<T> reshape(Tape<T>& tp, const Tensor<T>& x, const Shape& s);
// out.dim(i) = x.dim(perm[i]); a copy.
template <typename T>
Tensor<T> permute(Tape<T>& tp, const Tensor<T>& x, std::initializer_list<int> perm);
template <typename T>
Tensor<T> transpose(Tape<T>& tp, const Tensor<T>& x, int d0, int d1);
// Elements start .. end-1 of one axis; a copy.
template <typename T>
Tensor<T> slice(Tape<T>& tp, const Tensor<T>& x, int axis, int start, int end);
// Up to kMaxInputs tensors equal in every dim but `axis`.
template <typename T>
Tensor<T> concat(Tape<T>& tp, std::initializer_list<Tensor<T>> xs, int axis);
// table [V, D], rows idx[0..n) (each in [0, V)) -> [n, D]; idx is copied.
template <typename T>
Tensor<T> gather_rows(Tape<T>& tp, const Tensor<T>& table, const int* idx, int n);

// ---- attention -------------------------------------------------------------------
// Multi-head self-attention: qkv [B, N, 3D] (q | k | v, head h at columns h*D/H ..)
// -> [B, N, D]; softmax(q k^T / sqrt(D/H)) v per head, no mask, no projections.
template <typename T>
Tensor<T> attention(Tape<T>& tp, const Tensor<T>& qkv, int heads);

// ---- losses (-> [1]) ---------------------------------------------------------------
template <typename T>
Tensor<T> mse_loss(Tape<T>& tp, const Tensor<T>& a, const Tensor<T>& b);  // mean (a-b)^2
template <typename T>
Tensor<T> l1_loss(Tape<T>& tp, const Tensor<T>& a, const Tensor<T>& b);  // mean |a-b|

// ---- body-model geometry (nn/ops_body.cpp) ------------------------------------------
// Axis-angle [..., 3] -> rotation matrices [..., 3, 3] (Rodrigues' formula, with a
// series expansion near angle 0 so values and derivatives stay exact there).
template <typename T>
Tensor<T> rodrigues(Tape<T>& tp, const Tensor<T>& axis_angle);
// Forward kinematics. R [N, J, 3, 3] local rotations, joints [N, J, 3] rest joint
// positions, parents[j] < j (parents[0] = -1) -> G [N, J, 3, 4] global transforms:
// G_0 = [R_0 | j_0], G_j = G_parent [R_j | j_j - j_parent]; G[..., 3] is the posed joint.
template <typename T>
Tensor<T> kinematic_chain(Tape<T>& tp, const Tensor<T>& R, const Tensor<T>& joints, const int* parents);
// Linear blend skinning. G [N, J, 3, 4] from kinematic_chain, joints [N, J, 3] (rest),
// X [N or 1, P, 3] rest points, W [P, J] blend weights (constant: no gradient)
// -> [N, P, 3]:  y_p = sum_j W[p, j] (G_j.R (x_p - j_j) + G_j.t).
template <typename T>
Tensor<T> skin(Tape<T>& tp, const Tensor<T>& G, const Tensor<T>& joints, const Tensor<T>& X, const Tensor<T>& W);

// ---- user-defined ----------------------------------------------------------------
// out is computed by the caller (made with tp.empty(...)); if a gradient is needed,
// out gets a gradient buffer and a node whose backward is `backward`. Returns out.
template <typename T>
Tensor<T> custom(Tape<T>& tp, std::initializer_list<Tensor<T>> ins, Tensor<T> out, CustomBackward<T> backward, void* ctx = nullptr,
                 double flops = 0);

// A view without gradient (stops backpropagation).
template <typename T>
Tensor<T> detach(const Tensor<T>& x) {
  Tensor<T> y = x;
  y.grad = nullptr;
  return y;
}

}  // namespace nn
