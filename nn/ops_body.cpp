// nn/ops_body.cpp — the geometry ops a skinned body model needs: Rodrigues' formula,
// forward kinematics down a joint tree, and linear blend skinning. Each is one
// tensor-level node with a hand-written backward (checked in tests/nn/test_gradcheck.cpp).
#include <cmath>
#include <cstring>
#include <string>

#include "nn/ops.h"
#include "nn/ops_internal.h"
#include "nn/parallel.h"

namespace nn {

using internal::fail;
using internal::Recorder;

// ---------------------------------------------------------------------------
// rodrigues: R = I + A(s) K + B(s) K^2, K = [w]x, s = |w|^2,
//   A = sin(t)/t,  B = (1 - cos t)/t^2  (t = sqrt(s)).
// Near 0 the closed forms cancel catastrophically, so A, B and their derivatives
// in s come from their power series there (6 terms: exact to ~1e-14 for t < 0.5).

namespace {

struct RodCoef {
  double A, B, dA, dB;  // dA = dA/ds, dB = dB/ds
};

RodCoef rod_coef(double s) {
  RodCoef c;
  if (s < 0.25) {
    // A = sum (-s)^k / (2k+1)!,  B = sum (-s)^k / (2k+2)!
    static const double fa[6] = {1.0, 1.0 / 6, 1.0 / 120, 1.0 / 5040, 1.0 / 362880, 1.0 / 39916800};
    static const double fb[6] = {1.0 / 2, 1.0 / 24, 1.0 / 720, 1.0 / 40320, 1.0 / 3628800, 1.0 / 479001600};
    c.A = c.B = c.dA = c.dB = 0;
    double p = 1;  // (-s)^k
    for (int k = 0; k < 6; ++k) {
      c.A += fa[k] * p;
      c.B += fb[k] * p;
      if (k + 1 < 6) {
        // d/ds (-s)^(k+1) = -(k+1) (-s)^k
        c.dA -= (k + 1) * fa[k + 1] * p;
        c.dB -= (k + 1) * fb[k + 1] * p;
      }
      p *= -s;
    }
    return c;
  }
  const double t = std::sqrt(s), st = std::sin(t), ct = std::cos(t);
  c.A = st / t;
  c.B = (1 - ct) / s;
  c.dA = (t * ct - st) / (2 * s * t);
  c.dB = (t * st - 2 * (1 - ct)) / (2 * s * s);
  return c;
}

template <typename T>
void skew(const T* w, double K[9]) {
  K[0] = 0;
  K[1] = -w[2];
  K[2] = w[1];
  K[3] = w[2];
  K[4] = 0;
  K[5] = -w[0];
  K[6] = -w[1];
  K[7] = w[0];
  K[8] = 0;
}

void mat3_mul(const double* a, const double* b, double* c) {
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) c[3 * i + j] = a[3 * i] * b[j] + a[3 * i + 1] * b[3 + j] + a[3 * i + 2] * b[6 + j];
}

}  // namespace

template <typename T>
static void rodrigues_backward(Tape<T>&, const Node<T>& n) {
  const Tensor<T>& w = n.in[0];
  if (!w.grad) return;
  const int64_t cnt = w.numel() / 3;
  parallel_for(
      cnt,
      [&](int64_t i) {
        const T* v = w.data + 3 * i;
        const T* G = n.out.grad + 9 * i;
        const double s = double(v[0]) * v[0] + double(v[1]) * v[1] + double(v[2]) * v[2];
        const RodCoef c = rod_coef(s);
        double K[9], K2[9];
        skew(v, K);
        mat3_mul(K, K, K2);
        double gK = 0, gK2 = 0;  // <G, K>, <G, K^2>
        for (int k = 0; k < 9; ++k) {
          gK += double(G[k]) * K[k];
          gK2 += double(G[k]) * K2[k];
        }
        for (int a = 0; a < 3; ++a) {
          // dK/dw_a = E_a (the skew generator); d(K^2)/dw_a = E_a K + K E_a
          const T e[3] = {T(a == 0), T(a == 1), T(a == 2)};
          double E[9], EK[9], KE[9];
          skew(e, E);
          mat3_mul(E, K, EK);
          mat3_mul(K, E, KE);
          double g = 0;
          for (int k = 0; k < 9; ++k) g += double(G[k]) * (c.A * E[k] + c.B * (EK[k] + KE[k]));
          g += 2 * double(v[a]) * (c.dA * gK + c.dB * gK2);
          w.grad[3 * i + a] += T(g);
        }
      },
      256);
}

