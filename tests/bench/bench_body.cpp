// Body model forward passes: the full mesh and the prior's 283 points, with and
// without gradients, for 1 and 64 frames.
#include <cstdio>
#include <vector>

#include "bench.h"
#include "nn/io/io.h"
#include "nn/parallel.h"
#include "smpl/body_layer.h"
#include "tests/test_util.h"

using namespace nn;

void bench::run_body() {
  const std::string path = "weights/body/phd_neutral.npz";
  if (!file_exists(path)) {
    std::printf("\nbody: %s not found, skipped\n", path.c_str());
    return;
  }
  const smpl::BodyModel model = smpl::BodyModel::load(path);
  const smpl::BodyLayer<float> layer(model);
  std::printf("\nbody (%s, %d vertices): %d OpenMP thread(s); median over repeated runs\n", path.c_str(), model.V, max_threads());
  std::printf("%-44s %12s %14s\n", "what", "per call", "per frame");
  Rng rng(4);
  for (int N : {1, 64}) {
    std::vector<float> pose(size_t(N) * 72), beta(size_t(model.B)), transl(size_t(N) * 3);
    testutil::fill_normal(rng, pose.data(), int64_t(pose.size()), 0.2);
    testutil::fill_normal(rng, beta.data(), int64_t(beta.size()), 1.0);
    Tape<float> tp;
    for (int path_id = 0; path_id < 2; ++path_id)
      for (int grad = 0; grad < 2; ++grad) {
        auto run = [&] {
          tp.reset();
          tp.set_grad_enabled(grad != 0);
          Tensor<float> b = tp.leaf(Shape{1, model.B}, grad != 0);
          Tensor<float> p = tp.leaf(Shape{N, 24, 3}, grad != 0);
          Tensor<float> t = tp.leaf(Shape{N, 3}, grad != 0);
          std::copy(beta.begin(), beta.end(), b.data);
          std::copy(pose.begin(), pose.end(), p.data);
          std::copy(transl.begin(), transl.end(), t.data);
          Tensor<float> y = path_id == 0 ? layer.vertices(tp, b, p, &t) : layer.points(tp, b, p, &t);
          if (grad) tp.backward(mean_all(tp, y));
        };
        const double s = bench::median_seconds(run, 10, 0.3);
        char what[96];
        std::snprintf(what, sizeof what, "%s %s, %d frame%s", path_id == 0 ? "full mesh" : "283 points",
                      grad ? "forward+backward" : "forward", N, N > 1 ? "s" : "");
        std::printf("%-44s %9.1f us %11.1f us\n", what, s * 1e6, s * 1e6 / N);
      }
  }
}
