// make bench (fitter) — the closed-form point fitter (fits/s at batch 1 and 64) and
// SHAPify (ms per calibration frame), on exact points / keypoints of validation poses.
#include <cstdio>
#include <vector>

#include "nn/parallel.h"
#include "phd/motion_data.h"
#include "phd/point_fitter.h"
#include "phd/shapify.h"
#include "phd/synth.h"
#include "bench.h"

void bench::run_fitter() {
  std::printf("\nfitter: %d OpenMP thread(s); median over repeated runs\n", nn::max_threads());
  const smpl::BodyModel model = smpl::BodyModel::load("weights/body/phd_neutral.npz");
  const phd::PoseDataset ds = phd::PoseDataset::load("weights/data/cmu_poses.npz");
  const std::vector<int> frames = ds.split_frames(1);
  std::vector<phd::WorldPose> poses(64);
  for (size_t i = 0; i < poses.size(); ++i) {
    const int f = frames[i * 7 % frames.size()];
    for (int k = 0; k < 72; ++k) poses[i].pose[k] = ds.poses[size_t(f) * 72 + size_t(k)];
    for (int k = 0; k < 3; ++k) poses[i].transl[k] = ds.transl[size_t(f) * 3 + size_t(k)];
  }
  nn::Rng rng(3);
  const std::vector<double> beta = phd::sample_shape(model, rng);
  const std::vector<phd::Observation> obs = phd::Synthesizer(model).observe(poses, {beta}, 5);
  std::vector<float> targets;
  for (const phd::Observation& o : obs) targets.insert(targets.end(), o.points.begin(), o.points.end());
  const phd::PointFitter fitter(model);
  for (int n : {1, 64}) {
    const double s = bench::median_seconds([&] { fitter.fit_batch(n, targets.data(), nullptr, {phd::PointFitOptions{}}); }, 5);
    std::printf("%-56s %10.3f ms %9.0f fits/s\n", (std::string("point fitter, shape free, batch ") + std::to_string(n)).c_str(), s * 1e3, n / s);
  }
  phd::PointFitOptions held;
  held.fit_shape = false;
  held.beta_ref = beta;
  const double s = bench::median_seconds([&] { fitter.fit_batch(64, targets.data(), nullptr, {held}); }, 5);
  std::printf("%-56s %10.3f ms %9.0f fits/s\n", "point fitter, shape held, batch 64", s * 1e3, 64 / s);
  phd::WorldPose cal{};
  phd::t_pose(cal.pose + 3);
  const phd::Observation co = phd::Synthesizer(model).observe({cal}, {beta}, 9)[0];
  phd::ShapifyInput in;
  std::copy(co.coco, co.coco + 51, in.coco);
  in.K = co.K;
  in.height = 1.75;
  in.weight = 70;
  const phd::Shapifier shapifier(model);
  const double t = bench::median_seconds([&] { shapifier.run(in); }, 3);
  std::printf("%-56s %10.3f ms\n", "SHAPify, one calibration frame (500 iterations)", t * 1e3);
}
