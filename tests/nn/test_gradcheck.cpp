// One row per op: its gradient checked by central differences in double precision.
// A test asserts that the rows together exercise every registered op (nn::registered_ops),
// so adding an op without adding its row fails the suite.
#include <catch2/catch.hpp>

#include <set>
#include <string>

#include "nn/gradcheck.h"
#include "nn/ops.h"
#include "nn/rng.h"

using namespace nn;
using T = double;
using In = std::vector<Tensor<T>>;

namespace {

enum class Domain { Any, Positive, AwayFromZero };

struct Row {
  const char* name;
  std::vector<Shape> shapes;
  Domain domain;
  GradFn f;
};

std::vector<double> draw(const Shape& s, Domain d, Rng& rng) {
  std::vector<double> v(size_t(s.numel()));
  for (double& x : v) {
    switch (d) {
      case Domain::Any: x = rng.normal(); break;
      case Domain::Positive: x = rng.uniform(0.3, 2.0); break;
      case Domain::AwayFromZero: x = (rng.uniform() < 0.5 ? -1 : 1) * rng.uniform(0.2, 1.5); break;
    }
  }
  return v;
}

const int kIdx[] = {2, 0, 3, 2, 1};       // gather_rows: repeated rows on purpose
const int kParents[] = {-1, 0, 1, 0, 3};  // a small tree: two chains off the root

// [4 points, 5 joints], rows sum to 1, some zeros (as real blend weights).
Tensor<T> skin_weights(Tape<T>& t) {
  static const double w[20] = {1, 0, 0, 0, 0, 0.5, 0.5, 0, 0, 0, 0.2, 0.3, 0, 0.4, 0.1, 0, 0, 0.7, 0.3, 0};
  return t.constant(Shape{4, 5}, w);
}

std::vector<Row> rows() {
  return {
      {"matmul", {{3, 4}, {4, 5}}, Domain::Any, [](Tape<T>& t, const In& x) { return matmul(t, x[0], x[1]); }},
      {"matmul ta", {{4, 3}, {4, 5}}, Domain::Any, [](Tape<T>& t, const In& x) { return matmul(t, x[0], x[1], true, false); }},
      {"matmul tb", {{3, 4}, {5, 4}}, Domain::Any, [](Tape<T>& t, const In& x) { return matmul(t, x[0], x[1], false, true); }},
      {"matmul ta tb", {{4, 3}, {5, 4}}, Domain::Any, [](Tape<T>& t, const In& x) { return matmul(t, x[0], x[1], true, true); }},
      {"matmul batched", {{2, 3, 4}, {2, 4, 5}}, Domain::Any, [](Tape<T>& t, const In& x) { return matmul(t, x[0], x[1]); }},
      {"matmul shared b", {{2, 3, 4}, {5, 4}}, Domain::Any, [](Tape<T>& t, const In& x) { return matmul(t, x[0], x[1], false, true); }},
      {"linear", {{2, 3, 4}, {5, 4}, {5}}, Domain::Any, [](Tape<T>& t, const In& x) { return linear(t, x[0], x[1], &x[2]); }},
      {"linear no bias", {{3, 4}, {5, 4}}, Domain::Any, [](Tape<T>& t, const In& x) { return linear(t, x[0], x[1], nullptr); }},
      {"add", {{2, 3, 4}, {2, 3, 4}}, Domain::Any, [](Tape<T>& t, const In& x) { return add(t, x[0], x[1]); }},
      {"add suffix", {{2, 3, 4}, {4}}, Domain::Any, [](Tape<T>& t, const In& x) { return add(t, x[0], x[1]); }},
      {"sub both broadcast", {{3, 1}, {1, 4}}, Domain::Any, [](Tape<T>& t, const In& x) { return sub(t, x[0], x[1]); }},
      {"mul middle", {{2, 3, 4}, {2, 1, 4}}, Domain::Any, [](Tape<T>& t, const In& x) { return mul(t, x[0], x[1]); }},
      {"mul 4d", {{2, 2, 3, 2}, {2, 1, 3, 1}}, Domain::Any, [](Tape<T>& t, const In& x) { return mul(t, x[0], x[1]); }},
      {"div", {{2, 3, 4}, {3, 1}}, Domain::AwayFromZero, [](Tape<T>& t, const In& x) { return div(t, x[0], x[1]); }},
      {"scale", {{3, 4}}, Domain::Any, [](Tape<T>& t, const In& x) { return scale(t, x[0], -1.7, 0.3); }},
      {"exp", {{3, 4}}, Domain::Any, [](Tape<T>& t, const In& x) { return exp(t, x[0]); }},
      {"log", {{3, 4}}, Domain::Positive, [](Tape<T>& t, const In& x) { return log(t, x[0]); }},
      {"sqrt", {{3, 4}}, Domain::Positive, [](Tape<T>& t, const In& x) { return sqrt(t, x[0]); }},
      {"abs", {{3, 4}}, Domain::AwayFromZero, [](Tape<T>& t, const In& x) { return abs(t, x[0]); }},
      {"square", {{3, 4}}, Domain::Any, [](Tape<T>& t, const In& x) { return square(t, x[0]); }},
      {"tanh", {{3, 4}}, Domain::Any, [](Tape<T>& t, const In& x) { return tanh(t, x[0]); }},
      {"sigmoid", {{3, 4}}, Domain::Any, [](Tape<T>& t, const In& x) { return sigmoid(t, x[0]); }},
      {"silu", {{3, 4}}, Domain::Any, [](Tape<T>& t, const In& x) { return silu(t, x[0]); }},
      {"gelu", {{3, 4}}, Domain::Any, [](Tape<T>& t, const In& x) { return gelu(t, x[0]); }},
      {"sum axis 1", {{2, 3, 4}}, Domain::Any, [](Tape<T>& t, const In& x) { return sum(t, x[0], 1); }},
      {"sum last", {{2, 3, 4}}, Domain::Any, [](Tape<T>& t, const In& x) { return sum(t, x[0], -1); }},
      {"mean axis 0", {{2, 3, 4}}, Domain::Any, [](Tape<T>& t, const In& x) { return mean(t, x[0], 0); }},
      {"sum_all", {{2, 3}}, Domain::Any, [](Tape<T>& t, const In& x) { return sum_all(t, x[0]); }},
      {"mean_all", {{2, 3}}, Domain::Any, [](Tape<T>& t, const In& x) { return mean_all(t, x[0]); }},
      {"softmax", {{3, 5}}, Domain::Any, [](Tape<T>& t, const In& x) { return softmax(t, x[0]); }},
      {"layer_norm", {{3, 6}}, Domain::Any, [](Tape<T>& t, const In& x) { return layer_norm(t, x[0], 1e-5); }},
      {"modulate_ln",
       {{2, 3, 5}, {2, 5}, {2, 5}},
       Domain::Any,
       [](Tape<T>& t, const In& x) { return modulate_ln(t, x[0], x[1], x[2], 1e-5); }},
      {"gated_add", {{2, 3, 5}, {2, 5}, {2, 3, 5}}, Domain::Any, [](Tape<T>& t, const In& x) { return gated_add(t, x[0], x[1], x[2]); }},
      {"reshape",
       {{2, 6}},
       Domain::Any,
       [](Tape<T>& t, const In& x) {
         return square(t, reshape(t, x[0], Shape{3, 4}));
       }},
      {"permute",
       {{2, 3, 4}},
       Domain::Any,
       [](Tape<T>& t, const In& x) {
         return permute(t, x[0], {2, 0, 1});
       }},
      {"transpose 4d", {{2, 3, 2, 2}}, Domain::Any, [](Tape<T>& t, const In& x) { return transpose(t, x[0], 1, 3); }},
      {"slice", {{2, 5, 3}}, Domain::Any, [](Tape<T>& t, const In& x) { return slice(t, x[0], 1, 1, 4); }},
      {"concat",
       {{2, 2, 3}, {2, 4, 3}, {2, 1, 3}},
       Domain::Any,
       [](Tape<T>& t, const In& x) {
         return concat(t, {x[0], x[1], x[2]}, 1);
       }},
      {"gather_rows", {{4, 3}}, Domain::Any, [](Tape<T>& t, const In& x) { return gather_rows(t, x[0], kIdx, 5); }},
      {"attention", {{2, 5, 24}}, Domain::Any, [](Tape<T>& t, const In& x) { return attention(t, x[0], 2); }},
      {"mse_loss", {{3, 4}, {3, 4}}, Domain::Any, [](Tape<T>& t, const In& x) { return mse_loss(t, x[0], x[1]); }},
      {"l1_loss",
       {{3, 4}, {3, 4}},
       Domain::Any,
       // a - b is kept away from the kink at 0 by shifting b
       [](Tape<T>& t, const In& x) { return l1_loss(t, x[0], scale(t, abs(t, x[1]), 1.0, 3.0)); }},
      {"l1_loss swapped",
       {{3, 4}, {3, 4}},
       Domain::Positive,
       [](Tape<T>& t, const In& x) { return l1_loss(t, scale(t, x[0], 1.0, 5.0), x[1]); }},
      {"rodrigues", {{4, 3}}, Domain::Any, [](Tape<T>& t, const In& x) { return rodrigues(t, x[0]); }},
      {"rodrigues near zero", {{2, 2, 3}}, Domain::Any, [](Tape<T>& t, const In& x) { return rodrigues(t, scale(t, x[0], 1e-3)); }},
      {"rodrigues at pi",
       {{2, 3}},
       Domain::Any,
       [](Tape<T>& t, const In& x) {  // |w| about 3 (angles near pi)
         return rodrigues(t, scale(t, x[0], 0.3, 1.5));
       }},
      {"kinematic_chain",
       {{2, 5, 3, 3}, {2, 5, 3}},
       Domain::Any,
       [](Tape<T>& t, const In& x) { return kinematic_chain(t, x[0], x[1], kParents); }},
      {"kinematic_chain of rotations",
       {{1, 5, 3}, {1, 5, 3}},
       Domain::Any,
       [](Tape<T>& t, const In& x) { return kinematic_chain(t, rodrigues(t, x[0]), x[1], kParents); }},
      {"skin",
       {{2, 5, 3, 4}, {2, 5, 3}, {2, 4, 3}},
       Domain::Any,
       [](Tape<T>& t, const In& x) { return skin(t, x[0], x[1], x[2], skin_weights(t)); }},
      {"skin shared points",
       {{3, 5, 3, 4}, {3, 5, 3}, {1, 4, 3}},
       Domain::Any,
       [](Tape<T>& t, const In& x) { return skin(t, x[0], x[1], x[2], skin_weights(t)); }},
  };
}

}  // namespace

