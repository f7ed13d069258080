#include "nn/simd_avx2.h"

#include <algorithm>
#include <atomic>
#include <cstdlib>
#include <cstring>
#include <stdexcept>
#include <vector>

#include "nn/parallel.h"

#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
#define PHD_HAVE_AVX2_PATH 1
#include <immintrin.h>
// GCC 12's AVX-512 intrinsics start their results from _mm512_undefined_ps() and then warn,
// where they are inlined, that it "may be used uninitialized" (a false positive).
#if !defined(__clang__)
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#endif
#else
#define PHD_HAVE_AVX2_PATH 0
#endif

namespace nn {
namespace avx2 {

namespace {

bool cpu_has_avx2_fma() {
#if PHD_HAVE_AVX2_PATH
  __builtin_cpu_init();
  return __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
#else
  return false;
#endif
}

bool cpu_has_avx512f() {
#if PHD_HAVE_AVX2_PATH
  __builtin_cpu_init();
  return __builtin_cpu_supports("avx512f");
#else
  return false;
#endif
}

// PHD_SIMD: "0" the portable loops, "avx2" the 256-bit kernels alone, unset (or anything
// else) every kernel the CPU has.
bool env_is(const char* value) {
  const char* v = std::getenv("PHD_SIMD");
  return v && std::strcmp(v, value) == 0;
}

std::atomic<bool>& enabled_flag() {
  static std::atomic<bool> on(!env_is("0"));
  return on;
}

std::atomic<bool>& wide_flag() {
  static std::atomic<bool> on(!env_is("0") && !env_is("avx2"));
  return on;
}

}  // namespace

bool available() {
  static const bool cpu = cpu_has_avx2_fma();
  return cpu && enabled_flag().load(std::memory_order_relaxed);
}

void set_enabled(bool on) { enabled_flag().store(on, std::memory_order_relaxed); }

bool wide_available() {
  static const bool cpu = cpu_has_avx512f();
  return cpu && available() && wide_flag().load(std::memory_order_relaxed);
}

void set_wide_enabled(bool on) { wide_flag().store(on, std::memory_order_relaxed); }

#if PHD_HAVE_AVX2_PATH

namespace {

constexpr int kMR = 6;            // micro-kernel rows
constexpr int kNR = 16;           // micro-kernel columns (two AVX registers)
constexpr int kRowsPerTask = 24;  // rows of op(A) per task (4 micro-kernel blocks)

// One 6 x 16 block over k = 0 .. K-1 of a chunk of k: row r of op(A) is read at a[r] + k * ks
// (rows beyond the valid ones point at the last valid row and are discarded), b[] is
// [K][16]. The 12 accumulators start from init (the 6 x 16 sums of the previous chunks,
// exact floats, so the chain of FMAs continues as if unbroken) or from zero. At the last
// chunk the valid nr x nc part of the block is written to C as alpha acc + beta C (+ bias;
// masked loads and stores at an edge); at the others the accumulators go to out[6 x 16],
// where the next chunk takes them up.
__attribute__((target("avx2,fma"))) void micro_kernel(int K, const float* const* a, int64_t ks, const float* b, float alpha, float beta,
                                                      float* C, int ldc, int nr, int nc, const float* bias, const float* init, bool last,
                                                      float* out) {
  const float *a0 = a[0], *a1 = a[1], *a2 = a[2], *a3 = a[3], *a4 = a[4], *a5 = a[5];
  __m256 c00, c01, c10, c11, c20, c21, c30, c31, c40, c41, c50, c51;
  if (init) {
    c00 = _mm256_loadu_ps(init + 0 * kNR), c01 = _mm256_loadu_ps(init + 0 * kNR + 8);
    c10 = _mm256_loadu_ps(init + 1 * kNR), c11 = _mm256_loadu_ps(init + 1 * kNR + 8);
    c20 = _mm256_loadu_ps(init + 2 * kNR), c21 = _mm256_loadu_ps(init + 2 * kNR + 8);
    c30 = _mm256_loadu_ps(init + 3 * kNR), c31 = _mm256_loadu_ps(init + 3 * kNR + 8);
    c40 = _mm256_loadu_ps(init + 4 * kNR), c41 = _mm256_loadu_ps(init + 4 * kNR + 8);
    c50 = _mm256_loadu_ps(init + 5 * kNR), c51 = _mm256_loadu_ps(init + 5 * kNR + 8);
  } else {
    c00 = c01 = c10 = c11 = c20 = c21 = c30 = c31 = c40 = c41 = c50 = c51 = _mm256_setzero_ps();
  }
  for (int64_t k = 0, o = 0; k < K; ++k, o += ks, b += kNR) {
    const __m256 b0 = _mm256_loadu_ps(b), b1 = _mm256_loadu_ps(b + 8);
    __m256 x = _mm256_broadcast_ss(a0 + o);
    c00 = _mm256_fmadd_ps(x, b0, c00);
    c01 = _mm256_fmadd_ps(x, b1, c01);
    x = _mm256_broadcast_ss(a1 + o);
    c10 = _mm256_fmadd_ps(x, b0, c10);
    c11 = _mm256_fmadd_ps(x, b1, c11);
    x = _mm256_broadcast_ss(a2 + o);
    c20 = _mm256_fmadd_ps(x, b0, c20);
    c21 = _mm256_fmadd_ps(x, b1, c21);
    x = _mm256_broadcast_ss(a3 + o);
    c30 = _mm256_fmadd_ps(x, b0, c30);
    c31 = _mm256_fmadd_ps(x, b1, c31);
    x = _mm256_broadcast_ss(a4 + o);
    c40 = _mm256_fmadd_ps(x, b0, c40);
    c41 = _mm256_fmadd_ps(x, b1, c41);
    x = _mm256_broadcast_ss(a5 + o);
    c50 = _mm256_fmadd_ps(x, b0, c50);
    c51 = _mm256_fmadd_ps(x, b1, c51);
  }
  if (last) {
    const __m256 va = _mm256_set1_ps(alpha), vb = _mm256_set1_ps(beta);
    const __m256 acc[kMR][2] = {{c00, c01}, {c10, c11}, {c20, c21}, {c30, c31}, {c40, c41}, {c50, c51}};
    const __m256i lane = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
    const __m256i mask[2] = {_mm256_cmpgt_epi32(_mm256_set1_epi32(nc), lane), _mm256_cmpgt_epi32(_mm256_set1_epi32(nc - 8), lane)};
    const bool whole = nc == kNR;
    for (int r = 0; r < nr; ++r) {
      float* c = C + int64_t(r) * ldc;
      for (int h = 0; h < 2; ++h) {
        __m256 x = _mm256_mul_ps(va, acc[r][h]);
        // beta 0 ignores C (NaN included); otherwise alpha acc + beta C, then + bias.
        if (beta != 0.0f) {
          const __m256 cv = whole ? _mm256_loadu_ps(c + 8 * h) : _mm256_maskload_ps(c + 8 * h, mask[h]);
          x = _mm256_add_ps(x, _mm256_mul_ps(vb, cv));
        }
        if (bias) x = _mm256_add_ps(x, whole ? _mm256_loadu_ps(bias + 8 * h) : _mm256_maskload_ps(bias + 8 * h, mask[h]));
        if (whole)
          _mm256_storeu_ps(c + 8 * h, x);
        else
          _mm256_maskstore_ps(c + 8 * h, mask[h], x);
      }
    }
    return;
  }
  _mm256_storeu_ps(out + 0 * kNR, c00);
  _mm256_storeu_ps(out + 0 * kNR + 8, c01);
  _mm256_storeu_ps(out + 1 * kNR, c10);
  _mm256_storeu_ps(out + 1 * kNR + 8, c11);
  _mm256_storeu_ps(out + 2 * kNR, c20);
  _mm256_storeu_ps(out + 2 * kNR + 8, c21);
  _mm256_storeu_ps(out + 3 * kNR, c30);
  _mm256_storeu_ps(out + 3 * kNR + 8, c31);
  _mm256_storeu_ps(out + 4 * kNR, c40);
  _mm256_storeu_ps(out + 4 * kNR + 8, c41);
  _mm256_storeu_ps(out + 5 * kNR, c50);
  _mm256_storeu_ps(out + 5 * kNR + 8, c51);
}

// The 512-bit micro-kernel, for CPUs with AVX-512F: one 6 x 32 block, two strips of op(B)
// (b0, b1, each [K][16]) at once, one 16-lane register per row and strip. Every element is
// the same chain of FMAs over k as in micro_kernel, and the same alpha acc + beta C + bias
// after it, so the results are bit-identical to the AVX2 kernel's (each FMA rounds once,
// whatever the register width). The strips' accumulators come from init0 / init1 and go to
// out0 / out1 between chunks of k, as micro_kernel's; nc0 and nc1 are the valid columns of
// each strip (nc1 0: b1 is a copy of b0 whose results are dropped).
__attribute__((target("avx512f,fma"))) void micro_kernel_wide(int K, const float* const* a, int64_t ks, const float* b0, const float* b1,
                                                              float alpha, float beta, float* C, int ldc, int nr, int nc0, int nc1,
                                                              const float* bias, const float* init0, const float* init1, bool last,
                                                              float* out0, float* out1) {
  const float *a0 = a[0], *a1 = a[1], *a2 = a[2], *a3 = a[3], *a4 = a[4], *a5 = a[5];
  __m512 c00, c01, c10, c11, c20, c21, c30, c31, c40, c41, c50, c51;
  if (init0) {
    c00 = _mm512_loadu_ps(init0 + 0 * kNR), c01 = _mm512_loadu_ps(init1 + 0 * kNR);
    c10 = _mm512_loadu_ps(init0 + 1 * kNR), c11 = _mm512_loadu_ps(init1 + 1 * kNR);
    c20 = _mm512_loadu_ps(init0 + 2 * kNR), c21 = _mm512_loadu_ps(init1 + 2 * kNR);
    c30 = _mm512_loadu_ps(init0 + 3 * kNR), c31 = _mm512_loadu_ps(init1 + 3 * kNR);
    c40 = _mm512_loadu_ps(init0 + 4 * kNR), c41 = _mm512_loadu_ps(init1 + 4 * kNR);
    c50 = _mm512_loadu_ps(init0 + 5 * kNR), c51 = _mm512_loadu_ps(init1 + 5 * kNR);
  } else {
    c00 = c01 = c10 = c11 = c20 = c21 = c30 = c31 = c40 = c41 = c50 = c51 = _mm512_setzero_ps();
  }
  for (int64_t k = 0, o = 0; k < K; ++k, o += ks, b0 += kNR, b1 += kNR) {
    const __m512 v0 = _mm512_loadu_ps(b0), v1 = _mm512_loadu_ps(b1);
    __m512 x = _mm512_set1_ps(a0[o]);
    c00 = _mm512_fmadd_ps(x, v0, c00);
    c01 = _mm512_fmadd_ps(x, v1, c01);
    x = _mm512_set1_ps(a1[o]);
    c10 = _mm512_fmadd_ps(x, v0, c10);
    c11 = _mm512_fmadd_ps(x, v1, c11);
    x = _mm512_set1_ps(a2[o]);
    c20 = _mm512_fmadd_ps(x, v0, c20);
    c21 = _mm512_fmadd_ps(x, v1, c21);
    x = _mm512_set1_ps(a3[o]);
    c30 = _mm512_fmadd_ps(x, v0, c30);
    c31 = _mm512_fmadd_ps(x, v1, c31);
    x = _mm512_set1_ps(a4[o]);
    c40 = _mm512_fmadd_ps(x, v0, c40);
    c41 = _mm512_fmadd_ps(x, v1, c41);
    x = _mm512_set1_ps(a5[o]);
    c50 = _mm512_fmadd_ps(x, v0, c50);
    c51 = _mm512_fmadd_ps(x, v1, c51);
  }
  if (last) {
    const __m512 va = _mm512_set1_ps(alpha), vb = _mm512_set1_ps(beta);
    const __m512 acc[kMR][2] = {{c00, c01}, {c10, c11}, {c20, c21}, {c30, c31}, {c40, c41}, {c50, c51}};
    const int nc[2] = {nc0, nc1};
    for (int h = 0; h < 2; ++h) {
      if (nc[h] <= 0) continue;
      const __mmask16 m = nc[h] >= kNR ? __mmask16(0xFFFF) : __mmask16((1u << nc[h]) - 1u);
      const __m512 vbias = bias ? _mm512_maskz_loadu_ps(m, bias + kNR * h) : _mm512_setzero_ps();
      for (int r = 0; r < nr; ++r) {
        float* c = C + int64_t(r) * ldc + kNR * h;
        __m512 x = _mm512_mul_ps(va, acc[r][h]);
        // beta 0 ignores C (NaN included); otherwise alpha acc + beta C, then + bias.
        if (beta != 0.0f) x = _mm512_add_ps(x, _mm512_mul_ps(vb, _mm512_maskz_loadu_ps(m, c)));
        if (bias) x = _mm512_add_ps(x, vbias);
        _mm512_mask_storeu_ps(c, m, x);
      }
    }
    return;
  }
  _mm512_storeu_ps(out0 + 0 * kNR, c00);
  _mm512_storeu_ps(out1 + 0 * kNR, c01);
  _mm512_storeu_ps(out0 + 1 * kNR, c10);
  _mm512_storeu_ps(out1 + 1 * kNR, c11);
  _mm512_storeu_ps(out0 + 2 * kNR, c20);
  _mm512_storeu_ps(out1 + 2 * kNR, c21);
  _mm512_storeu_ps(out0 + 3 * kNR, c30);
  _mm512_storeu_ps(out1 + 3 * kNR, c31);
  _mm512_storeu_ps(out0 + 4 * kNR, c40);
  _mm512_storeu_ps(out1 + 4 * kNR, c41);
  _mm512_storeu_ps(out0 + 5 * kNR, c50);
  _mm512_storeu_ps(out1 + 5 * kNR, c51);
}

// op(B) columns [j0, j0 + 16) into bp [K][16], zero beyond N, for B stored transposed
// ([N][K]): each of the strip's 16 rows of B read in order.
void pack_bt_strip(int N, int K, const float* B, int ldb, int j0, float* bp) {
  const int nc = N - j0 < kNR ? N - j0 : kNR;
  for (int c = 0; c < kNR; ++c) {
    const float* src = B + int64_t(j0 + c) * ldb;
    if (c >= nc)
      for (int k = 0; k < K; ++k) bp[int64_t(k) * kNR + c] = 0.0f;
    else
      for (int k = 0; k < K; ++k) bp[int64_t(k) * kNR + c] = src[k];
  }
}

// Rows [k0, k1) of B (stored [K][N], not transposed) into the strips bp [strips][K][16],
// zero beyond N: each row read once, in order (a strip at a time would read every row's
// cache lines once per strip, across the whole of B).
void pack_b_rows(int N, int K, const float* B, int ldb, int k0, int k1, float* bp) {
  const int full = N / kNR, rest = N - full * kNR;
  for (int k = k0; k < k1; ++k) {
    const float* src = B + int64_t(k) * ldb;
    float* dst = bp + int64_t(k) * kNR;
    for (int s = 0; s < full; ++s) std::memcpy(dst + int64_t(s) * K * kNR, src + s * kNR, sizeof(float) * kNR);
    if (rest == 0) continue;
    float* d = dst + int64_t(full) * K * kNR;
    for (int c = 0; c < kNR; ++c) d[c] = c < rest ? src[full * kNR + c] : 0.0f;
  }
}

// Work space of the calling thread, grown as needed (never shrunk), 64-byte aligned (a
// packed strip's row is one cache line).
float* scratch(std::vector<float>& v, size_t n) {
  if (v.size() < n + 16) v.resize(n + 16);
  const uintptr_t p = reinterpret_cast<uintptr_t>(v.data());
  return v.data() + ((64 - p % 64) % 64) / sizeof(float);
}

// exp of 8 lanes: nn::exp_array's reduction and polynomial (see there), with FMA.
__attribute__((target("avx2,fma"))) inline __m256 exp8(__m256 v) {
  const __m256 c = _mm256_min_ps(_mm256_max_ps(v, _mm256_set1_ps(-104.0f)), _mm256_set1_ps(88.73f));
  const __m256 k = _mm256_round_ps(_mm256_mul_ps(c, _mm256_set1_ps(1.44269504088896341f)), _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC);
  __m256 r = _mm256_fnmadd_ps(k, _mm256_set1_ps(0.693359375f), c);
  r = _mm256_fnmadd_ps(k, _mm256_set1_ps(-2.12194440e-4f), r);
  __m256 p = _mm256_set1_ps(1.0f / 5040);
  p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(1.0f / 720));
  p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(1.0f / 120));
  p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(1.0f / 24));
  p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(1.0f / 6));
  p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(0.5f));
  p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(1.0f));
  p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(1.0f));
  const __m256i ki = _mm256_cvtps_epi32(k);
  const __m256i k1 = _mm256_srai_epi32(ki, 1), k2 = _mm256_sub_epi32(ki, k1);
  const __m256i bias = _mm256_set1_epi32(127);
  const __m256 s1 = _mm256_castsi256_ps(_mm256_slli_epi32(_mm256_add_epi32(k1, bias), 23));
  const __m256 s2 = _mm256_castsi256_ps(_mm256_slli_epi32(_mm256_add_epi32(k2, bias), 23));
  const __m256 e = _mm256_mul_ps(_mm256_mul_ps(p, s1), s2);
  return _mm256_blendv_ps(e, v, _mm256_cmp_ps(v, v, _CMP_UNORD_Q));  // NaN stays NaN
}

