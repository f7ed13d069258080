// Synthetic observations: camera-frame truth consistent with the body model, cameras
// that see the whole body, noise statistics that match their parameters, determinism.
#include <catch2/catch.hpp>

#include <cmath>
#include <cstring>

#include "nn/parallel.h"
#include "phd/data/synth.h"
#include "smpl/body_layer.h"
#include "smpl/rotation.h"

using namespace phd;

namespace {

const smpl::BodyModel& model() {
  static const smpl::BodyModel m = smpl::BodyModel::load("weights/body/phd_neutral.npz");
  return m;
}

std::vector<WorldPose> random_poses(int n, uint64_t seed) {
  nn::Rng rng(seed);
  std::vector<WorldPose> out(static_cast<size_t>(n));
  for (WorldPose& w : out) {
    for (double& x : w.pose) x = 0.25 * rng.normal();
    // upright, any heading
    const double yaw = rng.uniform(-3.1, 3.1);
    w.pose[0] = 0;
    w.pose[1] = yaw;
    w.pose[2] = 0;
    w.transl[0] = rng.uniform(-1, 1);
    w.transl[1] = 0.0;
    w.transl[2] = rng.uniform(-1, 1);
  }
  return out;
}

}  // namespace

TEST_CASE("camera-frame truth reproduces the observed points", "[synth]") {
  const Synthesizer syn(model());
  nn::Rng rng(1);
  const std::vector<WorldPose> poses = random_poses(8, 2);
  const std::vector<Observation> obs = syn.observe(poses, {sample_shape(model(), rng)}, 7);
  const smpl::BodyLayer<double> layer(model());
  for (const Observation& o : obs) {
    nn::Tape<double> tp;
    nn::Tensor<double> b = tp.constant(nn::Shape{1, model().B}, o.beta.data());
    nn::Tensor<double> p = tp.constant(nn::Shape{1, 24, 3}, o.pose);
    nn::Tensor<double> t = tp.constant(nn::Shape{1, 3}, o.transl);
    nn::Tensor<double> P = layer.points(tp, b, p, &t);
    double err = 0;
    for (int k = 0; k < smpl::kPoints * 3; ++k) err = std::max(err, std::abs(P.data[k] - o.points[size_t(k)]));
    CHECK(err < 1e-5);
    // Every joint in front of the camera and inside the image.
    for (int j = 0; j < smpl::kJoints45; ++j) {
      float uv[2];
      project(o.K, &o.joints45[size_t(j) * 3], uv);
      CHECK(o.joints45[size_t(j) * 3 + 2] > 1.0f);
      CHECK(uv[0] > 0);
      CHECK(uv[0] < o.K.width);
      CHECK(uv[1] > 0);
      CHECK(uv[1] < o.K.height);
    }
    CHECK(o.bbox[2] > 50);
  }
}

TEST_CASE("generation is bit-identical for a seed and any thread count", "[synth][determinism]") {
  const Synthesizer syn(model());
  const std::vector<WorldPose> poses = random_poses(16, 3);
  nn::Rng rng(4);
  const std::vector<std::vector<double>> shapes = {sample_shape(model(), rng)};
  auto run = [&] { return syn.observe(poses, shapes, 99); };
#ifdef _OPENMP
  const int saved = omp_get_max_threads();
  omp_set_num_threads(1);
  const auto a = run();
  omp_set_num_threads(2);
  const auto b = run();
  omp_set_num_threads(saved);
#else
  const auto a = run();
  const auto b = run();
#endif
  for (size_t i = 0; i < a.size(); ++i) {
    CHECK(std::memcmp(a[i].coco, b[i].coco, sizeof a[i].coco) == 0);
    CHECK(a[i].points == b[i].points);
    CHECK(a[i].K.fx == b[i].K.fx);
  }
  const auto c = syn.observe(poses, shapes, 100);
  CHECK(std::memcmp(a[0].coco, c[0].coco, sizeof a[0].coco) != 0);
}

TEST_CASE("detector noise statistics match their parameters", "[synth]") {
  DetectorNoise n;
  n.pixel_sigma = 2.0;
  n.outlier_prob = 0.05;
  n.missing_prob = 0.1;
  n.swap_prob = 0;
  const Synthesizer syn(model(), CameraSampling{}, n);
  nn::Rng rng(5);
  const double depth = 4.0;  // sigma = 2 (0.5 + 1) kappa / 0.05
  float exact[34];
  for (int k = 0; k < 34; ++k) exact[k] = 500.0f + float(k);
  const int trials = 20000;
  double sq[17] = {0};
  int inl[17] = {0}, missing = 0, outliers = 0;
  double conf_err_cov = 0, mean_conf = 0, mean_err = 0, n_in = 0;
  std::vector<std::pair<double, double>> ce;
  for (int t = 0; t < trials; ++t) {
    float out[51];
    syn.detect(exact, depth, rng, out);
    for (int k = 0; k < 17; ++k) {
      const float c = out[3 * k + 2];
      if (c == 0) {
        ++missing;
        continue;
      }
      if (c < 0.45f) {
        ++outliers;
        continue;
      }
      const double ex = out[3 * k] - exact[2 * k], ey = out[3 * k + 1] - exact[2 * k + 1];
      sq[k] += ex * ex + ey * ey;
      ++inl[k];
      ce.push_back({std::sqrt(ex * ex + ey * ey), c});
    }
  }
  const double kappa[17] = {0.026, 0.025, 0.025, 0.035, 0.035, 0.079, 0.079, 0.072, 0.072,
                            0.062, 0.062, 0.107, 0.107, 0.087, 0.087, 0.089, 0.089};
  for (int k = 0; k < 17; ++k) {
    const double sigma = 2.0 * 1.5 * kappa[k] / 0.05;
    CHECK(std::sqrt(sq[k] / (2 * inl[k])) == Approx(sigma).epsilon(0.05));
  }
  CHECK(double(missing) / (trials * 17) == Approx(0.1).epsilon(0.05));
  CHECK(double(outliers) / (trials * 17) == Approx(0.05).epsilon(0.08));
  // Confidence falls as the error grows.
  for (const auto& p : ce) {
    mean_err += p.first;
    mean_conf += p.second;
    n_in += 1;
  }
  mean_err /= n_in;
  mean_conf /= n_in;
  for (const auto& p : ce) conf_err_cov += (p.first - mean_err) * (p.second - mean_conf);
  CHECK(conf_err_cov < 0);
}

