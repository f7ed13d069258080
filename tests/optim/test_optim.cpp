// Optimizers on real problems: a small MLP learns a regression, parameter groups and
// clipping behave, state round-trips, and training is bit-identical across threads.
#include <catch2/catch.hpp>

#include <cmath>
#include <cstring>
#include <sstream>

#include "nn/ops.h"
#include "nn/parallel.h"
#include "nn/params.h"
#include "optim/adam.h"
#include "tests/test_util.h"

using namespace nn;

namespace {

// y = sin(3 x0) + x1^2 - 0.5 x2 over 256 fixed points; MLP 3 -> 64 -> 64 -> 1 (SiLU).
struct Mlp {
  ParamStore<float> ps;
  int w1, b1, w2, b2, w3, b3;
  Mlp() {
    w1 = ps.add("w1", Shape{64, 3});
    b1 = ps.add("b1", Shape{64});
    w2 = ps.add("w2", Shape{64, 64});
    b2 = ps.add("b2", Shape{64});
    w3 = ps.add("w3", Shape{1, 64});
    b3 = ps.add("b3", Shape{1});
    ps.allocate();
    Rng rng(1);
    for (int id : {w1, w2, w3}) {
      Tensor<float> t = ps.get(id);
      const double bound = std::sqrt(6.0 / (t.dim(0) + t.dim(1)));  // Xavier-uniform
      for (int64_t i = 0; i < t.numel(); ++i) t.data[i] = float(rng.uniform(-bound, bound));
    }
  }
  Tensor<float> forward(Tape<float>& tp, const Tensor<float>& x) {
    const Tensor<float> c1 = ps.get(b1), c2 = ps.get(b2), c3 = ps.get(b3);
    Tensor<float> h = silu(tp, linear(tp, x, ps.get(w1), &c1));
    h = silu(tp, linear(tp, h, ps.get(w2), &c2));
    return linear(tp, h, ps.get(w3), &c3);
  }
};

void make_data(Tape<float>& tp, Tensor<float>& x, Tensor<float>& y) {
  Rng rng(2);
  x = tp.empty(Shape{256, 3});
  y = tp.empty(Shape{256, 1});
  for (int i = 0; i < 256; ++i) {
    for (int k = 0; k < 3; ++k) x.data[i * 3 + k] = float(rng.uniform(-1, 1));
    const float* p = x.data + i * 3;
    y.data[i] = std::sin(3 * p[0]) + p[1] * p[1] - 0.5f * p[2];
  }
}

}  // namespace

TEST_CASE("an MLP learns a toy regression with Adam (loss falls 100x)", "[optim]") {
  Mlp mlp;
  optim::AdamConfig cfg;
  cfg.lr = 3e-3;
  optim::Adam<float> opt(mlp.ps, cfg);
  Tape<float> data_tape;
  Tensor<float> x, y;
  make_data(data_tape, x, y);
  Tape<float> tp;
  double first = 0, last = 0;
  for (int step = 0; step < 1500; ++step) {
    tp.reset();
    opt.zero_grad();
    Tensor<float> loss = mse_loss(tp, mlp.forward(tp, x), y);
    tp.backward(loss);
    opt.step();
    if (step == 0) first = loss.item();
    last = loss.item();
  }
  INFO("loss " << first << " -> " << last);
  CHECK(last < first / 100);
}

TEST_CASE("parameter groups use their own learning rates", "[optim]") {
  ParamStore<float> ps;
  const int a = ps.add("a", Shape{2});
  const int b = ps.add("b", Shape{2});
  ps.allocate();
  optim::AdamConfig cfg;
  cfg.lr = 0.1;
  optim::Adam<float> opt(ps, cfg);
  opt.add_group({b}, 0.001);
  for (int i = 0; i < 4; ++i) ps.grads()[i] = 1.0f;
  opt.step();
  // Adam's first step moves each element by lr (times m / sqrt(v) = 1).
  CHECK(ps.get(a).data[0] == Approx(-0.1).epsilon(1e-5));
  CHECK(ps.get(b).data[0] == Approx(-0.001).epsilon(1e-4));
  opt.lr_scale = 0.5;
  opt.step();
  CHECK(ps.get(a).data[0] == Approx(-0.15).epsilon(1e-5));
}

TEST_CASE("the cosine decay runs from 1 down to its final share", "[optim]") {
  CHECK(optim::cosine_decay(0.0, 0.1) == 1.0);
  CHECK(optim::cosine_decay(1.0, 0.1) == Approx(0.1).margin(1e-15));
  CHECK(optim::cosine_decay(0.5, 0.1) == Approx(0.55));
  CHECK(optim::cosine_decay(0.25, 0.0) == Approx(0.5 + 0.5 * std::sqrt(0.5)));
  double last = 2;
  for (int i = 0; i <= 20; ++i) {
    const double t = i / 20.0, s = optim::cosine_decay(t, 0.3);
    CHECK(s < last);  // strictly falling
    CHECK(s >= 0.3 - 1e-15);
    CHECK(optim::cosine_decay(t, 1.0) == 1.0);  // share 1: constant
    last = s;
  }
}

