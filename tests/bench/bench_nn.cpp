// make bench — speed figures for nn/: GEMM and a transformer block, fast kernels
// against the naive references. Each figure is the median over repeated runs.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <vector>

#include "bench.h"
#include "nn/kernels.h"
#include "nn/ops.h"
#include "nn/parallel.h"
#include "nn/params.h"
#include "tests/test_util.h"

using namespace nn;

namespace {

using bench::median_seconds;

void row(const char* what, const char* impl, double seconds, double flops) {
  std::printf("%-56s %-10s %10.3f ms %9.2f GFLOP/s\n", what, impl, seconds * 1e3, flops / seconds * 1e-9);
}

void bench_gemm(int M, int N, int K, bool with_reference) {
  Rng rng(1);
  std::vector<float> A(size_t(M) * K), B(size_t(K) * N), C(size_t(M) * N);
  testutil::fill_normal(rng, A.data(), int64_t(A.size()), 1);
  testutil::fill_normal(rng, B.data(), int64_t(B.size()), 1);
  const double flops = 2.0 * M * N * K;
  char what[96];
  std::snprintf(what, sizeof what, "matmul %dx%d . %dx%d (float)", M, K, K, N);
  row(what, "fast", median_seconds([&] { gemm<float>(false, false, M, N, K, 1.f, A.data(), K, B.data(), N, 0.f, C.data(), N); }, 10),
      flops);
  if (with_reference)
    row(what, "reference",
        median_seconds([&] { gemm_reference<float>(false, false, M, N, K, 1.f, A.data(), K, B.data(), N, 0.f, C.data(), N); }, 2, 0),
        flops);
}

void bench_block(int B, int N, int D, int H, bool reference) {
  ParamStore<float> ps;
  testutil::Block blk;
  blk.declare(ps, D, H);
  ps.allocate();
  Rng rng(2);
  testutil::Block::init(ps, rng);
  std::vector<float> xs(size_t(B) * N * D);
  testutil::fill_normal(rng, xs.data(), int64_t(xs.size()), 1);
  Tape<float> tp;
  tp.reference_kernels = reference;
  double fwd_flops = 0;
  auto step = [&] {
    tp.reset();
    ps.zero_grad();
    Tensor<float> x = tp.constant(Shape{B, N, D}, xs.data());
    Tensor<float> loss = mean_all(tp, blk.forward(tp, ps, x));
    tp.backward(loss);
    fwd_flops = 0;
    for (const auto& n : tp.nodes()) fwd_flops += n.flops;
  };
  const double s = median_seconds(step, reference ? 2 : 10, reference ? 0 : 0.5);
  char what[96];
  std::snprintf(what, sizeof what, "transformer block fwd+bwd B=%d N=%d D=%d H=%d", B, N, D, H);
  row(what, reference ? "reference" : "fast", s, 3 * fwd_flops);  // backward ~ 2x forward
  auto fwd = [&] {
    tp.reset();
    NoGrad<float> ng(tp);
    Tensor<float> x = tp.constant(Shape{B, N, D}, xs.data());
    blk.forward(tp, ps, x);
  };
  std::snprintf(what, sizeof what, "transformer block fwd (no tape) B=%d N=%d D=%d", B, N, D);
  row(what, reference ? "reference" : "fast", median_seconds(fwd, reference ? 2 : 10, reference ? 0 : 0.5), fwd_flops);
}

}  // namespace

void bench::run_nn() {
  std::printf("\nnn: %d OpenMP thread(s); median over repeated runs\n", max_threads());
  std::printf("%-56s %-10s %13s %17s\n", "what", "kernels", "time", "rate");
  bench_gemm(300, 1024, 256, true);
  bench_gemm(1024, 1024, 1024, false);  // a large GEMM: this machine's practical limit
  bench_block(1, 300, 256, 8, false);
  bench_block(1, 300, 256, 8, true);
}