TEST_CASE("rest poses: T is the template, I lowers the arms", "[synth]") {
  double t[69], i[69];
  t_pose(t);
  i_pose(i);
  for (double x : t) CHECK(x == 0);
  const smpl::Mat3 R = smpl::axis_angle_to_matrix(smpl::Vec3(i[45], i[46], i[47]));
  // The left arm (+X in the template) now points down.
  CHECK((R * smpl::Vec3(1, 0, 0)).y() < -0.99);
}

TEST_CASE("the person's box does not depend on the detector's confidence scale", "[synth]") {
  // A body 600 px tall: the arms and head at 0.8-0.9, the legs at 0.45, one wrong point
  // (a nose 400 px to the side) at 0.1.
  float coco[51];
  for (int k = 0; k < 17; ++k) {
    coco[3 * k] = float(500 + 20 * (k % 3)), coco[3 * k + 1] = 200 + 600.f * float(k) / 16;
    coco[3 * k + 2] = k >= 11 ? 0.45f : 0.85f;
  }
  coco[0] = 100, coco[2] = 0.1f;
  float box[4], weak_box[4];
  REQUIRE(person_box(coco, box));
  CHECK(box[3] == Approx(1.2f * (200 + 600 - (200 + 600 / 16.f))));  // the whole body, the wrong nose left out
  CHECK(confident_min(coco) == 0.3f);                                // training's threshold, for training's confidences
  // The same detections from a detector whose confidences run half as high: the same box
  // (the 0.3 of before drew it round the arms and head, the legs at 0.225 left out).
  float weak[51];
  std::copy(coco, coco + 51, weak);
  for (int k = 0; k < 17; ++k) weak[3 * k + 2] *= 0.5f;
  REQUIRE(person_box(weak, weak_box));
  for (int i = 0; i < 4; ++i) CHECK(weak_box[i] == Approx(box[i]));
  CHECK(confident_min(weak) == Approx(0.2125f));
}

TEST_CASE("self-occlusion hides the face from behind, never a point in plain view", "[synth]") {
  DetectorNoise n;
  n.self_occlusion = true;
  const Synthesizer syn(model(), CameraSampling{}, n);
  const std::vector<double> beta(10, 0.0);
  const std::vector<double> J0 = model().shaped_joints(beta.data(), 10);
  WorldPose wp{};  // the T-pose at the origin, facing +z
  smpl::Camera K;
  // A camera 4 m in front at the pelvis's height, and one 4 m behind.
  const double front[9] = {1, 0, 0, 0, -1, 0, 0, 0, -1}, behind[9] = {-1, 0, 0, 0, -1, 0, 0, 0, 1};
  const double C_front[3] = {0, J0[1], 4}, C_behind[3] = {0, J0[1], -4};
  nn::Rng rng(3);
  const Observation of = syn.observe_with_camera(wp, beta, K, front, C_front, rng);
  const Observation ob = syn.observe_with_camera(wp, beta, K, behind, C_behind, rng);
  const std::vector<int> surface_part = surface_parts(model());
  bool hf[17], hb[17];
  self_occluded(of.points.data(), surface_part.data(), n, hf);
  self_occluded(ob.points.data(), surface_part.data(), n, hb);
  for (int k : {0, 1, 2, 5, 6, 9, 10, 11, 12, 15, 16}) {  // nose, eyes, shoulders, wrists, hips, ankles
    INFO("point " << k);
    CHECK_FALSE(hf[k]);
  }
  for (int k : {0, 1, 2}) CHECK(hb[k]);                    // the face, from behind
  for (int k : {5, 6, 9, 10, 15, 16}) CHECK_FALSE(hb[k]);  // shoulders, arms out, ankles
  // Detected as hidden: missing or a low-confidence guess; the seen ones as before.
  for (int k : {0, 1, 2}) CHECK(ob.coco[k * 3 + 2] < 0.5f);
  // Over random poses and cameras, a minority of points is hidden.
  const std::vector<Observation> obs = syn.observe(random_poses(200, 9), {beta}, 11);
  int hidden = 0;
  for (const Observation& o : obs) {
    bool h[17];
    self_occluded(o.points.data(), surface_part.data(), n, h);
    for (bool x : h) hidden += x;
  }
  const double share = double(hidden) / (200.0 * 17);
  WARN("hidden share " << share);
  CHECK(share > 0.03);
  CHECK(share < 0.4);
}
