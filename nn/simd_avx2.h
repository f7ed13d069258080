// nn/simd_avx2.h — float kernels for x86-64 CPUs with AVX2 and FMA, chosen at run time:
// the GEMM, exp, GELU and its backward, and the softmax rows of attention (the rest of the library is built for
// baseline x86-64, so one binary runs on any x86-64 CPU; on others, and where the CPU
// lacks AVX2/FMA, nn::gemm uses Eigen and exp/softmax their portable loops).
//
// The GEMM
//
// How it works (the classic packed-panel scheme, in the simplest form that reaches most of
// the FMA units' throughput):
//   1. op(B) is copied into strips of 16 columns, each [K][16] contiguous (zero-padded);
//   2. each task takes 24 rows of op(A), copies them into blocks of 6 rows, [K][6]
//      contiguous (zero-padded), and for every strip runs the 6 x 16 micro-kernel: 12 AVX
//      accumulators, per k two loads of B, six broadcasts of A and twelve FMAs;
//   3. the 6 x 16 result is scaled by alpha and added to beta * C for the valid part.
// Every element of C is one sequential FMA chain over k = 0 .. K-1, whatever the tasks,
// the thread count or the position of the element in a block: results are bit-identical
// for any thread count and any blocking, and equal to gemm_reference up to rounding.
//
// On CPUs with AVX-512F (wide_available()), step 2 runs a 6 x 32 micro-kernel instead: two
// strips at once, one 512-bit register per row and strip, twice the work per instruction.
// Its chain of FMAs per element is the same, so are its bits. exp, the softmax row's
// exp-and-sum pass and GELU (forward and backward) likewise take 16 lanes at a time with
// the 8-lane code's operations lane by lane (the softmax sum adds each 16-lane block's low
// half, then its high half, to the 8 partial sums: the 8-lane loop's order). The file is
// built with -ffp-contract=off so that the compiler fuses no multiply and add of its own.
#pragma once

#include <cstdint>

namespace nn {
namespace avx2 {

// True when the CPU has AVX2 and FMA (read once) and this path is enabled (see below).
bool available();
// Enables or disables the path (default: enabled where the CPU has it; the environment
// variable PHD_SIMD=0 disables it at start). For tests and benchmarks.
void set_enabled(bool on);

// True when, in addition, the CPU has AVX-512F and the wide kernels are enabled (default:
// where the CPU has it; PHD_SIMD=avx2 disables them at start): the GEMM then runs a 6 x 32
// micro-kernel on 512-bit registers, with the same FMA chain per element, so its results are
// bit-identical to the 256-bit kernel's. For tests and benchmarks.
bool wide_available();
void set_wide_enabled(bool on);

// C[M,N] = alpha op(A) op(B) + beta C (+ bias[j] on every row when bias is not null),
// row-major, as nn::gemm (beta 0 ignores C). Tasks over 24-row blocks run in parallel when
// `parallel` and the product is large enough. Only call when available().
void gemm(bool ta, bool tb, int M, int N, int K, float alpha, const float* A, int lda, const float* B, int ldb, float beta, float* C,
          int ldc, bool parallel, const float* bias = nullptr);

// GELU (tanh form, as nn::gelu) of n values: y = 0.5 x (2 - 2 / (exp(2u) + 1)).
void gelu(const float* x, float* y, int64_t n);
// Its backward: gx[i] += g[i] * GELU'(x[i]) (the formula of nn::gelu's portable backward);
// gx[i] = g[i] * GELU'(x[i]) when not add.
void gelu_backward(const float* x, const float* g, float* gx, int64_t n, bool add);

// y[i] = exp(x[i]), the algorithm of nn::exp_array's portable loop, 8 lanes with FMA.
void exp(const float* x, float* y, int64_t n);

// One softmax row in place, as nn::softmax_rows: max, exp(x - max), the sum in 8
// interleaved partial sums added in the same fixed order, scale.
void softmax_row(float* row, int n);

// One softmax backward row in place, as nn::softmax_backward_rows: d = p * (d - dot(d, p)),
// the dot in 8 lanes (lane l: the terms j = l mod 8, with FMA) added in the portable loop's
// fixed order.
void softmax_backward_row(const float* p, float* d, int n);

}  // namespace avx2
}  // namespace nn
