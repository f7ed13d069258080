#include "nn/kernels.h"

#include <cmath>
#include <cstdint>
#include <cstring>
#include <type_traits>
#include <vector>

#include <Eigen/Core>

#include "nn/parallel.h"
#include "nn/simd_avx2.h"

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
void gemm_tile(bool ta, bool tb, int m0, int mn, int n0, int nn, int K, T alpha, const T* A, int lda, const T* B, int ldb, T beta, T* C,
               int ldc) {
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

// The float AVX2/FMA path where the CPU has it (nn/gemm_avx2.h); false: use Eigen.
bool gemm_avx2(bool ta, bool tb, int M, int N, int K, float alpha, const float* A, int lda, const float* B, int ldb, float beta, float* C,
               int ldc, bool parallel) {
  if (!avx2::available()) return false;
  avx2::gemm(ta, tb, M, N, K, alpha, A, lda, B, ldb, beta, C, ldc, parallel);
  return true;
}
bool gemm_avx2(bool, bool, int, int, int, double, const double*, int, const double*, int, double, double*, int, bool) { return false; }

// The whole product on the calling thread (for use inside a parallel loop).
template <typename T>
void gemm_serial(bool ta, bool tb, int M, int N, int K, T alpha, const T* A, int lda, const T* B, int ldb, T beta, T* C, int ldc) {
  if (M <= 0 || N <= 0) return;
  if (gemm_avx2(ta, tb, M, N, K, alpha, A, lda, B, ldb, beta, C, ldc, false)) return;
  gemm_tile(ta, tb, 0, M, 0, N, K, alpha, A, lda, B, ldb, beta, C, ldc);
}

}  // namespace

