// Fast kernels against their naive references.
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <vector>

#include "nn/kernels.h"
#include "nn/ops.h"
#include "nn/parallel.h"
#include "nn/rng.h"
#include "nn/simd_avx2.h"

using namespace nn;

namespace {

template <typename T>
std::vector<T> random_vec(Rng& rng, size_t n) {
  std::vector<T> v(n);
  for (T& x : v) x = T(rng.normal());
  return v;
}

template <typename T>
double max_rel_diff(const std::vector<T>& a, const std::vector<T>& b) {
  double m = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    const double d = std::fabs(double(a[i]) - double(b[i])) / std::fmax(1.0, std::fabs(double(b[i])));
    m = std::fmax(m, std::isnan(d) ? INFINITY : d);
  }
  return m;
}

template <typename T>
void check_gemm(double tol) {
  Rng rng(11);
  // Sizes straddle the 64 x 256 output tiles, and the AVX2 path's chunks of k (a long k: the
  // weight gradients'); strides wider than the matrices.
  const int sizes[][3] = {{1, 1, 1}, {7, 5, 3}, {67, 300, 45}, {130, 257, 129}, {300, 64, 256}, {29, 37, 1000}};
  for (const auto& sz : sizes) {
    const int M = sz[0], N = sz[1], K = sz[2];
    for (int ta = 0; ta < 2; ++ta)
      for (int tb = 0; tb < 2; ++tb)
        for (T beta : {T(0), T(1), T(0.5)}) {
          const int lda = (ta ? M : K) + 3, ldb = (tb ? K : N) + 1, ldc = N + 2;
          auto A = random_vec<T>(rng, size_t(ta ? K : M) * lda);
          auto B = random_vec<T>(rng, size_t(tb ? N : K) * ldb);
          auto C0 = random_vec<T>(rng, size_t(M) * ldc);
          auto C1 = C0;
          gemm<T>(ta, tb, M, N, K, T(0.7), A.data(), lda, B.data(), ldb, beta, C0.data(), ldc);
          gemm_reference<T>(ta, tb, M, N, K, T(0.7), A.data(), lda, B.data(), ldb, beta, C1.data(), ldc);
          INFO("M=" << M << " N=" << N << " K=" << K << " ta=" << ta << " tb=" << tb << " beta=" << beta);
          CHECK(max_rel_diff(C0, C1) < tol * std::max(1.0, K / 256.0));  // rounding grows with the length of the sums
        }
  }
}

template <typename T>
void check_attention(double tol) {
  Rng rng(5);
  const int shapes[][4] = {{1, 7, 8, 2}, {2, 33, 32, 4}, {3, 70, 48, 8}};
  for (const auto& s : shapes) {
    const int B = s[0], N = s[1], D = s[2], H = s[3];
    auto qkv = random_vec<T>(rng, size_t(B) * N * 3 * D);
    std::vector<T> o0(size_t(B) * N * D), o1(o0.size()), P0(size_t(B) * H * N * N), P1(P0.size());
    attention_forward<T>(qkv.data(), o0.data(), P0.data(), B, N, D, H);
    attention_forward_reference<T>(qkv.data(), o1.data(), P1.data(), B, N, D, H);
    INFO("B=" << B << " N=" << N << " D=" << D << " H=" << H);
    CHECK(max_rel_diff(o0, o1) < tol);
    CHECK(max_rel_diff(P0, P1) < tol);
    auto dout = random_vec<T>(rng, o0.size());
    auto g0 = random_vec<T>(rng, qkv.size());  // backward adds: start from the same non-zero
    auto g1 = g0;
    std::vector<T> scratch(P0.size());
    attention_backward<T>(qkv.data(), P1.data(), dout.data(), g0.data(), B, N, D, H);
    attention_backward_reference<T>(qkv.data(), P1.data(), dout.data(), g1.data(), scratch.data(), B, N, D, H);
    CHECK(max_rel_diff(g0, g1) < tol);
  }
}

// Runs f with the AVX2/FMA path off, then on where the CPU has it (saying so otherwise).
template <class F>
void each_float_path(F&& f) {
  avx2::set_enabled(false);
  {
    INFO("portable path (Eigen, portable loops)");
    f();
  }
  avx2::set_enabled(true);
  if (!avx2::available()) {
    WARN("this CPU (or build) has no AVX2/FMA: that path is not tested here");
    return;
  }
  avx2::set_wide_enabled(false);
  {
    INFO("AVX2/FMA path, 256-bit kernels");
    f();
  }
  avx2::set_wide_enabled(true);
  if (!avx2::wide_available()) {
    WARN("this CPU has no AVX-512F: the 512-bit GEMM kernel is not tested here");
    return;
  }
  INFO("AVX2/FMA path with the 512-bit GEMM kernel");
  f();
}

}  // namespace