// The same on 16 lanes (AVX-512F): the same operations lane by lane, so the same bits.
__attribute__((target("avx512f,fma"))) inline __m512 exp16(__m512 v) {
  const __m512 c = _mm512_min_ps(_mm512_max_ps(v, _mm512_set1_ps(-104.0f)), _mm512_set1_ps(88.73f));
  const __m512 k =
      _mm512_roundscale_ps(_mm512_mul_ps(c, _mm512_set1_ps(1.44269504088896341f)), _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC);
  __m512 r = _mm512_fnmadd_ps(k, _mm512_set1_ps(0.693359375f), c);
  r = _mm512_fnmadd_ps(k, _mm512_set1_ps(-2.12194440e-4f), r);
  __m512 p = _mm512_set1_ps(1.0f / 5040);
  p = _mm512_fmadd_ps(p, r, _mm512_set1_ps(1.0f / 720));
  p = _mm512_fmadd_ps(p, r, _mm512_set1_ps(1.0f / 120));
  p = _mm512_fmadd_ps(p, r, _mm512_set1_ps(1.0f / 24));
  p = _mm512_fmadd_ps(p, r, _mm512_set1_ps(1.0f / 6));
  p = _mm512_fmadd_ps(p, r, _mm512_set1_ps(0.5f));
  p = _mm512_fmadd_ps(p, r, _mm512_set1_ps(1.0f));
  p = _mm512_fmadd_ps(p, r, _mm512_set1_ps(1.0f));
  const __m512i ki = _mm512_cvtps_epi32(k);
  const __m512i k1 = _mm512_srai_epi32(ki, 1), k2 = _mm512_sub_epi32(ki, k1);
  const __m512i bias = _mm512_set1_epi32(127);
  const __m512 s1 = _mm512_castsi512_ps(_mm512_slli_epi32(_mm512_add_epi32(k1, bias), 23));
  const __m512 s2 = _mm512_castsi512_ps(_mm512_slli_epi32(_mm512_add_epi32(k2, bias), 23));
  const __m512 e = _mm512_mul_ps(_mm512_mul_ps(p, s1), s2);
  return _mm512_mask_blend_ps(_mm512_cmp_ps_mask(v, v, _CMP_UNORD_Q), e, v);  // NaN stays NaN
}