NN_OP(op_rodrigues, "rodrigues", rodrigues_backward);

template <typename T>
Tensor<T> rodrigues(Tape<T>& tp, const Tensor<T>& w) {
  if (w.ndim() < 1 || w.dim(-1) != 3 || w.ndim() > 3)
    fail("rodrigues", "expects [..., 3] with at most 2 leading dims, got " + w.shape.str());
  Shape os;
  for (int d = 0; d < w.ndim() - 1; ++d) os.d[os.ndim++] = w.dim(d);
  os.d[os.ndim++] = 3;
  os.d[os.ndim++] = 3;
  Recorder<T> r(tp, op_rodrigues, {w});
  Tensor<T> R = r.output(os);
  const int64_t n = w.numel() / 3;
  parallel_for(
      n,
      [&](int64_t i) {
        const T* v = w.data + 3 * i;
        const double s = double(v[0]) * v[0] + double(v[1]) * v[1] + double(v[2]) * v[2];
        const RodCoef c = rod_coef(s);
        double K[9], K2[9];
        skew(v, K);
        mat3_mul(K, K, K2);
        T* out = R.data + 9 * i;
        for (int k = 0; k < 9; ++k) out[k] = T((k % 4 == 0 ? 1.0 : 0.0) + c.A * K[k] + c.B * K2[k]);
      },
      256);
  return r.finish(40.0 * double(n));
}

// ---------------------------------------------------------------------------
// kinematic_chain: index = parents (copied)

namespace {
// The parent-relative transform [R | offset] applied after the parent's G.
template <typename T>
void compose(const T* Gp, const T* R, const double off[3], T* G) {
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) G[4 * i + j] = Gp[4 * i] * R[j] + Gp[4 * i + 1] * R[3 + j] + Gp[4 * i + 2] * R[6 + j];
    G[4 * i + 3] = T(Gp[4 * i] * off[0] + Gp[4 * i + 1] * off[1] + Gp[4 * i + 2] * off[2] + Gp[4 * i + 3]);
  }
}
}  // namespace