TEST_CASE("every op's gradient matches central differences", "[nn][gradcheck]") {
  Rng rng(42);
  for (const Row& row : rows()) {
    std::vector<GradInput> inputs;
    for (const Shape& s : row.shapes) inputs.push_back({s, draw(s, row.domain, rng), true});
    const GradCheckResult r = grad_check(row.f, inputs, 1e-6, 1e-7);
    INFO(row.name << ": " << r.message());
    CHECK(r.ok);
  }
}

TEST_CASE("the rows cover every op", "[nn][gradcheck]") {
  std::set<std::string> seen;
  Rng rng(7);
  for (const Row& row : rows()) {
    std::vector<GradInput> inputs;
    for (const Shape& s : row.shapes) inputs.push_back({s, draw(s, row.domain, rng), true});
    for (const OpDef* op : grad_check(row.f, inputs).ops) seen.insert(op->name);
  }
  seen.insert("custom");  // checked below, with a right and a wrong backward
  std::set<std::string> registered;
  for (const OpDef* op : registered_ops()) {
    {
      INFO("op without a gradient-check row: " << op->name);
      CHECK(seen.count(op->name) == 1);
    }
    INFO("registered twice under one name: " << op->name);
    CHECK(registered.insert(op->name).second);
  }
  // The other way round: every op the rows recorded is in the registry (so it is not
  // silently short of the ops it should enumerate).
  for (const std::string& name : seen) {
    INFO("op recorded but not registered: " << name);
    CHECK(registered.count(name) == 1);
  }
}