TEST_CASE("gradient clipping bounds the global norm", "[optim]") {
  ParamStore<float> ps;
  ps.add("a", Shape{3});
  ps.add("b", Shape{1});
  ps.allocate();
  const float g[] = {3, 0, 0, 4};
  for (int i = 0; i < 4; ++i) ps.grads()[i] = g[i];
  CHECK(optim::clip_grad_norm(ps, 1.0) == Approx(5.0));
  CHECK(ps.grads()[0] == Approx(0.6).epsilon(1e-5));
  CHECK(ps.grads()[3] == Approx(0.8).epsilon(1e-5));
  CHECK(optim::clip_grad_norm(ps, 10.0) == Approx(1.0).epsilon(1e-5));  // below: unchanged
  CHECK(ps.grads()[3] == Approx(0.8).epsilon(1e-5));
}

TEST_CASE("optimizer state saves and restores, and rejects a mismatch", "[optim]") {
  Mlp mlp;
  optim::AdamConfig cfg;
  cfg.amsgrad = true;
  optim::Adam<float> opt(mlp.ps, cfg);
  Rng rng(9);
  for (int s = 0; s < 3; ++s) {
    testutil::fill_normal(rng, mlp.ps.grads(), mlp.ps.size(), 1.0);
    opt.step();
  }
  std::stringstream buf;
  opt.save(buf);
  Mlp other;
  optim::Adam<float> restored(other.ps, cfg);
  restored.load(buf);
  CHECK(restored.steps() == 3);
  CHECK(restored.m() == opt.m());
  CHECK(restored.vmax() == opt.vmax());
  std::stringstream truncated(buf.str().substr(0, 100));
  CHECK_THROWS_WITH(restored.load(truncated), Catch::Contains("truncated"));
  optim::AdamConfig plain;
  optim::Adam<float> no_ams(other.ps, plain);
  std::stringstream again;
  opt.save(again);
  CHECK_THROWS_WITH(no_ams.load(again), Catch::Contains("other parameters"));
}

namespace {
// Five AdamW steps of a transformer block on random data; the losses, bit for bit.
std::vector<float> block_losses() {
  ParamStore<float> ps;
  testutil::Block blk;
  blk.declare(ps, 64, 4);
  ps.allocate();
  Rng rng(3);
  testutil::Block::init(ps, rng);
  optim::AdamConfig cfg;
  cfg.lr = 1e-3;
  cfg.decoupled = true;
  cfg.weight_decay = 0.01;
  optim::Adam<float> opt(ps, cfg);
  Tape<float> tp;
  std::vector<float> xs(4 * 32 * 64), ys(xs.size());
  testutil::fill_normal(rng, xs.data(), int64_t(xs.size()), 1.0);
  testutil::fill_normal(rng, ys.data(), int64_t(ys.size()), 1.0);
  std::vector<float> losses;
  for (int step = 0; step < 5; ++step) {
    tp.reset();
    opt.zero_grad();
    Tensor<float> x = tp.constant(Shape{4, 32, 64}, xs.data());
    Tensor<float> y = tp.constant(Shape{4, 32, 64}, ys.data());
    Tensor<float> loss = mse_loss(tp, blk.forward(tp, ps, x), y);
    tp.backward(loss);
    optim::clip_grad_norm(ps, 1.0);
    opt.step();
    losses.push_back(loss.item());
  }
  losses.insert(losses.end(), ps.values(), ps.values() + 16);
  return losses;
}
}  // namespace

TEST_CASE("training is bit-identical with 1 and 2 threads", "[optim][determinism]") {
#ifdef _OPENMP
  const int saved = omp_get_max_threads();
  omp_set_num_threads(1);
  const std::vector<float> one = block_losses();
  omp_set_num_threads(2);
  const std::vector<float> two = block_losses();
  omp_set_num_threads(saved);
  REQUIRE(one.size() == two.size());
  for (size_t i = 0; i < one.size(); ++i) {
    INFO("value " << i);
    CHECK(std::memcmp(&one[i], &two[i], sizeof(float)) == 0);
  }
  CHECK(one[4] < one[0]);
#else
  const std::vector<float> a = block_losses(), b = block_losses();
  CHECK(a == b);
  CHECK(a[4] < a[0]);
#endif
}