template <typename T>
static void kinematic_chain_backward(Tape<T>& tp, const Node<T>& n) {
  const Tensor<T>& R = n.in[0];
  const Tensor<T>& joints = n.in[1];
  const int N = R.dim(0), J = R.dim(1);
  const int* parents = n.index;
  // dG accumulates: a child's gradient flows into its parent's transform.
  T* dG = tp.arena().template alloc<T>(int64_t(N) * J * 12);
  std::memcpy(dG, n.out.grad, sizeof(T) * size_t(N) * J * 12);
  parallel_for(
      N,
      [&](int64_t f) {
        const T* Rf = R.data + f * J * 9;
        const T* jf = joints.data + f * J * 3;
        const T* Gf = n.out.data + f * J * 12;
        T* dGf = dG + f * J * 12;
        T* dR = R.grad ? R.grad + f * J * 9 : nullptr;
        T* dj = joints.grad ? joints.grad + f * J * 3 : nullptr;
        for (int j = J - 1; j >= 1; --j) {
          const int p = parents[j];
          const T* Gp = Gf + 12 * p;
          const T* g = dGf + 12 * j;  // [3 x 4]: rotation part g[4i+k], translation g[4i+3]
          T* gp = dGf + 12 * p;
          const double off[3] = {double(jf[3 * j]) - jf[3 * p], double(jf[3 * j + 1]) - jf[3 * p + 1],
                                 double(jf[3 * j + 2]) - jf[3 * p + 2]};
          // G_j.R = Gp.R R_j  ;  G_j.t = Gp.R off + Gp.t
          for (int i = 0; i < 3; ++i)
            for (int k = 0; k < 3; ++k) {
              double s = 0;  // dGp.R[i,k] = sum_m dGj.R[i,m] R_j[k,m] + dGj.t[i] off[k]
              for (int m = 0; m < 3; ++m) s += double(g[4 * i + m]) * Rf[9 * j + 3 * k + m];
              s += double(g[4 * i + 3]) * off[k];
              gp[4 * i + k] += T(s);
            }
          for (int i = 0; i < 3; ++i) gp[4 * i + 3] += g[4 * i + 3];
          if (dR)
            for (int k = 0; k < 3; ++k)
              for (int m = 0; m < 3; ++m) {
                double s = 0;  // dR_j[k,m] = sum_i Gp.R[i,k] dGj.R[i,m]
                for (int i = 0; i < 3; ++i) s += double(Gp[4 * i + k]) * g[4 * i + m];
                dR[9 * j + 3 * k + m] += T(s);
              }
          if (dj)
            for (int k = 0; k < 3; ++k) {
              double s = 0;  // d off[k] = sum_i Gp.R[i,k] dGj.t[i]
              for (int i = 0; i < 3; ++i) s += double(Gp[4 * i + k]) * g[4 * i + 3];
              dj[3 * j + k] += T(s);
              dj[3 * p + k] -= T(s);
            }
        }
        if (dR)
          for (int i = 0; i < 3; ++i)
            for (int k = 0; k < 3; ++k) dR[3 * i + k] += dGf[4 * i + k];
        if (dj)
          for (int i = 0; i < 3; ++i) dj[i] += dGf[4 * i + 3];
      },
      2);
}

NN_OP(op_kinematic_chain, "kinematic_chain", kinematic_chain_backward);

template <typename T>
Tensor<T> kinematic_chain(Tape<T>& tp, const Tensor<T>& R, const Tensor<T>& joints, const int* parents) {
  if (R.ndim() != 4 || R.dim(2) != 3 || R.dim(3) != 3) fail("kinematic_chain", "R must be [N, J, 3, 3], got " + R.shape.str());
  const int N = R.dim(0), J = R.dim(1);
  if (joints.ndim() != 3 || joints.dim(0) != N || joints.dim(1) != J || joints.dim(2) != 3)
    fail("kinematic_chain",
         "joints must be [N, J, 3] = [" + std::to_string(N) + ", " + std::to_string(J) + ", 3], got " + joints.shape.str());
  if (J < 1 || parents[0] != -1) fail("kinematic_chain", "parents[0] must be -1 (the root)");
  for (int j = 1; j < J; ++j)
    if (parents[j] < 0 || parents[j] >= j)
      fail("kinematic_chain", "parents[" + std::to_string(j) + "] must be in [0, " + std::to_string(j) + ")");
  Recorder<T> r(tp, op_kinematic_chain, {R, joints});
  Tensor<T> G = r.output(Shape{N, J, 3, 4});
  if (r.active()) {
    int* copy = tp.arena().template alloc<int>(J);
    std::memcpy(copy, parents, sizeof(int) * size_t(J));
    r.node().index = copy;
  }
  parallel_for(
      N,
      [&](int64_t f) {
        const T* Rf = R.data + f * J * 9;
        const T* jf = joints.data + f * J * 3;
        T* Gf = G.data + f * J * 12;
        for (int i = 0; i < 3; ++i) {
          for (int k = 0; k < 3; ++k) Gf[4 * i + k] = Rf[3 * i + k];
          Gf[4 * i + 3] = jf[i];
        }
        for (int j = 1; j < J; ++j) {
          const int p = parents[j];
          const double off[3] = {double(jf[3 * j]) - jf[3 * p], double(jf[3 * j + 1]) - jf[3 * p + 1],
                                 double(jf[3 * j + 2]) - jf[3 * p + 2]};
          compose(Gf + 12 * p, Rf + 9 * j, off, Gf + 12 * j);
        }
      },
      2);
  return r.finish(63.0 * N * J);
}

