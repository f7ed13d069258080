// PointDiT against an independent PyTorch implementation (tools/scripts/make_golden_pointdit.py,
// committed output tests/data/golden_pointdit.safetensors): a small model with every
// weight random (adaLN and output layers included), loaded straight from the golden
// file by PointDiT::load; its output and the gradients of sum(out * R) with respect to
// the inputs and to every parameter; and one DiT block alone with its gradients.
#include <catch2/catch.hpp>

#include <cmath>
#include <string>
#include <vector>

#include "nn/io/safetensors.h"
#include "phd/model/pointdit.h"
#include "tests/test_util.h"

using namespace phd;
using nn::SafeTensors;
using nn::Shape;
using nn::Tensor;

namespace {

const std::string& golden_path() {
  static const std::string p = testutil::data_path("golden_pointdit.safetensors");
  return p;
}
const SafeTensors& golden() {
  static const SafeTensors st = SafeTensors::load(golden_path());
  return st;
}

Shape shape_of(const std::string& name) {
  const SafeTensors::Entry& e = golden().at(name);
  Shape s;
  for (int64_t d : e.shape) s.d[s.ndim++] = int(d);
  return s;
}

// max |got - want| / max |want| over the tensor `name` of the golden file.
template <typename T>
double max_rel_err(const std::string& name, const T* got, int64_t n) {
  const std::vector<double> want = golden().read_f64(name);
  REQUIRE(int64_t(want.size()) == n);
  double scale = 0, err = 0;
  for (double w : want) scale = std::fmax(scale, std::fabs(w));
  REQUIRE(scale > 0);
  for (size_t i = 0; i < want.size(); ++i) err = std::fmax(err, std::fabs(double(got[i]) - want[i]));
  return err / scale;
}

template <typename T>
void check(const std::string& name, const T* got, int64_t n, double tol) {
  const double err = max_rel_err(name, got, n);
  INFO(name << ": max relative error " << err);
  CHECK(err <= tol);
}

template <typename T>
Tensor<T> load_leaf(nn::Tape<T>& tp, const std::string& name, bool grad) {
  Tensor<T> t = tp.leaf(shape_of(name), grad);
  const std::vector<double> v = golden().read_f64(name);
  for (size_t i = 0; i < v.size(); ++i) t.data[i] = T(v[i]);
  return t;
}

template <typename T>
std::vector<T> load_values(const std::string& name) {
  const std::vector<double> v = golden().read_f64(name);
  return std::vector<T>(v.begin(), v.end());
}

template <typename T>
PointDiTModel<T> load_model(std::vector<std::pair<std::string, std::string>>* meta = nullptr) {
  PointDiTModel<T> m = PointDiTModel<T>::load(golden_path(), meta);
  // A small model, but not the default sizes: the config really came from the file.
  REQUIRE(m.config().points == int(shape_of("input/x").d[1]));
  REQUIRE(m.config().keypoints == int(shape_of("input/kp").d[1]));
  REQUIRE(m.config().points != PointDiTConfig().points);
  return m;
}

template <typename T>
void network(double tol, bool reference_kernels) {
  PointDiTModel<T> m = load_model<T>();
  nn::Tape<T> tp;
  tp.reference_kernels = reference_kernels;
  PointDiTModelInput<T> in;
  in.x = load_leaf<T>(tp, "input/x", true);
  in.sigma = load_leaf<T>(tp, "input/sigma", false);  // enters through fixed features: no gradient
  in.beta = load_leaf<T>(tp, "input/beta", true);
  in.kp = load_leaf<T>(tp, "input/kp", true);
  in.crop = load_leaf<T>(tp, "input/crop", true);
  const Tensor<T> out = m.forward(tp, in);
  REQUIRE(out.shape == shape_of("output"));
  const std::vector<T> R = load_values<T>("R");
  REQUIRE(int64_t(R.size()) == out.numel());
  tp.backward(out, R.data());

  check("output", out.data, out.numel(), tol);
  check("grad/x", in.x.grad, in.x.numel(), tol);
  check("grad/beta", in.beta.grad, in.beta.numel(), tol);
  check("grad/kp", in.kp.grad, in.kp.numel(), tol);
  check("grad/crop", in.crop.grad, in.crop.numel(), tol);
  const nn::ParamStore<T>& ps = m.params();
  int checked = 0;
  for (int i = 0; i < ps.count(); ++i) {
    const auto& e = ps.entry(i);
    check("grad/" + e.name, ps.grads() + e.offset, e.shape.numel(), tol);
    ++checked;
  }
  CHECK(checked == 15 + 10 * m.config().depth + 4);
}

template <typename T>
void one_block(double tol, bool reference_kernels) {
  std::vector<std::pair<std::string, std::string>> meta;
  PointDiTModel<T> m = load_model<T>(&meta);
  int b = -1;
  for (const auto& kv : meta)
    if (kv.first == "block_index") b = std::stoi(kv.second);
  REQUIRE(b >= 0);
  REQUIRE(b < m.config().depth);
  nn::Tape<T> tp;
  tp.reference_kernels = reference_kernels;
  const Tensor<T> x = load_leaf<T>(tp, "block/x", true), c = load_leaf<T>(tp, "block/silu_c", true);
  const Tensor<T> out = m.block(tp, b, x, c);
  REQUIRE(out.shape == shape_of("block/out"));
  const std::vector<T> R = load_values<T>("block/R");
  tp.backward(out, R.data());

  check("block/out", out.data, out.numel(), tol);
  check("block/grad/x", x.grad, x.numel(), tol);
  check("block/grad/silu_c", c.grad, c.numel(), tol);
  const nn::ParamStore<T>& ps = m.params();
  const std::string prefix = "blocks." + std::to_string(b) + ".";
  for (int i = 0; i < ps.count(); ++i) {
    const auto& e = ps.entry(i);
    const T* g = ps.grads() + e.offset;
    if (e.name.compare(0, prefix.size(), prefix) == 0) {
      check("block/grad/" + e.name, g, e.shape.numel(), tol);
    } else {  // the block touches its own parameters only
      double m_abs = 0;
      for (int64_t j = 0; j < e.shape.numel(); ++j) m_abs = std::fmax(m_abs, std::fabs(double(g[j])));
      INFO(e.name << " got a gradient from block " << b);
      CHECK(m_abs == 0);
    }
  }
}

}  // namespace

TEST_CASE("PointDiT output and gradients match PyTorch", "[golden][pointdit]") {
  SECTION("double") { network<double>(1e-10, false); }
  SECTION("double, reference kernels") { network<double>(1e-10, true); }
  SECTION("float") { network<float>(1e-4, false); }
}

TEST_CASE("one PointDiT block and its gradients match PyTorch", "[golden][pointdit]") {
  SECTION("double") { one_block<double>(1e-10, false); }
  SECTION("double, reference kernels") { one_block<double>(1e-10, true); }
  SECTION("float") { one_block<float>(1e-4, false); }
}