// The first n - n % 16 values on 16 lanes (the caller's 8-lane loop does the rest); returns
// how many were done.
__attribute__((target("avx512f,fma"))) int64_t exp_wide(const float* x, float* y, int64_t n) {
  int64_t i = 0;
  for (; i + 16 <= n; i += 16) _mm512_storeu_ps(y + i, exp16(_mm512_loadu_ps(x + i)));
  return i;
}

__attribute__((target("avx2,fma"))) void exp_avx2(const float* x, float* y, int64_t n, bool wide) {
  int64_t i = wide ? exp_wide(x, y, n) : 0;
  for (; i + 8 <= n; i += 8) _mm256_storeu_ps(y + i, exp8(_mm256_loadu_ps(x + i)));
  if (i < n) {
    alignas(32) float t[8] = {0, 0, 0, 0, 0, 0, 0, 0};
    for (int64_t j = i; j < n; ++j) t[j - i] = x[j];
    _mm256_store_ps(t, exp8(_mm256_load_ps(t)));
    for (int64_t j = i; j < n; ++j) y[j] = t[j - i];
  }
}

// The high 8 lanes of a 16-lane register (AVX-512F alone has no 32-bit-lane extract).
__attribute__((target("avx512f,fma"))) inline __m256 high8(__m512 v) {
  return _mm256_castpd_ps(_mm512_extractf64x4_pd(_mm512_castps_pd(v), 1));
}

