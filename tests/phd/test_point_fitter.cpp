// The closed-form point fitter (docs/method.md §8): exact points of real poses and random
// shapes are recovered; noise and missing points degrade it gracefully; joints alone
// work as inverse kinematics; batches are thread-count independent.
#include <catch2/catch.hpp>

#include <cmath>
#include <cstdio>
#include <cstring>

#include "nn/parallel.h"
#include "phd/data/synth.h"
#include "phd/fit/point_fitter.h"
#include "phd/train/motion_data.h"
#include "smpl/body_layer.h"

using namespace phd;

namespace {

const smpl::BodyModel& model() {
  static const smpl::BodyModel m = smpl::BodyModel::load("weights/body/phd_neutral.npz");
  return m;
}

// Noise-free camera-space observations of validation poses with random shapes.
std::vector<Observation> observations(int n, uint64_t seed) {
  static const PoseDataset ds = PoseDataset::load("weights/data/cmu_poses.npz");
  const std::vector<int> frames = ds.split_frames(1);
  nn::Rng rng(seed);
  std::vector<WorldPose> poses(static_cast<size_t>(n));
  std::vector<std::vector<double>> shapes;
  for (int i = 0; i < n; ++i) {
    const int f = frames[size_t(rng.uniform() * double(frames.size()))];
    for (int k = 0; k < 72; ++k) poses[size_t(i)].pose[k] = ds.poses[size_t(f) * 72 + size_t(k)];
    for (int k = 0; k < 3; ++k) poses[size_t(i)].transl[k] = ds.transl[size_t(f) * 3 + size_t(k)];
    shapes.push_back(sample_shape(model(), rng));
  }
  DetectorNoise off;
  off.enabled = false;
  return Synthesizer(model(), {}, off).observe(poses, shapes, seed);
}

struct Errors {
  double mpjpe_mm = 0, mve_mm = 0, max_joint_mm = 0;
};

// Joint (24) and full-mesh vertex errors of fits against the truth, in camera space.
Errors errors(const std::vector<Observation>& obs, const std::vector<PointFit>& fits) {
  const smpl::BodyLayer<double> layer(model());
  Errors e;
  for (size_t i = 0; i < obs.size(); ++i) {
    nn::Tape<double> tp;
    nn::NoGrad<double> ng(tp);
    auto mesh = [&](const std::vector<double>& beta, const double* pose, const double* transl) {
      const nn::Tensor<double> b = tp.constant(nn::Shape{1, int(beta.size())}, beta.data());
      const nn::Tensor<double> p = tp.constant(nn::Shape{1, 24, 3}, pose);
      const nn::Tensor<double> t = tp.constant(nn::Shape{1, 3}, transl);
      return std::make_pair(layer.vertices(tp, b, p, &t), layer.joints24(tp, b, p, &t));
    };
    const auto truth = mesh(obs[i].beta, obs[i].pose, obs[i].transl);
    const auto fit = mesh(fits[i].beta, fits[i].pose, fits[i].transl);
    double ej = 0, ev = 0;
    for (int j = 0; j < 24; ++j) {
      double d2 = 0;
      for (int c = 0; c < 3; ++c) d2 += std::pow(truth.second.data[j * 3 + c] - fit.second.data[j * 3 + c], 2);
      ej += std::sqrt(d2);
      e.max_joint_mm = std::max(e.max_joint_mm, 1e3 * std::sqrt(d2));
    }
    const int V = model().V;
    for (int v = 0; v < V; ++v) {
      double d2 = 0;
      for (int c = 0; c < 3; ++c) d2 += std::pow(truth.first.data[v * 3 + c] - fit.first.data[v * 3 + c], 2);
      ev += std::sqrt(d2);
    }
    e.mpjpe_mm += 1e3 * ej / 24 / double(obs.size());
    e.mve_mm += 1e3 * ev / V / double(obs.size());
  }
  return e;
}

std::vector<PointFit> fit_all(const std::vector<Observation>& obs, const float* weights, const PointFitOptions& opt, double noise_m = 0,
                              uint64_t seed = 5) {
  const PointFitter fitter(model());
  std::vector<float> targets;
  nn::Rng rng(seed);
  for (const Observation& o : obs)
    for (float x : o.points) targets.push_back(float(x + noise_m * rng.normal()));
  return fitter.fit_batch(int(obs.size()), targets.data(), weights, {opt});
}

}  // namespace

