// make bench (pointdit) — one denoising step of PointDiT (tape-free, batch 1 and 32) and a
// training forward+backward, for the shipped configuration and the neighbours on the
// accuracy/speed curve. FLOPs are counted by the tape (matmul/linear/attention and the
// element-wise ops); backward is counted as twice the forward.
#include <cstdio>
#include <cstdlib>
#include <iostream>
#include <vector>

#include "bench.h"
#include "bench_inputs.h"
#include "nn/io/io.h"
#include "nn/ops.h"
#include "nn/parallel.h"
#include "nn/rng.h"
#include "phd/model/pointdit.h"

namespace {

double tape_flops(const nn::Tape<float>& tp) {
  double f = 0;
  for (const auto& n : tp.nodes()) f += n.flops;
  return f;
}

void bench_config(const phd::PointDiTConfig& c, int train_batch, bool profile) {
  phd::PointDiT net(c);
  nn::Rng rng(7);
  net.init(rng);
  // Random (non-zero) adaLN and output weights so every op does real work.
  for (int64_t i = 0; i < net.params().size(); ++i) net.params().values()[i] = float(0.02 * rng.normal());
  nn::Tape<float> tp;
  char what[96];
  for (int N : {1, 32}) {
    const bench::PointDiTInputs v = bench::make_pointdit_inputs(c, N, rng);
    // FLOPs from one recorded forward (a tape-free forward records nothing).
    tp.reset();
    net.params().zero_grad();
    net.forward(tp, bench::bind(tp, c, N, v));
    const double flops = tape_flops(tp);
    const double s = bench::median_seconds(
        [&] {
          tp.reset();
          nn::NoGrad<float> ng(tp);
          net.forward(tp, bench::bind(tp, c, N, v));
        },
        5);
    std::snprintf(what, sizeof what, "D=%d depth=%d heads=%d: denoising step, batch %d", c.width, c.depth, c.heads, N);
    std::printf("%-56s %10.3f ms %9.2f GFLOP/s %8.1f MFLOP/sample\n", what, s * 1e3, flops / s * 1e-9, flops / N * 1e-6);
  }
  const bench::PointDiTInputs v = bench::make_pointdit_inputs(c, train_batch, rng);
  double flops = 0;
  auto step = [&] {
    tp.reset();
    net.params().zero_grad();
    const nn::Tensor<float> out = net.forward(tp, bench::bind(tp, c, train_batch, v));
    const nn::Tensor<float> loss = nn::mean_all(tp, nn::square(tp, out));
    flops = tape_flops(tp);
    tp.backward(loss);
  };
  const double s = bench::median_seconds(step, 3, 1.0);
  std::snprintf(what, sizeof what, "D=%d depth=%d heads=%d: forward+backward, batch %d", c.width, c.depth, c.heads, train_batch);
  std::printf("%-56s %10.3f ms %9.2f GFLOP/s %8.1f samples/s\n", what, s * 1e3, 3 * flops / s * 1e-9, train_batch / s);
  if (profile) {  // one more step, timed per node and per op kind
    nn::TapeProfile prof;
    tp.set_profile(&prof);
    step();
    tp.set_profile(nullptr);
    tp.print(std::cout);
    prof.print(std::cout, 12);
  }
}

}  // namespace

phd::PointDiTConfig bench::shipped_config() {
  static const phd::PointDiTConfig c = phd::PointDiT::load(nn::resource_path("weights/pointdit.safetensors")).config();
  return c;
}

void bench::run_pointdit() {
  std::printf("\npointdit: %d OpenMP thread(s); median over repeated runs\n", nn::max_threads());
  const bool profile = std::getenv("PHD_BENCH_PROFILE") != nullptr;
  struct Size {
    int width, depth, heads;
  };
  for (const Size& z : {Size{64, 4, 2}, Size{64, 6, 2}, Size{96, 4, 3}, Size{128, 4, 4}}) {
    phd::PointDiTConfig c;
    c.width = z.width;
    c.depth = z.depth;
    c.heads = z.heads;
    c.shape_dims = 10;
    bench_config(c, 32, profile && z.width == 128);
  }
}