// softmax_row_avx2's exp-and-sum pass over the first n - n % 16 values on 16 lanes: each
// block's low 8 lanes are added to the 8-lane accumulator acc8 and then its high 8, the
// order of the 8-lane loop, so the sums are the same bits. Returns how many were done.
__attribute__((target("avx512f,fma"))) int softmax_exp_sum_wide(float* row, int n, float m, float* acc8) {
  const __m512 vmax = _mm512_set1_ps(m);
  __m256 acc = _mm256_loadu_ps(acc8);
  int j = 0;
  for (; j + 16 <= n; j += 16) {
    const __m512 e = exp16(_mm512_sub_ps(_mm512_loadu_ps(row + j), vmax));
    _mm512_storeu_ps(row + j, e);
    acc = _mm256_add_ps(acc, _mm512_castps512_ps256(e));
    acc = _mm256_add_ps(acc, high8(e));
  }
  _mm256_storeu_ps(acc8, acc);
  return j;
}

// y[j] = s * x[j] for the first n - n % 16 values; returns how many were done.
__attribute__((target("avx512f,fma"))) int scale_wide(const float* x, float s, float* y, int n) {
  const __m512 v = _mm512_set1_ps(s);
  int j = 0;
  for (; j + 16 <= n; j += 16) _mm512_storeu_ps(y + j, _mm512_mul_ps(_mm512_loadu_ps(x + j), v));
  return j;
}