namespace {
// y = x^2 through the custom-op interface, with a correct and a deliberately wrong backward.
void square_backward_right(const Node<T>& n) {
  for (int64_t i = 0; i < n.in[0].numel(); ++i) n.in[0].grad[i] += 2 * n.in[0].data[i] * n.out.grad[i];
}
void square_backward_wrong(const Node<T>& n) {
  for (int64_t i = 0; i < n.in[0].numel(); ++i) n.in[0].grad[i] += n.in[0].data[i] * n.out.grad[i];
}
GradFn custom_square(CustomBackward<T> bw) {
  return [bw](Tape<T>& t, const In& x) {
    Tensor<T> y = t.empty(x[0].shape);
    for (int64_t i = 0; i < y.numel(); ++i) y.data[i] = x[0].data[i] * x[0].data[i];
    return custom(t, {x[0]}, y, bw);
  };
}
}  // namespace

TEST_CASE("the checker passes a right gradient and catches a wrong one", "[nn][gradcheck]") {
  Rng rng(3);
  const Shape s{4, 3};
  const std::vector<GradInput> in = {{s, draw(s, Domain::AwayFromZero, rng), true}};
  const GradCheckResult right = grad_check(custom_square(square_backward_right), in);
  INFO(right.message());
  CHECK(right.ok);
  const GradCheckResult wrong = grad_check(custom_square(square_backward_wrong), in);
  INFO(wrong.message());
  CHECK_FALSE(wrong.ok);
  CHECK(wrong.max_error > 0.1);
}

