// make bench (pointdit) — one denoising step of PointDiT (tape-free, batch 1 and 32) and a
// training forward+backward, for the shipped configuration and the neighbours on the
// accuracy/speed curve. FLOPs are counted by the tape (matmul/linear/attention and the
// element-wise ops); backward is counted as twice the forward.
#include <cstdio>
#include <cstdlib>
#include <iostream>
#include <vector>

#include "nn/ops.h"
#include "nn/parallel.h"
#include "nn/rng.h"
#include "phd/pointdit.h"
#include "bench.h"

namespace {

struct Inputs {
  std::vector<float> x, sigma, beta, kp, crop;
};

Inputs make_inputs(const phd::PointDiTConfig& c, int N, nn::Rng& rng) {
  Inputs in;
  auto fill = [&](std::vector<float>& v, size_t n, double lo, double hi) {
    v.resize(n);
    for (float& f : v) f = float(lo + (hi - lo) * rng.uniform());
  };
  fill(in.x, size_t(N) * c.points * 3, -2, 2);
  fill(in.sigma, size_t(N), 0, 1);
  fill(in.beta, size_t(N) * c.shape_dims, -1, 1);
  fill(in.kp, size_t(N) * c.keypoints * 3, -1, 1);
  fill(in.crop, size_t(N) * 3, -0.5, 0.5);
  return in;
}

phd::PointDiTInput bind(nn::Tape<float>& tp, const phd::PointDiTConfig& c, int N, const Inputs& v) {
  phd::PointDiTInput in;
  in.x = tp.constant(nn::Shape{N, c.points, 3}, v.x.data());
  in.sigma = tp.constant(nn::Shape{N, 1}, v.sigma.data());
  in.beta = tp.constant(nn::Shape{N, c.shape_dims}, v.beta.data());
  in.kp = tp.constant(nn::Shape{N, c.keypoints, 3}, v.kp.data());
  in.crop = tp.constant(nn::Shape{N, 3}, v.crop.data());
  return in;
}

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
    const Inputs v = make_inputs(c, N, rng);
    // FLOPs from one recorded forward (a tape-free forward records nothing).
    tp.reset();
    net.params().zero_grad();
    net.forward(tp, bind(tp, c, N, v));
    const double flops = tape_flops(tp);
    const double s = bench::median_seconds([&] {
      tp.reset();
      nn::NoGrad<float> ng(tp);
      net.forward(tp, bind(tp, c, N, v));
    }, 5);
    std::snprintf(what, sizeof what, "D=%d depth=%d heads=%d: denoising step, batch %d", c.width, c.depth, c.heads, N);
    std::printf("%-56s %10.3f ms %9.2f GFLOP/s %8.1f MFLOP/sample\n", what, s * 1e3, flops / s * 1e-9, flops / N * 1e-6);
  }
  const Inputs v = make_inputs(c, train_batch, rng);
  double flops = 0;
  auto step = [&] {
    tp.reset();
    net.params().zero_grad();
    const nn::Tensor<float> out = net.forward(tp, bind(tp, c, train_batch, v));
    const nn::Tensor<float> loss = nn::mean_all(tp, nn::square(tp, out));
    flops = tape_flops(tp);
    tp.backward(loss);
  };
  const double s = bench::median_seconds(step, 3, 1.0);
  std::snprintf(what, sizeof what, "D=%d depth=%d heads=%d: forward+backward, batch %d", c.width, c.depth, c.heads, train_batch);
  std::printf("%-56s %10.3f ms %9.2f GFLOP/s %8.1f samples/s\n", what, s * 1e3, 3 * flops / s * 1e-9, train_batch / s);
  if (profile) {
    step();
    tp.print(std::cout);
  }
}

}  // namespace

void bench::run_pointdit() {
  std::printf("\npointdit: %d OpenMP thread(s); median over repeated runs\n", nn::max_threads());
  const bool profile = std::getenv("PHD_BENCH_PROFILE") != nullptr;
  struct Size { int width, depth, heads; };
  for (const Size& z : {Size{64, 4, 2}, Size{96, 4, 3}, Size{128, 4, 4}}) {
    phd::PointDiTConfig c;
    c.width = z.width;
    c.depth = z.depth;
    c.heads = z.heads;
    c.shape_dims = 10;
    bench_config(c, 32, profile && z.width == 128);
  }
}
