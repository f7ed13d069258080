// Helpers shared by the tests and benchmarks.
#pragma once

#include <cmath>
#include <cstdlib>
#include <string>
#include <vector>

#include "nn/io/io.h"
#include "nn/ops.h"
#include "nn/params.h"
#include "nn/rng.h"

namespace testutil {

// tests/data/NAME, relative to the repository root (where make runs the suite), or
// under $PHD_TEST_DATA when set.
inline std::string data_path(const std::string& name) {
  const char* env = std::getenv("PHD_TEST_DATA");
  return std::string(env ? env : "tests/data") + "/" + name;
}

// ../shared/data (or $PHD_SHARED_DATA); empty when absent, and tests that need it
// skip with a message.
inline std::string shared_data() {
  const char* env = std::getenv("PHD_SHARED_DATA");
  const std::string p = env ? env : "../shared/data";
  return nn::file_exists(p) ? p : std::string();
}

inline void fill_normal(nn::Rng& rng, float* p, int64_t n, double stddev) {
  for (int64_t i = 0; i < n; ++i) p[i] = float(rng.normal() * stddev);
}

// A plain pre-LayerNorm transformer block (no adaLN), used by the determinism test
// and the benchmark:  x += proj(attn(qkv(LN(x))));  x += fc2(gelu(fc1(LN(x)))).
struct Block {
  int qkv_w, qkv_b, proj_w, proj_b, fc1_w, fc1_b, fc2_w, fc2_b;
  int heads;

  void declare(nn::ParamStore<float>& ps, int D, int H) {
    heads = H;
    qkv_w = ps.add("qkv.w", nn::Shape{3 * D, D});
    qkv_b = ps.add("qkv.b", nn::Shape{3 * D});
    proj_w = ps.add("proj.w", nn::Shape{D, D});
    proj_b = ps.add("proj.b", nn::Shape{D});
    fc1_w = ps.add("fc1.w", nn::Shape{4 * D, D});
    fc1_b = ps.add("fc1.b", nn::Shape{4 * D});
    fc2_w = ps.add("fc2.w", nn::Shape{D, 4 * D});
    fc2_b = ps.add("fc2.b", nn::Shape{D});
  }
  static void init(nn::ParamStore<float>& ps, nn::Rng& rng) {
    for (int i = 0; i < ps.count(); ++i) {
      nn::Tensor<float> t = ps.get(i);
      fill_normal(rng, t.data, t.numel(), t.ndim() == 2 ? 1.0 / std::sqrt(double(t.dim(1))) : 0.02);
    }
  }
  nn::Tensor<float> forward(nn::Tape<float>& tp, const nn::ParamStore<float>& ps, const nn::Tensor<float>& x) const {
    using namespace nn;
    const Tensor<float> b1 = ps.get(qkv_b), b2 = ps.get(proj_b), b3 = ps.get(fc1_b), b4 = ps.get(fc2_b);
    Tensor<float> h = linear(tp, layer_norm(tp, x), ps.get(qkv_w), &b1);
    h = linear(tp, attention(tp, h, heads), ps.get(proj_w), &b2);
    Tensor<float> x1 = add(tp, x, h);
    h = gelu(tp, linear(tp, layer_norm(tp, x1), ps.get(fc1_w), &b3));
    h = linear(tp, h, ps.get(fc2_w), &b4);
    return add(tp, x1, h);
  }
};

}  // namespace testutil