TEST_CASE("gemm matches its reference", "[nn][kernels]") {
  check_gemm<double>(1e-12);
  each_float_path([] { check_gemm<float>(2e-5); });
}

TEST_CASE("attention matches its reference", "[nn][kernels]") {
  check_attention<double>(1e-12);
  each_float_path([] { check_attention<float>(2e-5); });
}

TEST_CASE("gemm with a bias matches gemm then the bias", "[nn][kernels]") {
  each_float_path([] {
    Rng rng(3);
    for (int M : {1, 5, 31, 300})
      for (int N : {3, 16, 64, 193}) {
        const int K = 37;
        auto A = random_vec<float>(rng, size_t(M) * K), B = random_vec<float>(rng, size_t(N) * K), b = random_vec<float>(rng, N);
        std::vector<float> C0(size_t(M) * N, NAN), C1(C0.size());
        gemm_bias<float>(false, true, M, N, K, A.data(), K, B.data(), K, b.data(), C0.data(), N);
        gemm_reference<float>(false, true, M, N, K, 1.0f, A.data(), K, B.data(), K, 0.0f, C1.data(), N);
        for (int i = 0; i < M; ++i)
          for (int j = 0; j < N; ++j) C1[size_t(i) * N + j] += b[size_t(j)];
        INFO("M=" << M << " N=" << N);
        CHECK(max_rel_diff(C0, C1) < 2e-5);
      }
  });
}

TEST_CASE("gemm is bit-identical with 1 and 2 threads on both paths", "[nn][kernels][determinism]") {
  each_float_path([] {
    Rng rng(9);
    const int M = 301, N = 192, K = 64;
    auto A = random_vec<float>(rng, size_t(M) * K), B = random_vec<float>(rng, size_t(N) * K);
    std::vector<float> C1(size_t(M) * N), C2(C1.size());
    const int before = max_threads();
    set_threads(1);
    gemm<float>(false, true, M, N, K, 1.0f, A.data(), K, B.data(), K, 0.0f, C1.data(), N);
    set_threads(2);
    gemm<float>(false, true, M, N, K, 1.0f, A.data(), K, B.data(), K, 0.0f, C2.data(), N);
    set_threads(before);
    CHECK(C1 == C2);
  });
}

TEST_CASE("the AVX2 GEMM computes each element as one FMA chain over k, whatever its chunks of k", "[nn][kernels][determinism]") {
  if (!avx2::available()) {
    WARN("this CPU (or build) has no AVX2/FMA: that path is not tested here");
    return;
  }
  Rng rng(21);
  for (int K : {1, 383, 384, 385, 1000, 4816})
    for (int ta = 0; ta < 2; ++ta)
      for (int tb = 0; tb < 2; ++tb) {
        const int M = 13, N = 21, lda = ta ? M : K, ldb = tb ? K : N;
        auto A = random_vec<float>(rng, size_t(M) * K), B = random_vec<float>(rng, size_t(N) * K);
        std::vector<float> C(size_t(M) * N), chain(C.size());
        gemm<float>(ta, tb, M, N, K, 1.0f, A.data(), lda, B.data(), ldb, 0.0f, C.data(), N);
        for (int i = 0; i < M; ++i)
          for (int j = 0; j < N; ++j) {
            float acc = 0;
            for (int k = 0; k < K; ++k) {
              const float a = ta ? A[size_t(k) * lda + i] : A[size_t(i) * lda + k];
              const float b = tb ? B[size_t(j) * ldb + k] : B[size_t(k) * ldb + j];
              acc = std::fma(a, b, acc);
            }
            chain[size_t(i) * N + j] = acc;
          }
        INFO("K=" << K << " ta=" << ta << " tb=" << tb);
        CHECK(C == chain);
      }
}

