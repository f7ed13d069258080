// make bench (fitter) — the closed-form point fitter (fits/s at batch 1 and 64) and
// SHAPify (ms per calibration frame), on exact points / keypoints of validation poses.
#include <cstdio>
#include <vector>

#include "bench.h"
#include "bench_inputs.h"
#include "nn/parallel.h"
#include "phd/data/synth.h"
#include "phd/fit/point_fitter.h"
#include "phd/fit/shapify.h"
#include "phd/train/motion_data.h"

void bench::run_fitter() {
  std::printf("\nfitter: %d OpenMP thread(s); median over repeated runs\n", nn::max_threads());
  const smpl::BodyModel model = smpl::BodyModel::load("weights/body/phd_neutral.npz");
  const bench::ValidationViews views = bench::validation_views(model);
  const std::vector<double>& beta = views.beta;
  const std::vector<float>& targets = views.points;
  const phd::PointFitter fitter(model);
  for (int n : {1, 64}) {
    const double s = bench::median_seconds([&] { fitter.fit_batch(n, targets.data(), nullptr, {phd::PointFitOptions{}}); }, 5);
    std::printf("%-56s %10.3f ms %9.0f fits/s\n", (std::string("point fitter, shape free, batch ") + std::to_string(n)).c_str(), s * 1e3,
                n / s);
  }
  phd::PointFitOptions held;
  held.fit_shape = false;
  held.beta_ref = beta;
  const double s = bench::median_seconds([&] { fitter.fit_batch(64, targets.data(), nullptr, {held}); }, 5);
  std::printf("%-56s %10.3f ms %9.0f fits/s\n", "point fitter, shape held, batch 64", s * 1e3, 64 / s);
  const phd::ShapifyInput in = bench::calibration_input(model, beta);
  const phd::Shapifier shapifier(model);
  const double t = bench::median_seconds([&] { shapifier.run(in); }, 3);
  std::printf("%-56s %10.3f ms\n", "SHAPify, one calibration frame (500 iterations)", t * 1e3);
}
