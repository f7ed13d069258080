#include "nn/kernels.h"

#include <cmath>
#include <cstdint>

#include <Eigen/Core>

#include "nn/parallel.h"

namespace nn {

namespace {

template <typename T>
using RowMat = Eigen::Matrix<T, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
template <typename T>
using ColMat = Eigen::Matrix<T, Eigen::Dynamic, Eigen::Dynamic, Eigen::ColMajor>;
using Stride = Eigen::OuterStride<>;
template <typename T>
using RowMap = Eigen::Map<RowMat<T>, 0, Stride>;
template <typename T>
using ConstRowMap = Eigen::Map<const RowMat<T>, 0, Stride>;
template <typename T>
using ConstColMap = Eigen::Map<const ColMat<T>, 0, Stride>;

// Output tile sizes. Fixed (never derived from the thread count) so that each output
// element is computed by the same sequence of operations whatever the thread count.
constexpr int kTileM = 64;
constexpr int kTileN = 256;

template <typename T, typename MA, typename MB>
void gemm_apply(RowMap<T>& C, const MA& A, const MB& B, T alpha, T beta) {
  if (beta == T(0)) {
    C.noalias() = alpha * (A * B);
  } else {
    if (beta != T(1)) C *= beta;
    C.noalias() += alpha * (A * B);
  }
}

// One tile: rows [m0, m0+mn) and columns [n0, n0+nn) of C.
template <typename T>
void gemm_tile(bool ta, bool tb, int m0, int mn, int n0, int nn, int K, T alpha, const T* A,
               int lda, const T* B, int ldb, T beta, T* C, int ldc) {
  RowMap<T> Ct(C + int64_t(m0) * ldc + n0, mn, nn, Stride(ldc));
  if (!ta && !tb) {
    ConstRowMap<T> a(A + int64_t(m0) * lda, mn, K, Stride(lda));
    ConstRowMap<T> b(B + n0, K, nn, Stride(ldb));
    gemm_apply(Ct, a, b, alpha, beta);
  } else if (!ta && tb) {
    ConstRowMap<T> a(A + int64_t(m0) * lda, mn, K, Stride(lda));
    ConstColMap<T> b(B + int64_t(n0) * ldb, K, nn, Stride(ldb));
    gemm_apply(Ct, a, b, alpha, beta);
  } else if (ta && !tb) {
    ConstColMap<T> a(A + m0, mn, K, Stride(lda));
    ConstRowMap<T> b(B + n0, K, nn, Stride(ldb));
    gemm_apply(Ct, a, b, alpha, beta);
  } else {
    ConstColMap<T> a(A + m0, mn, K, Stride(lda));
    ConstColMap<T> b(B + int64_t(n0) * ldb, K, nn, Stride(ldb));
    gemm_apply(Ct, a, b, alpha, beta);
  }
}

}  // namespace

template <typename T>
void gemm(bool ta, bool tb, int M, int N, int K, T alpha, const T* A, int lda, const T* B,
          int ldb, T beta, T* C, int ldc) {
  if (M <= 0 || N <= 0) return;
  if (K <= 0) {
    for (int i = 0; i < M; ++i)
      for (int j = 0; j < N; ++j) C[int64_t(i) * ldc + j] = beta == T(0) ? T(0) : beta * C[int64_t(i) * ldc + j];
    return;
  }
  const int tm = (M + kTileM - 1) / kTileM;
  const int tn = (N + kTileN - 1) / kTileN;
  const int64_t tiles = int64_t(tm) * tn;
  const double work = double(M) * N * K;
  parallel_for(
      tiles,
      [&](int64_t t) {
        const int im = int(t / tn), in = int(t % tn);
        const int m0 = im * kTileM, n0 = in * kTileN;
        const int mn = M - m0 < kTileM ? M - m0 : kTileM;
        const int nn = N - n0 < kTileN ? N - n0 : kTileN;
        gemm_tile(ta, tb, m0, mn, n0, nn, K, alpha, A, lda, B, ldb, beta, C, ldc);
      },
      work >= 1 << 16 ? 2 : tiles + 1);
}

template <typename T>
void gemm_reference(bool ta, bool tb, int M, int N, int K, T alpha, const T* A, int lda,
                    const T* B, int ldb, T beta, T* C, int ldc) {
  for (int i = 0; i < M; ++i) {
    for (int j = 0; j < N; ++j) {
      double s = 0;
      for (int k = 0; k < K; ++k) {
        const T a = ta ? A[int64_t(k) * lda + i] : A[int64_t(i) * lda + k];
        const T b = tb ? B[int64_t(j) * ldb + k] : B[int64_t(k) * ldb + j];
        s += double(a) * double(b);
      }
      T& c = C[int64_t(i) * ldc + j];
      c = beta == T(0) ? T(alpha * s) : T(alpha * s + double(beta) * double(c));
    }
  }
}

// ---------------------------------------------------------------------------
// Attention

namespace {

// Row-wise softmax in place of an [N, N] block.
template <typename T>
void softmax_rows(T* S, int N) {
  for (int i = 0; i < N; ++i) {
    T* row = S + int64_t(i) * N;
    T m = row[0];
    for (int j = 1; j < N; ++j) m = row[j] > m ? row[j] : m;
    T sum = 0;
    for (int j = 0; j < N; ++j) {
      row[j] = std::exp(row[j] - m);
      sum += row[j];
    }
    const T inv = T(1) / sum;
    for (int j = 0; j < N; ++j) row[j] *= inv;
  }
}

}  // namespace

template <typename T>
void attention_forward(const T* qkv, T* out, T* P, int B, int N, int D, int H) {
  const int Dh = D / H;
  const T scale = T(1) / std::sqrt(T(Dh));
  parallel_for(int64_t(B) * H, [&](int64_t bh) {
    const int b = int(bh / H), h = int(bh % H);
    const T* q = qkv + int64_t(b) * N * 3 * D + h * Dh;
    ConstRowMap<T> Q(q, N, Dh, Stride(3 * D));
    ConstRowMap<T> K(q + D, N, Dh, Stride(3 * D));
    ConstRowMap<T> V(q + 2 * D, N, Dh, Stride(3 * D));
    T* p = P + bh * N * N;
    RowMap<T> S(p, N, N, Stride(N));
    S.noalias() = scale * (Q * K.transpose());
    softmax_rows(p, N);
    RowMap<T> O(out + int64_t(b) * N * D + h * Dh, N, Dh, Stride(D));
    O.noalias() = S * V;
  });
}

template <typename T>
void attention_forward_reference(const T* qkv, T* out, T* P, int B, int N, int D, int H) {
  const int Dh = D / H;
  const double scale = 1.0 / std::sqrt(double(Dh));
  for (int b = 0; b < B; ++b)
    for (int h = 0; h < H; ++h) {
      const T* base = qkv + int64_t(b) * N * 3 * D + h * Dh;
      T* p = P + (int64_t(b) * H + h) * N * N;
      for (int i = 0; i < N; ++i)
        for (int j = 0; j < N; ++j) {
          double s = 0;
          for (int c = 0; c < Dh; ++c)
            s += double(base[int64_t(i) * 3 * D + c]) * double(base[int64_t(j) * 3 * D + D + c]);
          p[int64_t(i) * N + j] = T(s * scale);
        }
      softmax_rows(p, N);
      for (int i = 0; i < N; ++i)
        for (int c = 0; c < Dh; ++c) {
          double s = 0;
          for (int j = 0; j < N; ++j)
            s += double(p[int64_t(i) * N + j]) * double(base[int64_t(j) * 3 * D + 2 * D + c]);
          out[(int64_t(b) * N + i) * D + h * Dh + c] = T(s);
        }
    }
}

template <typename T>
void attention_backward(const T* qkv, const T* P, const T* dout, T* dqkv, T* scratch, int B,
                        int N, int D, int H) {
  const int Dh = D / H;
  const T scale = T(1) / std::sqrt(T(Dh));
  parallel_for(int64_t(B) * H, [&](int64_t bh) {
    const int b = int(bh / H), h = int(bh % H);
    const int64_t off = int64_t(b) * N * 3 * D + h * Dh;
    ConstRowMap<T> Q(qkv + off, N, Dh, Stride(3 * D));
    ConstRowMap<T> K(qkv + off + D, N, Dh, Stride(3 * D));
    ConstRowMap<T> V(qkv + off + 2 * D, N, Dh, Stride(3 * D));
    RowMap<T> dQ(dqkv + off, N, Dh, Stride(3 * D));
    RowMap<T> dK(dqkv + off + D, N, Dh, Stride(3 * D));
    RowMap<T> dV(dqkv + off + 2 * D, N, Dh, Stride(3 * D));
    ConstRowMap<T> Pm(P + bh * N * N, N, N, Stride(N));
    ConstRowMap<T> dO(dout + int64_t(b) * N * D + h * Dh, N, Dh, Stride(D));
    T* ds = scratch + bh * N * N;
    RowMap<T> dS(ds, N, N, Stride(N));
    dV.noalias() += Pm.transpose() * dO;
    dS.noalias() = dO * V.transpose();  // dP
    // Softmax backward: dS = P * (dP - rowsum(dP * P)).
    for (int i = 0; i < N; ++i) {
      const T* prow = P + bh * N * N + int64_t(i) * N;
      T* drow = ds + int64_t(i) * N;
      T dot = 0;
      for (int j = 0; j < N; ++j) dot += drow[j] * prow[j];
      for (int j = 0; j < N; ++j) drow[j] = prow[j] * (drow[j] - dot);
    }
    dQ.noalias() += scale * (dS * K);
    dK.noalias() += scale * (dS.transpose() * Q);
  });
}

template <typename T>
void attention_backward_reference(const T* qkv, const T* P, const T* dout, T* dqkv, T* scratch,
                                  int B, int N, int D, int H) {
  const int Dh = D / H;
  const double scale = 1.0 / std::sqrt(double(Dh));
  const int64_t ld = 3 * int64_t(D);
  for (int b = 0; b < B; ++b)
    for (int h = 0; h < H; ++h) {
      const int64_t off = int64_t(b) * N * ld + h * Dh;
      const T* q = qkv + off;
      const T* k = q + D;
      const T* v = q + 2 * D;
      const T* p = P + (int64_t(b) * H + h) * N * N;
      const T* go = dout + int64_t(b) * N * D + h * Dh;
      T* ds = scratch + (int64_t(b) * H + h) * N * N;
      for (int j = 0; j < N; ++j)  // dV = P^T dO
        for (int c = 0; c < Dh; ++c) {
          double s = 0;
          for (int i = 0; i < N; ++i) s += double(p[int64_t(i) * N + j]) * double(go[int64_t(i) * D + c]);
          dqkv[off + 2 * D + j * ld + c] += T(s);
        }
      for (int i = 0; i < N; ++i) {  // dP = dO V^T, then softmax backward
        double dot = 0;
        for (int j = 0; j < N; ++j) {
          double s = 0;
          for (int c = 0; c < Dh; ++c) s += double(go[int64_t(i) * D + c]) * double(v[j * ld + c]);
          ds[int64_t(i) * N + j] = T(s);
          dot += s * double(p[int64_t(i) * N + j]);
        }
        for (int j = 0; j < N; ++j)
          ds[int64_t(i) * N + j] = T(double(p[int64_t(i) * N + j]) * (double(ds[int64_t(i) * N + j]) - dot));
      }
      for (int i = 0; i < N; ++i)  // dQ = scale dS K, dK = scale dS^T Q
        for (int c = 0; c < Dh; ++c) {
          double sq = 0, sk = 0;
          for (int j = 0; j < N; ++j) {
            sq += double(ds[int64_t(i) * N + j]) * double(k[j * ld + c]);
            sk += double(ds[int64_t(j) * N + i]) * double(q[j * ld + c]);
          }
          dqkv[off + i * ld + c] += T(scale * sq);
          dqkv[off + D + i * ld + c] += T(scale * sk);
        }
    }
}

#define NN_INSTANTIATE(T)                                                                        \
  template void gemm<T>(bool, bool, int, int, int, T, const T*, int, const T*, int, T, T*, int); \
  template void gemm_reference<T>(bool, bool, int, int, int, T, const T*, int, const T*, int, T, \
                                  T*, int);                                                      \
  template void attention_forward<T>(const T*, T*, T*, int, int, int, int);                      \
  template void attention_forward_reference<T>(const T*, T*, T*, int, int, int, int);            \
  template void attention_backward<T>(const T*, const T*, const T*, T*, T*, int, int, int, int); \
  template void attention_backward_reference<T>(const T*, const T*, const T*, T*, T*, int, int,  \
                                                int, int);
NN_INSTANTIATE(float)
NN_INSTANTIATE(double)
#undef NN_INSTANTIATE

}  // namespace nn