TEST_CASE("the 512-bit GEMM kernel gives the 256-bit kernel's bits", "[nn][kernels][determinism]") {
  if (!avx2::wide_available()) {
    WARN("this CPU (or build) has no AVX-512F: the 512-bit GEMM kernel is not tested here");
    return;
  }
  Rng rng(33);
  // Odd and even strip counts, edges of a strip, one and several chunks of k, beta, bias.
  const int shapes[][3] = {{1, 1, 1}, {7, 16, 5}, {13, 17, 31}, {29, 48, 385}, {50, 283, 32}, {283, 32, 283}, {6, 3, 1000}, {61, 95, 64}};
  for (const auto& sh : shapes)
    for (int ta = 0; ta < 2; ++ta)
      for (int tb = 0; tb < 2; ++tb)
        for (int variant = 0; variant < 3; ++variant) {
          const int M = sh[0], N = sh[1], K = sh[2], lda = ta ? M : K, ldb = tb ? K : N;
          auto A = random_vec<float>(rng, size_t(M) * K), B = random_vec<float>(rng, size_t(N) * K);
          auto bias = random_vec<float>(rng, size_t(N)), C0 = random_vec<float>(rng, size_t(M) * N);
          const float alpha = variant == 0 ? 1.0f : 0.37f, beta = variant == 1 ? 0.8f : 0.0f;
          const float* b = variant == 2 ? bias.data() : nullptr;
          std::vector<float> narrow = C0, wide = C0;
          avx2::set_wide_enabled(false);
          avx2::gemm(ta, tb, M, N, K, alpha, A.data(), lda, B.data(), ldb, beta, narrow.data(), N, true, b);
          avx2::set_wide_enabled(true);
          avx2::gemm(ta, tb, M, N, K, alpha, A.data(), lda, B.data(), ldb, beta, wide.data(), N, true, b);
          INFO("M=" << M << " N=" << N << " K=" << K << " ta=" << ta << " tb=" << tb << " variant " << variant);
          CHECK(narrow == wide);
        }
}

TEST_CASE("the 16-lane exp, softmax rows and GELU give the 8-lane ones' bits", "[nn][kernels][determinism]") {
  if (!avx2::wide_available()) {
    WARN("this CPU (or build) has no AVX-512F: the 16-lane kernels are not tested here");
    return;
  }
  Rng rng(34);
  for (int n : {1, 8, 15, 16, 17, 31, 283, 1000}) {
    auto x = random_vec<float>(rng, size_t(n));
    for (float& v : x) v *= 9;
    if (n > 2) x[1] = NAN, x[2] = -200;  // NaN stays NaN, underflow to 0
    const auto g = random_vec<float>(rng, size_t(n));
    auto run = [&](bool wide) {
      avx2::set_wide_enabled(wide);
      std::vector<float> e(x.size()), s = x, y(x.size()), gx(x.size(), 0.25f);
      avx2::exp(x.data(), e.data(), n);
      if (n > 2) s[1] = 0;  // a row without NaN: its sum is finite
      avx2::softmax_row(s.data(), n);
      avx2::gelu(x.data(), y.data(), n);
      avx2::gelu_backward(x.data(), g.data(), gx.data(), n, true);
      std::vector<float> all;
      for (const auto* v : {&e, &s, &y, &gx}) all.insert(all.end(), v->begin(), v->end());
      return all;
    };
    const auto narrow = run(false), wide = run(true);
    INFO("n=" << n);
    REQUIRE(narrow.size() == wide.size());
    CHECK(std::memcmp(narrow.data(), wide.data(), sizeof(float) * narrow.size()) == 0);  // NaN bits too
  }
}

TEST_CASE("exp_array is within 2 ulp of std::exp, with the right limits", "[nn][kernels]") {
  each_float_path([] {
    std::vector<float> x;
    for (double v = -103.9; v <= 88.7; v += 0.0137) x.push_back(float(v));
    for (float v : {0.0f, -0.0f, 1e-30f, -1e-30f, 0.5f, -0.5f, 0.34657f, -0.34657f, 88.72f, -87.0f}) x.push_back(v);
    std::vector<float> y(x.size()), r(x.size());
    exp_array(x.data(), y.data(), int64_t(x.size()));
    exp_reference(x.data(), r.data(), int64_t(x.size()));
    double worst = 0;
    for (size_t i = 0; i < x.size(); ++i) {
      if (r[i] < 1.2e-38f) {  // denormal results: absolute error below the smallest normal's ulp
        CHECK(std::fabs(y[i] - r[i]) <= 2e-45f * 4);
        continue;
      }
      const double ulp = std::nextafter(r[i], INFINITY) - r[i];
      worst = std::fmax(worst, std::fabs(double(y[i]) - double(r[i])) / ulp);
    }
    INFO("worst error " << worst << " ulp");
    CHECK(worst <= 2.0);
    const float special[] = {NAN, INFINITY, -INFINITY, 89.0f, -104.5f, -1000.0f, 1000.0f};
    float out[7];
    exp_array(special, out, 7);
    CHECK(std::isnan(out[0]));
    CHECK(out[1] == INFINITY);
    CHECK(out[2] == 0.0f);
    CHECK(out[3] == INFINITY);
    CHECK(out[4] == 0.0f);
    CHECK(out[5] == 0.0f);
    CHECK(out[6] == INFINITY);
  });
}

