// Synthetic observations: samples per second (the 283 points and 45 joints in camera
// coordinates, a phone camera, noisy COCO keypoints, the box), as training draws them.
#include <chrono>
#include <cstdio>

#include "bench.h"
#include "nn/io/io.h"
#include "nn/parallel.h"
#include "phd/data/synth.h"
#include "tests/test_util.h"

void bench::run_synth() {
  const std::string path = "weights/body/phd_neutral.npz";
  if (!nn::file_exists(path)) {
    std::printf("\nsynth: %s not found, skipped\n", path.c_str());
    return;
  }
  const smpl::BodyModel model = smpl::BodyModel::load(path);
  const phd::Synthesizer syn(model);
  nn::Rng rng(1);
  for (int batch : {256, 4096}) {
    std::vector<phd::WorldPose> poses(static_cast<size_t>(batch));
    for (auto& w : poses) {
      for (double& x : w.pose) x = 0.3 * rng.normal();
      w.transl[0] = w.transl[2] = 0;
      w.transl[1] = 0.9;
    }
    std::vector<std::vector<double>> shapes;
    for (int i = 0; i < batch; ++i) shapes.push_back(phd::sample_shape(model, rng));
    uint64_t seed = 1;
    const double s = bench::median_seconds([&] { syn.observe(poses, shapes, seed++); }, 5, 0.5);
    std::printf("\nsynth: %d OpenMP thread(s), batch %d: %.0f samples/s (%.1f us per sample)\n", nn::max_threads(), batch, batch / s,
                1e6 * s / batch);
  }
}
