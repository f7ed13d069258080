// PointDiT: a new block is the identity and a new model outputs zero; gradients of a
// block and of the whole network with random (non-zero) adaLN weights match finite
// differences in double precision; weights round-trip through safetensors.
#include <catch2/catch.hpp>

#include <cmath>

#include "nn/gradcheck.h"
#include "nn/io/safetensors.h"
#include "phd/model/pointdit.h"
#include "tests/test_util.h"

using namespace phd;
using nn::Shape;
using nn::Tensor;

namespace {
PointDiTConfig tiny() {
  PointDiTConfig c;
  c.width = 8;
  c.depth = 2;
  c.heads = 2;
  c.mlp_ratio = 2;
  c.points = 6;
  c.keypoints = 3;
  c.shape_dims = 4;
  c.freq_dim = 8;
  return c;
}
template <typename T>
void randomize_all(PointDiTModel<T>& m, nn::Rng& rng, double s) {
  for (int64_t i = 0; i < m.params().size(); ++i) m.params().values()[i] = T(rng.normal() * s);
}
template <typename T>
PointDiTModelInput<T> inputs(nn::Tape<T>& tp, const PointDiTConfig& c, int N, nn::Rng& rng, bool grad) {
  auto make = [&](const Shape& s, double lo, double hi) {
    Tensor<T> t = tp.leaf(s, grad);
    for (int64_t i = 0; i < t.numel(); ++i) t.data[i] = T(rng.uniform(lo, hi));
    return t;
  };
  PointDiTModelInput<T> in;
  in.x = make(Shape{N, c.points, 3}, -1, 1);
  in.sigma = make(Shape{N, 1}, 0.1, 0.9);
  in.beta = make(Shape{N, c.shape_dims}, -1, 1);
  in.kp = make(Shape{N, c.keypoints, 3}, -0.5, 0.5);
  in.crop = make(Shape{N, 3}, -0.2, 0.2);
  return in;
}
}  // namespace

TEST_CASE("a new PointDiT block is the identity and a new model outputs zero", "[pointdit]") {
  PointDiTConfig c = tiny();
  PointDiT m(c);
  nn::Rng rng(1);
  m.init(rng);
  nn::Tape<float> tp;
  Tensor<float> x = tp.empty(Shape{2, 9, 8}), sc = tp.empty(Shape{2, 8});
  testutil::fill_normal(rng, x.data, x.numel(), 1.0);
  testutil::fill_normal(rng, sc.data, sc.numel(), 1.0);
  Tensor<float> y = m.block(tp, 0, x, sc);
  for (int64_t i = 0; i < x.numel(); ++i) CHECK(y.data[i] == x.data[i]);
  Tensor<float> out = m.forward(tp, inputs(tp, c, 2, rng, false));
  for (int64_t i = 0; i < out.numel(); ++i) CHECK(out.data[i] == 0.0f);
  CHECK(m.parameter_count() > 1000);
}

TEST_CASE("PointDiT gradients match finite differences with random adaLN weights", "[pointdit][gradcheck]") {
  PointDiTConfig c = tiny();
  PointDiTModel<double> m(c);
  nn::Rng rng(2);
  randomize_all(m, rng, 0.4);  // every weight non-zero, gates included
  using In = std::vector<Tensor<double>>;
  // One block: d/dx and d/dc.
  const std::vector<nn::GradInput> bin = {{Shape{2, 9, 8}, std::vector<double>(144), true}, {Shape{2, 8}, std::vector<double>(16), true}};
  std::vector<nn::GradInput> b2 = bin;
  for (auto& g : b2)
    for (double& v : g.values) v = rng.normal();
  const nn::GradCheckResult rb =
      nn::grad_check([&](nn::Tape<double>& t, const In& x) { return m.block(t, 1, x[0], x[1]); }, b2, 1e-6, 1e-6);
  INFO("block: " << rb.message());
  CHECK(rb.ok);
  // The whole network: d/dx, d/dbeta, d/dkp, d/dcrop (sigma enters through fixed features).
  std::vector<nn::GradInput> in = {{Shape{2, c.points, 3}, {}, true},
                                   {Shape{2, 1}, {}, false},
                                   {Shape{2, c.shape_dims}, {}, true},
                                   {Shape{2, c.keypoints, 3}, {}, true},
                                   {Shape{2, 3}, {}, true}};
  for (auto& g : in) {
    g.values.resize(size_t(g.shape.numel()));
    for (double& v : g.values) v = rng.uniform(0.1, 0.9);
  }
  const nn::GradCheckResult rf = nn::grad_check(
      [&](nn::Tape<double>& t, const In& x) {
        return m.forward(t, PointDiTModelInput<double>{x[0], x[1], x[2], x[3], x[4]});
      },
      in, 1e-6, 1e-6);
  INFO("network: " << rf.message());
  CHECK(rf.ok);
}