// ---------------------------------------------------------------------------
// skin

namespace {
// A_j = [G_j.R | G_j.t - G_j.R j_j]: the rest-to-posed transform of joint j.
template <typename T>
void skin_transforms(const T* Gf, const T* jf, int J, double* A) {
  for (int j = 0; j < J; ++j) {
    const T* G = Gf + 12 * j;
    double* a = A + 12 * j;
    for (int i = 0; i < 3; ++i) {
      for (int k = 0; k < 3; ++k) a[4 * i + k] = G[4 * i + k];
      a[4 * i + 3] = double(G[4 * i + 3]) -
                     (double(G[4 * i]) * jf[3 * j] + double(G[4 * i + 1]) * jf[3 * j + 1] + double(G[4 * i + 2]) * jf[3 * j + 2]);
    }
  }
}
}  // namespace

template <typename T>
static void skin_backward(Tape<T>& tp, const Node<T>& n) {
  const Tensor<T>& G = n.in[0];
  const Tensor<T>& joints = n.in[1];
  const Tensor<T>& X = n.in[2];
  const Tensor<T>& W = n.in[3];
  const int N = G.dim(0), J = G.dim(1), P = X.dim(1);
  const bool shared = X.dim(0) == 1 && N > 1;
  const T* dY = n.out.grad;
  // Per frame (one writer each): dA_j = sum_p w_pj dy_p [x_p; 1]^T, dx_p = M_p.R^T dy_p.
  // A shared X accumulates its gradient over frames in frame order, after the loop.
  Arena& ar = tp.arena();
  double* dA = ar.alloc<double>(int64_t(N) * J * 12);
  std::memset(dA, 0, sizeof(double) * size_t(N) * J * 12);
  double* Aall = ar.alloc<double>(int64_t(N) * J * 12);
  double* dXs = shared && X.grad ? ar.alloc<double>(int64_t(N) * P * 3) : nullptr;
  parallel_for(
      N,
      [&](int64_t f) {
        double* A = Aall + f * J * 12;
        skin_transforms(G.data + f * J * 12, joints.data + f * J * 3, J, A);
        double* dAf = dA + f * J * 12;
        for (int p = 0; p < P; ++p) {
          const T* x = X.data + ((shared ? 0 : f) * P + p) * 3;
          const T* w = W.data + int64_t(p) * J;
          const T* dy = dY + (f * P + p) * 3;
          double M[12] = {0};
          for (int j = 0; j < J; ++j) {
            if (w[j] == T(0)) continue;
            for (int i = 0; i < 3; ++i) {
              const double g = double(w[j]) * dy[i];
              dAf[12 * j + 4 * i] += g * x[0];
              dAf[12 * j + 4 * i + 1] += g * x[1];
              dAf[12 * j + 4 * i + 2] += g * x[2];
              dAf[12 * j + 4 * i + 3] += g;
            }
            if (X.grad)
              for (int k = 0; k < 12; ++k) M[k] += double(w[j]) * A[12 * j + k];
          }
          if (X.grad) {
            double dx[3];
            for (int k = 0; k < 3; ++k) dx[k] = M[k] * dy[0] + M[4 + k] * dy[1] + M[8 + k] * dy[2];
            if (shared) {
              for (int k = 0; k < 3; ++k) dXs[(f * P + p) * 3 + k] = dx[k];
            } else {
              for (int k = 0; k < 3; ++k) X.grad[(f * P + p) * 3 + k] += T(dx[k]);
            }
          }
        }
        // A_j = [G.R | G.t - G.R j]:  dG.R += dA.R - dA.t j^T,  dG.t += dA.t,  dj -= G.R^T dA.t
        for (int j = 0; j < J; ++j) {
          const double* a = dAf + 12 * j;
          const T* jj = joints.data + (f * J + j) * 3;
          const T* Gj = G.data + (f * J + j) * 12;
          if (G.grad) {
            T* g = G.grad + (f * J + j) * 12;
            for (int i = 0; i < 3; ++i) {
              for (int k = 0; k < 3; ++k) g[4 * i + k] += T(a[4 * i + k] - a[4 * i + 3] * jj[k]);
              g[4 * i + 3] += T(a[4 * i + 3]);
            }
          }
          if (joints.grad) {
            T* dj = joints.grad + (f * J + j) * 3;
            for (int k = 0; k < 3; ++k) dj[k] -= T(Gj[k] * a[3] + Gj[4 + k] * a[7] + Gj[8 + k] * a[11]);
          }
        }
      },
      2);
  if (shared && X.grad)
    for (int f = 0; f < N; ++f)
      for (int64_t k = 0; k < int64_t(P) * 3; ++k) X.grad[k] += T(dXs[f * P * 3 + k]);
}