__attribute__((target("avx2,fma"))) void softmax_row_avx2(float* row, int n, bool wide) {
  float m = row[0];
  int j = 0;
  if (n >= 8) {
    __m256 vm = _mm256_loadu_ps(row);
    for (j = 8; j + 8 <= n; j += 8) vm = _mm256_max_ps(vm, _mm256_loadu_ps(row + j));
    alignas(32) float t[8];
    _mm256_store_ps(t, vm);
    for (int l = 0; l < 8; ++l) m = t[l] > m ? t[l] : m;
  }
  for (; j < n; ++j) m = row[j] > m ? row[j] : m;
  // Lane l of the accumulator sums the terms j = l (mod 8), as the portable loop's part[l].
  const __m256 vmax = _mm256_set1_ps(m);
  alignas(32) float part[8] = {0, 0, 0, 0, 0, 0, 0, 0};
  j = wide ? softmax_exp_sum_wide(row, n, m, part) : 0;
  __m256 acc = _mm256_load_ps(part);
  for (; j + 8 <= n; j += 8) {
    const __m256 e = exp8(_mm256_sub_ps(_mm256_loadu_ps(row + j), vmax));
    _mm256_storeu_ps(row + j, e);
    acc = _mm256_add_ps(acc, e);
  }
  _mm256_store_ps(part, acc);
  if (j < n) {
    alignas(32) float t[8] = {0, 0, 0, 0, 0, 0, 0, 0};
    for (int l = j; l < n; ++l) t[l - j] = row[l] - m;
    _mm256_store_ps(t, exp8(_mm256_load_ps(t)));
    for (int l = j; l < n; ++l) {
      row[l] = t[l - j];
      part[l & 7] += t[l - j];
    }
  }
  const float sum = ((part[0] + part[1]) + (part[2] + part[3])) + ((part[4] + part[5]) + (part[6] + part[7]));
  const __m256 inv = _mm256_set1_ps(1.0f / sum);
  for (j = wide ? scale_wide(row, 1.0f / sum, row, n) : 0; j + 8 <= n; j += 8)
    _mm256_storeu_ps(row + j, _mm256_mul_ps(_mm256_loadu_ps(row + j), inv));
  for (; j < n; ++j) row[j] *= 1.0f / sum;
}