TEST_CASE("PointDiT weights round-trip through safetensors with their config", "[pointdit][io]") {
  PointDiTConfig c = tiny();
  PointDiT m(c);
  nn::Rng rng(3);
  randomize_all(m, rng, 0.3);
  m.save("build/test_pointdit.safetensors", {{"steps", "123"}});
  std::vector<std::pair<std::string, std::string>> meta;
  const PointDiT r = PointDiT::load("build/test_pointdit.safetensors", &meta);
  CHECK(r.config().to_json() == c.to_json());
  bool found = false;
  for (const auto& kv : meta) found = found || (kv.first == "steps" && kv.second == "123");
  CHECK(found);
  nn::Tape<float> t1, t2;
  nn::Rng r1(9), r2(9);
  Tensor<float> a = m.forward(t1, inputs(t1, c, 2, r1, false));
  Tensor<float> b = r.forward(t2, inputs(t2, c, 2, r2, false));
  for (int64_t i = 0; i < a.numel(); ++i) CHECK(a.data[i] == b.data[i]);
  // A mismatched file is refused with a message naming it.
  PointDiTConfig other = c;
  other.width = 12;
  other.heads = 3;
  PointDiT big(other);
  big.save("build/test_pointdit_big.safetensors");
  nn::SafeTensors st = nn::SafeTensors::load("build/test_pointdit_big.safetensors");
  st.metadata["config"] = c.to_json();
  st.save("build/test_pointdit_bad.safetensors");
  CHECK_THROWS_WITH(PointDiT::load("build/test_pointdit_bad.safetensors"),
                    Catch::Contains("test_pointdit_bad.safetensors") && Catch::Contains("has shape"));
}

TEST_CASE("a PointDiT grown from fewer blocks computes the smaller network's output exactly", "[pointdit]") {
  const PointDiTConfig c = tiny();
  PointDiT small(c);
  nn::Rng rng(4);
  randomize_all(small, rng, 0.4);  // trained-like: every weight non-zero
  PointDiTConfig deeper = c;
  deeper.depth = c.depth + 2;
  PointDiT big(deeper);
  big.init(rng);
  big.grow_from(small);
  nn::Tape<float> tp;
  const PointDiTInput in = inputs(tp, c, 2, rng, false);
  const Tensor<float> a = small.forward(tp, in), b = big.forward(tp, in);
  REQUIRE(a.numel() == b.numel());
  int nonzero = 0;
  for (int64_t i = 0; i < a.numel(); ++i) {
    CHECK(a.data[i] == b.data[i]);
    nonzero += a.data[i] != 0.0f;
  }
  CHECK(nonzero > 0);
  CHECK(big.parameter_count() > small.parameter_count());
  // not the other way round, nor across another dimension
  CHECK_THROWS_AS(small.grow_from(big), std::invalid_argument);
  PointDiTConfig wider = c;
  wider.width = 2 * c.width;
  PointDiT w(wider);
  CHECK_THROWS_AS(w.grow_from(small), std::invalid_argument);
}