template <typename T>
void gemm(bool ta, bool tb, int M, int N, int K, T alpha, const T* A, int lda, const T* B, int ldb, T beta, T* C, int ldc) {
  if (M <= 0 || N <= 0) return;
  if (gemm_avx2(ta, tb, M, N, K, alpha, A, lda, B, ldb, beta, C, ldc, true)) return;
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
void gemm_bias(bool ta, bool tb, int M, int N, int K, const T* A, int lda, const T* B, int ldb, const T* bias, T* C, int ldc) {
  if constexpr (std::is_same<T, float>::value) {
    if (avx2::available()) {
      avx2::gemm(ta, tb, M, N, K, 1.0f, A, lda, B, ldb, 0.0f, C, ldc, true, bias);
      return;
    }
  }
  gemm(ta, tb, M, N, K, T(1), A, lda, B, ldb, T(0), C, ldc);
  parallel_for(
      M,
      [&](int64_t i) {
        T* c = C + i * ldc;
        for (int j = 0; j < N; ++j) c[j] += bias[j];
      },
      64);
}

template <typename T>
void gemm_reference(bool ta, bool tb, int M, int N, int K, T alpha, const T* A, int lda, const T* B, int ldb, T beta, T* C, int ldc) {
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
// exp and softmax

void exp_array(const float* x, float* y, int64_t n) {
  if (avx2::available()) return avx2::exp(x, y, n);
  // exp(x) = 2^k exp(r), k = round(x / ln 2), r = x - k ln 2 in [-ln2/2, ln2/2] (ln 2 split
  // in two so that k ln 2 is exact), exp(r) by its Taylor polynomial to degree 7 (error
  // < 1e-9 relative on that interval, below float rounding), and 2^k applied as two
  // factors 2^(k/2) 2^(k - k/2) so that every k in [-150, 128] stays a normal float.
  const float kLog2e = 1.44269504088896341f, kLn2Hi = 0.693359375f, kLn2Lo = -2.12194440e-4f;
  const float kRound = 12582912.0f;  // 1.5 * 2^23: adding it rounds to an integer
#pragma omp simd
  for (int64_t i = 0; i < n; ++i) {
    const float v = x[i];
    float c = v < -104.0f ? -104.0f : v;
    c = c > 88.73f ? 88.73f : c;
    c = c != c ? 0.0f : c;  // NaN: computed as 0 (converting NaN to int is undefined), then put back
    const float k = (c * kLog2e + kRound) - kRound;
    const float r = (c - k * kLn2Hi) - k * kLn2Lo;
    float p = 1.0f / 5040;
    p = p * r + 1.0f / 720;
    p = p * r + 1.0f / 120;
    p = p * r + 1.0f / 24;
    p = p * r + 1.0f / 6;
    p = p * r + 0.5f;
    p = p * r + 1.0f;
    p = p * r + 1.0f;
    const int32_t ki = int32_t(k);
    const int32_t k1 = ki >> 1, k2 = ki - k1;
    const uint32_t b1 = uint32_t(k1 + 127) << 23, b2 = uint32_t(k2 + 127) << 23;  // k1, k2 in [-75, 64]
    float s1, s2;
    std::memcpy(&s1, &b1, sizeof s1);
    std::memcpy(&s2, &b2, sizeof s2);
    const float e = (p * s1) * s2;
    y[i] = v != v ? v : e;
  }
}

void exp_array(const double* x, double* y, int64_t n) {
  for (int64_t i = 0; i < n; ++i) y[i] = std::exp(x[i]);
}

template <typename T>
void exp_reference(const T* x, T* y, int64_t n) {
  for (int64_t i = 0; i < n; ++i) y[i] = std::exp(x[i]);
}

template <typename T>
void softmax_rows(T* S, int rows, int n) {
  const bool simd = std::is_same<T, float>::value && avx2::available();
  for (int i = 0; i < rows; ++i) {
    T* row = S + int64_t(i) * n;
    if (simd) {
      avx2::softmax_row(reinterpret_cast<float*>(row), n);
      continue;
    }
    T m = row[0];
#pragma omp simd reduction(max : m)
    for (int j = 1; j < n; ++j) m = row[j] > m ? row[j] : m;
    for (int j = 0; j < n; ++j) row[j] -= m;
    exp_array(row, row, n);
    // Eight interleaved partial sums, added in a fixed order: vectorisable, and the same
    // result whatever vector width the compiler picks.
    T part[8] = {0, 0, 0, 0, 0, 0, 0, 0};
    int j = 0;
    for (; j + 8 <= n; j += 8)
      for (int l = 0; l < 8; ++l) part[l] += row[j + l];
    for (; j < n; ++j) part[j & 7] += row[j];
    const T sum = ((part[0] + part[1]) + (part[2] + part[3])) + ((part[4] + part[5]) + (part[6] + part[7]));
    const T inv = T(1) / sum;
    for (j = 0; j < n; ++j) row[j] *= inv;
  }
}

template <typename T>
void softmax_backward_rows(const T* P, T* dS, int rows, int n) {
  const bool simd = std::is_same<T, float>::value && avx2::available();
  for (int i = 0; i < rows; ++i) {
    const T* p = P + int64_t(i) * n;
    T* d = dS + int64_t(i) * n;
    if (simd) {
      avx2::softmax_backward_row(reinterpret_cast<const float*>(p), reinterpret_cast<float*>(d), n);
      continue;
    }
    // The dot product in eight interleaved partial sums added in a fixed order, as the
    // AVX2 row (and softmax_rows) does.
    T part[8] = {0, 0, 0, 0, 0, 0, 0, 0};
    int j = 0;
    for (; j + 8 <= n; j += 8)
      for (int l = 0; l < 8; ++l) part[l] += d[j + l] * p[j + l];
    for (; j < n; ++j) part[j & 7] += d[j] * p[j];
    const T dot = ((part[0] + part[1]) + (part[2] + part[3])) + ((part[4] + part[5]) + (part[6] + part[7]));
    for (j = 0; j < n; ++j) d[j] = p[j] * (d[j] - dot);
  }
}

template <typename T>
void softmax_backward_rows_reference(const T* P, T* dS, int rows, int n) {
  for (int i = 0; i < rows; ++i) {
    const T* p = P + int64_t(i) * n;
    T* d = dS + int64_t(i) * n;
    double dot = 0;
    for (int j = 0; j < n; ++j) dot += double(d[j]) * double(p[j]);
    for (int j = 0; j < n; ++j) d[j] = T(double(p[j]) * (double(d[j]) - dot));
  }
}

template <typename T>
void softmax_rows_reference(T* S, int rows, int n) {
  for (int i = 0; i < rows; ++i) {
    T* row = S + int64_t(i) * n;
    double m = row[0];
    for (int j = 1; j < n; ++j) m = row[j] > m ? row[j] : m;
    double sum = 0;
    for (int j = 0; j < n; ++j) sum += std::exp(double(row[j]) - m);
    for (int j = 0; j < n; ++j) row[j] = T(std::exp(double(row[j]) - m) / sum);
  }
}

// ---------------------------------------------------------------------------
// Attention

template <typename T>
void attention_forward(const T* qkv, T* out, T* P, int B, int N, int D, int H) {
  const int Dh = D / H;
  const T scale = T(1) / std::sqrt(T(Dh));
  parallel_for(int64_t(B) * H, [&](int64_t bh) {
    const int b = int(bh / H), h = int(bh % H);
    const T* q = qkv + int64_t(b) * N * 3 * D + h * Dh;
    T* p = P + bh * N * N;
    gemm_serial(false, true, N, N, Dh, scale, q, 3 * D, q + D, 3 * D, T(0), p, N);  // S = scale Q K^T
    softmax_rows(p, N, N);
    gemm_serial(false, false, N, Dh, N, T(1), p, N, q + 2 * D, 3 * D, T(0), out + int64_t(b) * N * D + h * Dh, D);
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
          for (int c = 0; c < Dh; ++c) s += double(base[int64_t(i) * 3 * D + c]) * double(base[int64_t(j) * 3 * D + D + c]);
          p[int64_t(i) * N + j] = T(s * scale);
        }
      softmax_rows(p, N, N);
      for (int i = 0; i < N; ++i)
        for (int c = 0; c < Dh; ++c) {
          double s = 0;
          for (int j = 0; j < N; ++j) s += double(p[int64_t(i) * N + j]) * double(base[int64_t(j) * 3 * D + 2 * D + c]);
          out[(int64_t(b) * N + i) * D + h * Dh + c] = T(s);
        }
    }
}

template <typename T>
void attention_backward(const T* qkv, const T* P, const T* dout, T* dqkv, int B, int N, int D, int H, bool accumulate) {
  const int Dh = D / H;
  const T scale = T(1) / std::sqrt(T(Dh));
  const int ld = 3 * D;
  const T add = accumulate ? T(1) : T(0);  // beta of the products into dqkv
  parallel_for(int64_t(B) * H, [&](int64_t bh) {
    const int b = int(bh / H), h = int(bh % H);
    const int64_t off = int64_t(b) * N * ld + h * Dh;
    const T *Q = qkv + off, *K = Q + D, *V = Q + 2 * D;
    T *dQ = dqkv + off, *dK = dQ + D, *dV = dQ + 2 * D;
    const T* Pm = P + bh * N * N;
    const T* dO = dout + int64_t(b) * N * D + h * Dh;
    // dP and dS in a buffer of the thread's, reused from task to task: it stays in cache
    // (a [B, H, N, N] scratch would stream every task's through memory).
    thread_local std::vector<T> ds_space;
    if (ds_space.size() < size_t(N) * N) ds_space.resize(size_t(N) * N);
    T* ds = ds_space.data();
    gemm_serial(true, false, N, Dh, N, T(1), Pm, N, dO, D, add, dV, ld);    // dV += P^T dO
    gemm_serial(false, true, N, N, Dh, T(1), dO, D, V, ld, T(0), ds, N);    // dP = dO V^T
    softmax_backward_rows(Pm, ds, N, N);                                    // dS = P * (dP - rowsum(dP * P))
    gemm_serial(false, false, N, Dh, N, scale, ds, N, K, ld, add, dQ, ld);  // dQ += scale dS K
    gemm_serial(true, false, N, Dh, N, scale, ds, N, Q, ld, add, dK, ld);   // dK += scale dS^T Q
  });
}

template <typename T>
void attention_backward_reference(const T* qkv, const T* P, const T* dout, T* dqkv, T* scratch, int B, int N, int D, int H) {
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
        for (int j = 0; j < N; ++j) ds[int64_t(i) * N + j] = T(double(p[int64_t(i) * N + j]) * (double(ds[int64_t(i) * N + j]) - dot));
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

#define NN_INSTANTIATE(T)                                                                                  \
  template void gemm<T>(bool, bool, int, int, int, T, const T*, int, const T*, int, T, T*, int);           \
  template void gemm_bias<T>(bool, bool, int, int, int, const T*, int, const T*, int, const T*, T*, int);  \
  template void gemm_reference<T>(bool, bool, int, int, int, T, const T*, int, const T*, int, T, T*, int); \
  template void attention_forward<T>(const T*, T*, T*, int, int, int, int);                                \
  template void attention_forward_reference<T>(const T*, T*, T*, int, int, int, int);                      \
  template void attention_backward<T>(const T*, const T*, const T*, T*, int, int, int, int, bool);         \
  template void attention_backward_reference<T>(const T*, const T*, const T*, T*, T*, int, int, int, int); \
  template void exp_reference<T>(const T*, T*, int64_t);                                                   \
  template void softmax_rows<T>(T*, int, int);                                                             \
  template void softmax_rows_reference<T>(T*, int, int);                                                   \
  template void softmax_backward_rows<T>(const T*, T*, int, int);                                          \
  template void softmax_backward_rows_reference<T>(const T*, T*, int, int);
NN_INSTANTIATE(float)
NN_INSTANTIATE(double)
#undef NN_INSTANTIATE

}  // namespace nn
