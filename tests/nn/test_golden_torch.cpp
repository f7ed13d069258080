// Golden values from PyTorch (tools/scripts/make_golden_nn.py, committed output): a composite
// LayerNorm -> linear -> GELU -> attention -> MSE, its outputs and every gradient; and
// the first steps of Adam, AdamW and AMSGrad.
#include <catch2/catch.hpp>

#include <cmath>
#include <cstring>

#include "nn/io/safetensors.h"
#include "nn/ops.h"
#include "nn/params.h"
#include "optim/adam.h"
#include "tests/test_util.h"

using namespace nn;

namespace {

const SafeTensors& golden() {
  static const SafeTensors st = SafeTensors::load(testutil::data_path("golden_nn.safetensors"));
  return st;
}

template <typename T>
double max_rel_err(const T* got, const std::vector<double>& want) {
  double scale = 0;
  for (double w : want) scale = std::fmax(scale, std::fabs(w));
  double m = 0;
  for (size_t i = 0; i < want.size(); ++i) m = std::fmax(m, std::fabs(double(got[i]) - want[i]) / scale);
  return m;
}

template <typename T>
void composite(double tol) {
  const SafeTensors& g = golden();
  Tape<T> tp;
  auto load = [&](const char* name, bool grad) {
    const SafeTensors::Entry& e = g.at(std::string("composite/") + name);
    Shape s;
    for (int64_t d : e.shape) s.d[s.ndim++] = int(d);
    Tensor<T> t = tp.leaf(s, grad);
    const std::vector<double> v = g.read_f64(e.name);
    for (size_t i = 0; i < v.size(); ++i) t.data[i] = T(v[i]);
    return t;
  };
  Tensor<T> x = load("x", true), W = load("W", true), b = load("b", true), target = load("target", false);
  Tensor<T> h = gelu(tp, linear(tp, layer_norm(tp, x, 1e-6), W, &b));
  Tensor<T> y = attention(tp, h, 4);
  Tensor<T> loss = mse_loss(tp, y, target);
  tp.backward(loss);
  CHECK(max_rel_err(y.data, g.read_f64("composite/y")) < tol);
  CHECK(max_rel_err(loss.data, g.read_f64("composite/loss")) < tol);
  CHECK(max_rel_err(x.grad, g.read_f64("composite/dx")) < tol);
  CHECK(max_rel_err(W.grad, g.read_f64("composite/dW")) < tol);
  CHECK(max_rel_err(b.grad, g.read_f64("composite/db")) < tol);
}

void optimizer(const char* name, optim::AdamConfig cfg) {
  const SafeTensors& g = golden();
  const std::vector<double> p0 = g.read_f64("adam/p0"), grads = g.read_f64("adam/g"), want = g.read_f64(std::string("adam/") + name);
  ParamStore<float> ps;
  ps.add("p", Shape{5});
  ps.allocate();
  for (int i = 0; i < 5; ++i) ps.values()[i] = float(p0[size_t(i)]);
  optim::Adam<float> opt(ps, cfg);
  for (int s = 0; s < 3; ++s) {
    for (int i = 0; i < 5; ++i) ps.grads()[i] = float(grads[size_t(s * 5 + i)]);
    opt.step();
    for (int i = 0; i < 5; ++i) {
      INFO(name << " step " << s + 1 << " element " << i);
      CHECK(ps.values()[i] == Approx(want[size_t(s * 5 + i)]).epsilon(1e-5).margin(1e-6));
    }
  }
}

}  // namespace

TEST_CASE("composite forward and gradients match PyTorch", "[nn][golden]") {
  SECTION("float") { composite<float>(1e-4); }
  SECTION("double") { composite<double>(1e-10); }
}

TEST_CASE("Adam, AdamW and AMSGrad match PyTorch's first steps", "[optim][golden]") {
  optim::AdamConfig adam;
  adam.lr = 0.01;
  adam.weight_decay = 0.1;
  optimizer("adam", adam);
  optim::AdamConfig adamw = adam;
  adamw.decoupled = true;
  optimizer("adamw", adamw);
  optim::AdamConfig ams;
  ams.lr = 0.01;
  ams.amsgrad = true;
  optimizer("amsgrad", ams);
}
