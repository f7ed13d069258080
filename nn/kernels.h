// nn/kernels.h — the hot kernels, each with its naive reference beside it.
//
// The fast kernels use Eigen's single-threaded GEMM on fixed-size output tiles and
// spread the tiles over OpenMP threads (one writer per output element; a tile's
// result does not depend on which thread computes it). The references are plain
// loops, always compiled, and the tests compare the two.
#pragma once

#include <cstdint>

namespace nn {

// y[i] = exp(x[i]) for i < n (y may be x). The float version is a branch-free
// Cody-Waite reduction and a degree-7 polynomial written so that the compiler vectorises
// it (within 2 ulp of std::exp over the whole range; exp(x) = 0 below -104, inf above
// 88.72, NaN stays NaN); the double version calls std::exp. exp_reference: std::exp.
void exp_array(const float* x, float* y, int64_t n);
void exp_array(const double* x, double* y, int64_t n);
template <typename T>
void exp_reference(const T* x, T* y, int64_t n);

// Row-wise softmax in place of an [rows, n] block (the max subtracted first).
template <typename T>
void softmax_rows(T* S, int rows, int n);
template <typename T>
void softmax_rows_reference(T* S, int rows, int n);

// The softmax's backward in place, row by row: dS = P * (dP - rowsum(dP * P)), dS given as
// dP ([rows, n] blocks, P the softmax output). The row sums in eight interleaved partial
// sums added in a fixed order (vectorisable; the AVX2 path fuses the products into FMAs).
template <typename T>
void softmax_backward_rows(const T* P, T* dS, int rows, int n);
template <typename T>
void softmax_backward_rows_reference(const T* P, T* dS, int rows, int n);

// C[M,N] = alpha * op(A)[M,K] * op(B)[K,N] + beta * C, all row-major.
// op(A) = A (stored [M,K], lda >= K) or A^T when ta (stored [K,M], lda >= M).
// op(B) = B (stored [K,N], ldb >= N) or B^T when tb (stored [N,K], ldb >= K).
// beta == 0 ignores the previous contents of C (NaN included).
template <typename T>
void gemm(bool ta, bool tb, int M, int N, int K, T alpha, const T* A, int lda, const T* B, int ldb, T beta, T* C, int ldc);
// C[M,N] = op(A) op(B) + bias (bias [N] added to every row; C's contents ignored): the
// bias added in the GEMM's own pass over C where the kernel allows it.
template <typename T>
void gemm_bias(bool ta, bool tb, int M, int N, int K, const T* A, int lda, const T* B, int ldb, const T* bias, T* C, int ldc);
template <typename T>
void gemm_reference(bool ta, bool tb, int M, int N, int K, T alpha, const T* A, int lda, const T* B, int ldb, T beta, T* C, int ldc);

// Multi-head scaled-dot-product self-attention (no mask).
//   qkv  [B, N, 3D]   q = qkv[..., 0:D], k = qkv[..., D:2D], v = qkv[..., 2D:3D];
//                     head h uses columns h*Dh .. (h+1)*Dh of each, Dh = D / H
//   out  [B, N, D]    head h written to columns h*Dh .. (h+1)*Dh
//   P    [B, H, N, N] softmax(q k^T / sqrt(Dh)), saved for backward
template <typename T>
void attention_forward(const T* qkv, T* out, T* P, int B, int N, int D, int H);
template <typename T>
void attention_forward_reference(const T* qkv, T* out, T* P, int B, int N, int D, int H);

// Adds the gradient of the attention above into dqkv [B, N, 3D] given dout [B, N, D].
// The reference's scratch: B*H*N*N elements of work space (the fast one keeps an N*N buffer
// per thread). The fast one assigns dqkv instead of adding into it when not accumulate.
template <typename T>
void attention_backward(const T* qkv, const T* P, const T* dout, T* dqkv, int B, int N, int D, int H, bool accumulate = true);
template <typename T>
void attention_backward_reference(const T* qkv, const T* P, const T* dout, T* dqkv, T* scratch, int B, int N, int D, int H);

}  // namespace nn