__attribute__((target("avx2,fma"))) void softmax_backward_row_avx2(const float* p, float* d, int n) {
  __m256 acc = _mm256_setzero_ps();
  int j = 0;
  for (; j + 8 <= n; j += 8) acc = _mm256_fmadd_ps(_mm256_loadu_ps(d + j), _mm256_loadu_ps(p + j), acc);
  alignas(32) float part[8];
  _mm256_store_ps(part, acc);
  for (; j < n; ++j) part[j & 7] += d[j] * p[j];
  const float dot = ((part[0] + part[1]) + (part[2] + part[3])) + ((part[4] + part[5]) + (part[6] + part[7]));
  const __m256 vdot = _mm256_set1_ps(dot);
  for (j = 0; j + 8 <= n; j += 8)
    _mm256_storeu_ps(d + j, _mm256_mul_ps(_mm256_loadu_ps(p + j), _mm256_sub_ps(_mm256_loadu_ps(d + j), vdot)));
  for (; j < n; ++j) d[j] = p[j] * (d[j] - dot);
}

// GELU of 8 lanes: 2u = 2 sqrt(2/pi) (x + 0.044715 x^3), then 0.5 x (2 - 2 / (exp(2u) + 1)),
// unfused, in the portable loop's order.
__attribute__((target("avx2,fma"))) inline __m256 gelu8(__m256 v) {
  const __m256 x3 = _mm256_mul_ps(_mm256_mul_ps(_mm256_mul_ps(_mm256_set1_ps(0.044715f), v), v), v);
  const __m256 e = exp8(_mm256_mul_ps(_mm256_set1_ps(float(2 * 0.7978845608028654)), _mm256_add_ps(v, x3)));
  const __m256 two = _mm256_set1_ps(2.0f);
  const __m256 t = _mm256_sub_ps(two, _mm256_div_ps(two, _mm256_add_ps(e, _mm256_set1_ps(1.0f))));
  return _mm256_mul_ps(_mm256_mul_ps(_mm256_set1_ps(0.5f), v), t);
}

// The same on 16 lanes, operation for operation (the same bits).
__attribute__((target("avx512f,fma"))) inline __m512 gelu16(__m512 v) {
  const __m512 x3 = _mm512_mul_ps(_mm512_mul_ps(_mm512_mul_ps(_mm512_set1_ps(0.044715f), v), v), v);
  const __m512 e = exp16(_mm512_mul_ps(_mm512_set1_ps(float(2 * 0.7978845608028654)), _mm512_add_ps(v, x3)));
  const __m512 two = _mm512_set1_ps(2.0f);
  const __m512 t = _mm512_sub_ps(two, _mm512_div_ps(two, _mm512_add_ps(e, _mm512_set1_ps(1.0f))));
  return _mm512_mul_ps(_mm512_mul_ps(_mm512_set1_ps(0.5f), v), t);
}

// The first n - n % 16 values on 16 lanes; returns how many were done.
__attribute__((target("avx512f,fma"))) int64_t gelu_wide(const float* x, float* y, int64_t n) {
  int64_t i = 0;
  for (; i + 16 <= n; i += 16) _mm512_storeu_ps(y + i, gelu16(_mm512_loadu_ps(x + i)));
  return i;
}

__attribute__((target("avx2,fma"))) void gelu_avx2(const float* x, float* y, int64_t n, bool wide) {
  int64_t i = wide ? gelu_wide(x, y, n) : 0;
  for (; i + 8 <= n; i += 8) _mm256_storeu_ps(y + i, gelu8(_mm256_loadu_ps(x + i)));
  if (i < n) {
    alignas(32) float t[8] = {0, 0, 0, 0, 0, 0, 0, 0};
    for (int64_t j = i; j < n; ++j) t[j - i] = x[j];
    _mm256_store_ps(t, gelu8(_mm256_load_ps(t)));
    for (int64_t j = i; j < n; ++j) y[j] = t[j - i];
  }
}

// What the row tasks of one product share.
struct GemmTask {
  bool ta;
  int M, N, K;
  float alpha;
  const float* A;
  int lda;
  const float* bp;  // op(B) packed: [strips][K][16]
  float beta;
  float* C;
  int ldc;
  const float* bias;
  int strips;
  bool wide;  // the 512-bit micro-kernel, two strips at a time (micro_kernel_wide)
};

// k per chunk at most. A long k (the weight gradients': k runs over every token of the
// batch) is cut into equal chunks, and each chunk runs over all the strips and blocks of
// the task while its part of op(A) and each strip's part of op(B) stay in cache; the
// accumulators carry over from chunk to chunk (micro_kernel), so the result is the same
// bits as one pass over k.
constexpr int kChunkK = 384;

