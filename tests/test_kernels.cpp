// Fast kernels against their naive references.
#include <catch2/catch.hpp>

#include <cmath>
#include <vector>

#include "nn/kernels.h"
#include "nn/rng.h"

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
  // Sizes straddle the 64 x 256 output tiles; strides wider than the matrices.
  const int sizes[][3] = {{1, 1, 1}, {7, 5, 3}, {67, 300, 45}, {130, 257, 129}, {300, 64, 256}};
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
          CHECK(max_rel_diff(C0, C1) < tol);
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
    attention_backward<T>(qkv.data(), P1.data(), dout.data(), g0.data(), scratch.data(), B, N, D, H);
    attention_backward_reference<T>(qkv.data(), P1.data(), dout.data(), g1.data(), scratch.data(), B, N, D, H);
    CHECK(max_rel_diff(g0, g1) < tol);
  }
}

}  // namespace

TEST_CASE("gemm matches its reference", "[nn][kernels]") {
  check_gemm<double>(1e-12);
  check_gemm<float>(2e-5);
}

TEST_CASE("attention matches its reference", "[nn][kernels]") {
  check_attention<double>(1e-12);
  check_attention<float>(2e-5);
}