NN_OP(op_skin, "skin", skin_backward);

template <typename T>
Tensor<T> skin(Tape<T>& tp, const Tensor<T>& G, const Tensor<T>& joints, const Tensor<T>& X, const Tensor<T>& W) {
  if (G.ndim() != 4 || G.dim(2) != 3 || G.dim(3) != 4) fail("skin", "G must be [N, J, 3, 4], got " + G.shape.str());
  const int N = G.dim(0), J = G.dim(1);
  if (joints.ndim() != 3 || joints.dim(0) != N || joints.dim(1) != J || joints.dim(2) != 3)
    fail("skin", "joints must be [N, J, 3], got " + joints.shape.str());
  if (X.ndim() != 3 || X.dim(2) != 3 || (X.dim(0) != N && X.dim(0) != 1)) fail("skin", "X must be [N or 1, P, 3], got " + X.shape.str());
  const int P = X.dim(1);
  if (W.ndim() != 2 || W.dim(0) != P || W.dim(1) != J)
    fail("skin", "W must be [P, J] = [" + std::to_string(P) + ", " + std::to_string(J) + "], got " + W.shape.str());
  if (W.grad) fail("skin", "blend weights are constants: W must not require a gradient");
  Recorder<T> r(tp, op_skin, {G, joints, X, W});
  Tensor<T> Y = r.output(Shape{N, P, 3});
  const bool shared = X.dim(0) == 1 && N > 1;
  double* A = tp.arena().template alloc<double>(int64_t(N) * J * 12);
  for (int f = 0; f < N; ++f) skin_transforms(G.data + int64_t(f) * J * 12, joints.data + int64_t(f) * J * 3, J, A + int64_t(f) * J * 12);
  parallel_for(
      int64_t(N) * P,
      [&](int64_t fp) {
        const int64_t f = fp / P, p = fp % P;
        const T* x = X.data + ((shared ? 0 : f) * P + p) * 3;
        const T* w = W.data + p * J;
        const double* Af = A + f * J * 12;
        double M[12] = {0};
        for (int j = 0; j < J; ++j) {
          if (w[j] == T(0)) continue;
          for (int k = 0; k < 12; ++k) M[k] += double(w[j]) * Af[12 * j + k];
        }
        T* y = Y.data + fp * 3;
        for (int i = 0; i < 3; ++i) y[i] = T(M[4 * i] * x[0] + M[4 * i + 1] * x[1] + M[4 * i + 2] * x[2] + M[4 * i + 3]);
      },
      256);
  return r.finish(double(N) * P * (J * 24.0 + 18.0));
}

#define NN_BODY_OPS(T)                                                                          \
  template Tensor<T> rodrigues(Tape<T>&, const Tensor<T>&);                                     \
  template Tensor<T> kinematic_chain(Tape<T>&, const Tensor<T>&, const Tensor<T>&, const int*); \
  template Tensor<T> skin(Tape<T>&, const Tensor<T>&, const Tensor<T>&, const Tensor<T>&, const Tensor<T>&);
NN_BODY_OPS(float)
NN_BODY_OPS(double)
#undef NN_BODY_OPS

}  // namespace nn