// Rows [r0, r0 + 24) of C: every strip and micro-kernel block, a chunk of k at a time.
void gemm_rows(const GemmTask& g, int r0) {
  const int rows = g.M - r0 < kRowsPerTask ? g.M - r0 : kRowsPerTask;
  const int blocks = (rows + kMR - 1) / kMR;
  const int chunks = (g.K + kChunkK - 1) / kChunkK, kc = (g.K + chunks - 1) / chunks;
  // Per block and strip: its accumulators between chunks; one strip more for the wide
  // kernel's dropped second strip when the strips are odd in number.
  thread_local std::vector<float> acc_space;
  float* acc = scratch(acc_space, size_t(blocks) * (g.strips + 1) * kMR * kNR);
  // op(A) is read in place: element (i, k) at A + i * rs + k * ks.
  const int64_t rs = g.ta ? 1 : g.lda, ks = g.ta ? g.lda : 1;
  const int step = g.wide ? 2 : 1;
  for (int c = 0; c < chunks; ++c) {
    const int k0 = c * kc, kn = g.K - k0 < kc ? g.K - k0 : kc;
    const bool last = c == chunks - 1;
    for (int s = 0; s < g.strips; s += step) {
      const int j0 = s * kNR, nc = g.N - j0 < kNR ? g.N - j0 : kNR;
      const bool pair = s + 1 < g.strips;  // wide: a second strip, else a copy of the first, dropped
      const int nc1 = pair ? std::min(kNR, g.N - j0 - kNR) : 0;
      const float* b0 = g.bp + (int64_t(s) * g.K + k0) * kNR;
      const float* b1 = pair ? b0 + int64_t(g.K) * kNR : b0;
      for (int q = 0; q < blocks; ++q) {
        const int i0 = r0 + q * kMR, nr = g.M - i0 < kMR ? g.M - i0 : kMR;
        float* slot = acc + (int64_t(s) * blocks + q) * kMR * kNR;
        const float* a[kMR];
        for (int r = 0; r < kMR; ++r) a[r] = g.A + int64_t(i0 + (r < nr ? r : nr - 1)) * rs + int64_t(k0) * ks;
        float* C = g.C + int64_t(i0) * g.ldc + j0;
        const float* bias = g.bias ? g.bias + j0 : nullptr;
        if (g.wide) {
          float* slot1 = acc + (int64_t(pair ? s + 1 : g.strips) * blocks + q) * kMR * kNR;
          micro_kernel_wide(kn, a, ks, b0, b1, g.alpha, g.beta, C, g.ldc, nr, nc, nc1, bias, c > 0 ? slot : nullptr,
                            c > 0 ? slot1 : nullptr, last, slot, slot1);
        } else {
          micro_kernel(kn, a, ks, b0, g.alpha, g.beta, C, g.ldc, nr, nc, bias, c > 0 ? slot : nullptr, last, slot);
        }
      }
    }
  }
}

// GELU's derivative of 8 lanes: with e = exp(2u) and t = 1 - 2 / (e + 1) (= tanh u),
// 0.5 (1 + t) + 0.5 x (1 - t^2) sqrt(2/pi) (1 + 3 0.044715 x^2), unfused, in the portable
// loop's order.
__attribute__((target("avx2,fma"))) inline __m256 gelu_grad8(__m256 v) {
  const __m256 x3 = _mm256_mul_ps(_mm256_mul_ps(_mm256_mul_ps(_mm256_set1_ps(0.044715f), v), v), v);
  const __m256 e = exp8(_mm256_mul_ps(_mm256_set1_ps(float(2 * 0.7978845608028654)), _mm256_add_ps(v, x3)));
  const __m256 one = _mm256_set1_ps(1.0f), half = _mm256_set1_ps(0.5f);
  const __m256 t = _mm256_sub_ps(one, _mm256_div_ps(_mm256_set1_ps(2.0f), _mm256_add_ps(e, one)));
  const __m256 left = _mm256_mul_ps(half, _mm256_add_ps(one, t));
  __m256 right = _mm256_mul_ps(_mm256_mul_ps(half, v), _mm256_sub_ps(one, _mm256_mul_ps(t, t)));
  right = _mm256_mul_ps(right, _mm256_set1_ps(float(0.7978845608028654)));
  right = _mm256_mul_ps(right, _mm256_add_ps(one, _mm256_mul_ps(_mm256_mul_ps(_mm256_set1_ps(float(3 * 0.044715)), v), v)));
  return _mm256_add_ps(left, right);
}

// The same on 16 lanes, operation for operation (the same bits).
__attribute__((target("avx512f,fma"))) inline __m512 gelu_grad16(__m512 v) {
  const __m512 x3 = _mm512_mul_ps(_mm512_mul_ps(_mm512_mul_ps(_mm512_set1_ps(0.044715f), v), v), v);
  const __m512 e = exp16(_mm512_mul_ps(_mm512_set1_ps(float(2 * 0.7978845608028654)), _mm512_add_ps(v, x3)));
  const __m512 one = _mm512_set1_ps(1.0f), half = _mm512_set1_ps(0.5f);
  const __m512 t = _mm512_sub_ps(one, _mm512_div_ps(_mm512_set1_ps(2.0f), _mm512_add_ps(e, one)));
  const __m512 left = _mm512_mul_ps(half, _mm512_add_ps(one, t));
  __m512 right = _mm512_mul_ps(_mm512_mul_ps(half, v), _mm512_sub_ps(one, _mm512_mul_ps(t, t)));
  right = _mm512_mul_ps(right, _mm512_set1_ps(float(0.7978845608028654)));
  right = _mm512_mul_ps(right, _mm512_add_ps(one, _mm512_mul_ps(_mm512_mul_ps(_mm512_set1_ps(float(3 * 0.044715)), v), v)));
  return _mm512_add_ps(left, right);
}