TEST_CASE("softmax backward rows match their reference and the AVX2 rows the portable ones", "[nn][kernels]") {
  const int sizes[] = {1, 7, 8, 9, 301};
  std::vector<float> portable[5];
  for (const bool simd : {false, true}) {
    avx2::set_enabled(simd);
    Rng rng(14);  // the same inputs on both paths
    for (int k = 0; k < 5; ++k) {
      const int n = sizes[k];
      auto P = random_vec<float>(rng, size_t(3) * n);
      softmax_rows_reference(P.data(), 3, n);
      auto D = random_vec<float>(rng, P.size());
      auto R = D;
      softmax_backward_rows(P.data(), D.data(), 3, n);
      softmax_backward_rows_reference(P.data(), R.data(), 3, n);
      INFO("n=" << n << (simd ? " AVX2" : " portable"));
      CHECK(max_rel_diff(D, R) < 1e-6);
      if (!simd) portable[k] = D;
      if (simd && avx2::available()) CHECK(max_rel_diff(D, portable[k]) < 1e-6);
    }
  }
  avx2::set_enabled(true);
  std::vector<double> P = {0.25, 0.75}, D = {1.0, 3.0};  // dot 2.5: d = (0.25 * -1.5, 0.75 * 0.5)
  softmax_backward_rows(P.data(), D.data(), 1, 2);
  CHECK(D[0] == -0.375);
  CHECK(D[1] == 0.375);
}

TEST_CASE("softmax rows match their reference", "[nn][kernels]") {
  each_float_path([] {
    Rng rng(4);
    for (int n : {1, 7, 8, 9, 301}) {
      auto S = random_vec<float>(rng, size_t(3) * n);
      for (float& v : S) v *= 8;
      auto R = S;
      softmax_rows(S.data(), 3, n);
      softmax_rows_reference(R.data(), 3, n);
      INFO("n=" << n);
      CHECK(max_rel_diff(S, R) < 1e-6);
    }
  });
}

TEST_CASE("the GELU op's fast path matches its portable loop", "[nn][kernels]") {
  Rng rng(8);
  auto x = random_vec<float>(rng, 5000);
  for (float& v : x) v *= 4;
  x[0] = 40;
  x[1] = -40;
  auto run = [&](bool reference) {
    Tape<float> tp;
    tp.reference_kernels = reference;
    const Tensor<float> t = tp.constant(Shape{int(x.size())}, x.data());
    const Tensor<float> y = gelu(tp, t);
    return std::vector<float>(y.data, y.data + y.numel());
  };
  avx2::set_enabled(true);
  const auto fast = run(false), slow = run(true);
  CHECK(max_rel_diff(fast, slow) < 1e-6);
  CHECK(fast[0] == 40.0f);
  CHECK(fast[1] == 0.0f);
}

TEST_CASE("the GELU op's fast backward matches its portable loop", "[nn][kernels]") {
  Rng rng(18);
  auto x = random_vec<float>(rng, 5003);  // not a multiple of 8: the tail too
  for (float& v : x) v *= 4;
  x[0] = 40;
  x[1] = -40;
  const auto seed = random_vec<float>(rng, x.size());
  auto run = [&](bool reference) {
    Tape<float> tp;
    tp.reference_kernels = reference;
    const Tensor<float> t = tp.leaf(Shape{int(x.size())});
    std::copy(x.begin(), x.end(), t.data);
    std::fill(t.grad, t.grad + t.numel(), 0.5f);  // backward adds into what is there
    tp.backward(gelu(tp, t), seed.data());
    return std::vector<float>(t.grad, t.grad + t.numel());
  };
  avx2::set_enabled(true);
  const auto fast = run(false), slow = run(true);
  CHECK(max_rel_diff(fast, slow) < 1e-6);
  CHECK(fast[0] == 0.5f + seed[0]);
  CHECK(fast[1] == 0.5f);
}