TEST_CASE("point fitter recovers pose and shape from exact points", "[fitter]") {
  const std::vector<Observation> obs = observations(24, 11);
  const Errors e = errors(obs, fit_all(obs, nullptr, {}));
  std::printf("point fitter, exact points (24 val poses, random shapes): MPJPE %.2f mm (max %.2f), MVE %.2f mm\n", e.mpjpe_mm,
              e.max_joint_mm, e.mve_mm);
  CHECK(e.mpjpe_mm < 5);
  CHECK(e.mve_mm < 10);
}

TEST_CASE("point fitter degrades gracefully with noise and missing points", "[fitter]") {
  const std::vector<Observation> obs = observations(24, 12);
  const Errors exact = errors(obs, fit_all(obs, nullptr, {}));
  const Errors noisy = errors(obs, fit_all(obs, nullptr, {}, 0.01));
  std::vector<float> keep(smpl::kPoints);
  double prev = exact.mpjpe_mm;
  for (double share : {0.75, 0.5}) {
    nn::Rng rng(3);
    for (int i = 0; i < smpl::kPoints; ++i)
      keep[size_t(i)] = (i >= smpl::kSurface && i < smpl::kSurface + 24) || rng.uniform() < share ? 1.f : 0.f;
    const Errors sub = errors(obs, fit_all(obs, keep.data(), {}));
    std::printf("point fitter, %.0f %% of the surface points: MPJPE %.2f mm, MVE %.2f mm\n", share * 100, sub.mpjpe_mm, sub.mve_mm);
    CHECK(sub.mpjpe_mm < 10);
    CHECK(sub.mve_mm < 15);
    CHECK(sub.mpjpe_mm >= prev - 1.0);  // fewer points: not (much) better
    prev = sub.mpjpe_mm;
  }
  std::printf("point fitter, 1 cm noise per coordinate: MPJPE %.2f mm, MVE %.2f mm\n", noisy.mpjpe_mm, noisy.mve_mm);
  CHECK(noisy.mpjpe_mm < 20);
  CHECK(noisy.mve_mm < 25);
  CHECK(noisy.mpjpe_mm > exact.mpjpe_mm);
}

TEST_CASE("point fitter on the joints alone is inverse kinematics", "[fitter]") {
  const std::vector<Observation> obs = observations(24, 13);
  std::vector<float> joints_only(smpl::kPoints, 0.f);
  for (int i = smpl::kSurface; i < smpl::kPoints; ++i) joints_only[size_t(i)] = 1.f;
  PointFitOptions opt;
  opt.fit_shape = false;
  // With the true shape held, the 45 joints pin down the skeleton.
  std::vector<PointFit> fits;
  const PointFitter fitter(model());
  for (const Observation& o : obs) {
    opt.beta_ref = o.beta;
    fits.push_back(fitter.fit(o.points.data(), joints_only.data(), opt));
  }
  const Errors e = errors(obs, fits);
  std::printf("point fitter, 45 joints only, true shape held: MPJPE %.2f mm, MVE %.2f mm\n", e.mpjpe_mm, e.mve_mm);
  CHECK(e.mpjpe_mm < 5);
  CHECK(e.mve_mm < 25);
}

TEST_CASE("point fitter batches are the same for any thread count", "[fitter][determinism]") {
  const std::vector<Observation> obs = observations(8, 14);
  const int saved = nn::max_threads();
  nn::set_threads(1);
  const std::vector<PointFit> a = fit_all(obs, nullptr, {}, 0.005);
  nn::set_threads(2);
  const std::vector<PointFit> b = fit_all(obs, nullptr, {}, 0.005);
  nn::set_threads(saved);
  for (size_t i = 0; i < a.size(); ++i) {
    CHECK(std::memcmp(a[i].pose, b[i].pose, sizeof a[i].pose) == 0);
    CHECK(a[i].beta == b[i].beta);
  }
}