// The first n - n % 16 values on 16 lanes; returns how many were done.
__attribute__((target("avx512f,fma"))) int64_t gelu_backward_wide(const float* x, const float* g, float* gx, int64_t n, bool add) {
  int64_t i = 0;
  for (; i + 16 <= n; i += 16) {
    const __m512 d = _mm512_mul_ps(_mm512_loadu_ps(g + i), gelu_grad16(_mm512_loadu_ps(x + i)));
    _mm512_storeu_ps(gx + i, add ? _mm512_add_ps(_mm512_loadu_ps(gx + i), d) : d);
  }
  return i;
}

__attribute__((target("avx2,fma"))) void gelu_backward_avx2(const float* x, const float* g, float* gx, int64_t n, bool add, bool wide) {
  int64_t i = wide ? gelu_backward_wide(x, g, gx, n, add) : 0;
  for (; i + 8 <= n; i += 8) {
    const __m256 d = _mm256_mul_ps(_mm256_loadu_ps(g + i), gelu_grad8(_mm256_loadu_ps(x + i)));
    _mm256_storeu_ps(gx + i, add ? _mm256_add_ps(_mm256_loadu_ps(gx + i), d) : d);
  }
  if (i < n) {
    alignas(32) float t[8] = {0, 0, 0, 0, 0, 0, 0, 0};
    for (int64_t j = i; j < n; ++j) t[j - i] = x[j];
    _mm256_store_ps(t, gelu_grad8(_mm256_load_ps(t)));
    for (int64_t j = i; j < n; ++j) gx[j] = add ? gx[j] + g[j] * t[j - i] : g[j] * t[j - i];
  }
}

}  // namespace

void gelu(const float* x, float* y, int64_t n) { gelu_avx2(x, y, n, wide_available()); }
void gelu_backward(const float* x, const float* g, float* gx, int64_t n, bool add) {
  gelu_backward_avx2(x, g, gx, n, add, wide_available());
}
void exp(const float* x, float* y, int64_t n) { exp_avx2(x, y, n, wide_available()); }
void softmax_row(float* row, int n) { softmax_row_avx2(row, n, wide_available()); }
void softmax_backward_row(const float* p, float* d, int n) { softmax_backward_row_avx2(p, d, n); }

void gemm(bool ta, bool tb, int M, int N, int K, float alpha, const float* A, int lda, const float* B, int ldb, float beta, float* C,
          int ldc, bool parallel, const float* bias) {
  if (M <= 0 || N <= 0) return;
  if (K <= 0) {
    for (int i = 0; i < M; ++i)
      for (int j = 0; j < N; ++j) {
        float& c = C[int64_t(i) * ldc + j];
        c = beta == 0.0f ? 0.0f : beta * c;
        if (bias) c += bias[j];
      }
    return;
  }
  const int strips = (N + kNR - 1) / kNR;
  thread_local std::vector<float> b_space;
  float* bp = scratch(b_space, size_t(strips) * K * kNR);
  const bool par = parallel && !in_parallel() && double(M) * N * K >= double(1 << 17);
  const bool par_pack = par && int64_t(strips) * K * kNR >= (1 << 16);
  if (tb) {
    parallel_for(
        strips, [&](int64_t s) { pack_bt_strip(N, K, B, ldb, int(s) * kNR, bp + s * int64_t(K) * kNR); }, par_pack ? 2 : strips + 1);
  } else {
    constexpr int kRows = 256;  // rows of B per packing task (a copy: any split gives the same bytes)
    const int chunks = (K + kRows - 1) / kRows;
    parallel_for(
        chunks, [&](int64_t q) { pack_b_rows(N, K, B, ldb, int(q) * kRows, std::min(K, int(q + 1) * kRows), bp); },
        par_pack ? 2 : chunks + 1);
  }
  const GemmTask g{ta, M, N, K, alpha, A, lda, bp, beta, C, ldc, bias, strips, wide_available()};
  const int tasks = (M + kRowsPerTask - 1) / kRowsPerTask;
  parallel_for(
      tasks, [&](int64_t t) { gemm_rows(g, int(t) * kRowsPerTask); }, par ? 2 : int64_t(tasks) + 1);
}

#else

void gemm(bool, bool, int, int, int, float, const float*, int, const float*, int, float, float*, int, bool, const float*) {
  throw std::logic_error("nn::avx2::gemm called on a build without the AVX2 path");
}
void gelu(const float*, float*, int64_t) { throw std::logic_error("nn::avx2::gelu called on a build without the AVX2 path"); }
void gelu_backward(const float*, const float*, float*, int64_t, bool) {
  throw std::logic_error("nn::avx2::gelu_backward called on a build without the AVX2 path");
}
void exp(const float*, float*, int64_t) { throw std::logic_error("nn::avx2::exp called on a build without the AVX2 path"); }
void softmax_row(float*, int) { throw std::logic_error("nn::avx2::softmax_row called on a build without the AVX2 path"); }
void softmax_backward_row(const float*, float*, int) {
  throw std::logic_error("nn::avx2::softmax_backward_row called on a build without the AVX2 path");
}

#endif

}  // namespace avx2
}  // namespace nn