TEST_CASE("nothing is recorded when no gradient is needed", "[nn][tape]") {
  Tape<float> tp;
  Tensor<float> w = tp.leaf(Shape{4, 3}, true);
  Tensor<float> x = tp.leaf(Shape{2, 3}, false);
  Tensor<float> y = linear(tp, x, w, nullptr);
  CHECK(tp.nodes().size() == 1);
  CHECK(y.requires_grad());
  Tensor<float> z = exp(tp, x);  // no input requires a gradient
  CHECK(tp.nodes().size() == 1);
  CHECK_FALSE(z.requires_grad());
  {
    NoGrad<float> ng(tp);
    Tensor<float> y2 = linear(tp, x, w, nullptr);
    CHECK_FALSE(y2.requires_grad());
  }
  CHECK(tp.nodes().size() == 1);
  CHECK(tp.grad_enabled());
}

TEST_CASE("ops reject bad shapes with a message", "[nn][tape]") {
  Tape<float> tp;
  Tensor<float> a = tp.zeros(Shape{2, 3});
  Tensor<float> b = tp.zeros(Shape{4, 5});
  CHECK_THROWS_WITH(matmul(tp, a, b), Catch::Contains("inner dims differ"));
  CHECK_THROWS_WITH(add(tp, a, b), Catch::Contains("do not broadcast"));
  CHECK_THROWS_WITH(reshape(tp, a, Shape{5}), Catch::Contains("cannot view"));
  CHECK_THROWS_WITH(slice(tp, a, 1, 2, 4), Catch::Contains("out of bounds"));
  CHECK_THROWS_WITH(attention(tp, tp.zeros(Shape{1, 2, 12}), 3), Catch::Contains("not divisible"));
  const int bad[] = {7};
  CHECK_THROWS_WITH(gather_rows(tp, a, bad, 1), Catch::Contains("out of range"));
}

TEMPLATE_TEST_CASE("a linear layer of no inputs gives its bias (zero without one)", "[nn][tape]", float, double) {
  // beta [1, 0] through a body layer: no shape components (an empty beta in a file).
  Tape<TestType> tp;
  Tensor<TestType> x = tp.leaf(Shape{2, 3, 0}, true);
  Tensor<TestType> w = tp.leaf(Shape{5, 0}, true);
  Tensor<TestType> b = tp.leaf(Shape{5}, true);
  for (int j = 0; j < 5; ++j) b.data[j] = TestType(j + 1);
  const Tensor<TestType> y = linear(tp, x, w, &b), z = linear(tp, x, w, nullptr);
  REQUIRE(y.shape == Shape{2, 3, 5});
  REQUIRE(z.shape == Shape{2, 3, 5});
  for (int64_t i = 0; i < y.numel(); ++i) {
    CHECK(y.data[i] == TestType(i % 5 + 1));
    CHECK(z.data[i] == TestType(0));
  }
  tp.backward(sum_all(tp, y));
  for (int j = 0; j < 5; ++j) CHECK(b.grad[j] == TestType(6));
}
