// SHAPify (docs/method.md §6) on noise-free synthetic rest-pose frames: with the true
// measurements it recovers the shape, without them it is worse but beats the zero
// shape; the camera/body tape ops it is built from pass gradient checks; on the real Pose2Sim
// rest frames (when ../shared/data is present) it ends within its verdict or says poor.
#include <catch2/catch.hpp>

#include <cmath>
#include <cstdio>

#include "nn/gradcheck.h"
#include "phd/data/keypoints_io.h"
#include "phd/data/synth.h"
#include "phd/fit/losses.h"
#include "phd/fit/shapify.h"
#include "smpl/rotation.h"
#include "tests/test_util.h"

using namespace phd;

namespace {

const smpl::BodyModel& model() {
  static const smpl::BodyModel m = smpl::BodyModel::load("weights/body/phd_neutral.npz");
  return m;
}

// Mean and max vertex / joint error (mm) of the zero-pose shaped meshes.
struct ShapeError {
  double vertex_mean, vertex_max, joint_mean, joint_max;
  double scaled_vertex_mean;  // after the best uniform scale about the centroid: proportions only
};

ShapeError shape_error(const std::vector<double>& a, const std::vector<double>& b) {
  const smpl::BodyModel& m = model();
  const std::vector<double> va = m.shaped_vertices(a.data(), int(a.size())), vb = m.shaped_vertices(b.data(), int(b.size()));
  const std::vector<double> ja = m.shaped_joints(a.data(), int(a.size())), jb = m.shaped_joints(b.data(), int(b.size()));
  ShapeError e{0, 0, 0, 0, 0};
  double ca[3] = {0, 0, 0}, cb[3] = {0, 0, 0};
  for (int v = 0; v < m.V; ++v)
    for (int c = 0; c < 3; ++c) {
      ca[c] += va[size_t(v * 3 + c)] / m.V;
      cb[c] += vb[size_t(v * 3 + c)] / m.V;
    }
  double num = 0, den = 0;
  for (int v = 0; v < m.V; ++v)
    for (int c = 0; c < 3; ++c) {
      num += (va[size_t(v * 3 + c)] - ca[c]) * (vb[size_t(v * 3 + c)] - cb[c]);
      den += std::pow(va[size_t(v * 3 + c)] - ca[c], 2);
    }
  const double s = num / den;
  for (int v = 0; v < m.V; ++v) {
    double d2 = 0;
    for (int c = 0; c < 3; ++c) d2 += std::pow(s * (va[size_t(v * 3 + c)] - ca[c]) - (vb[size_t(v * 3 + c)] - cb[c]), 2);
    e.scaled_vertex_mean += 1e3 * std::sqrt(d2) / m.V;
  }
  for (int v = 0; v < m.V; ++v) {
    const double d =
        1e3 * std::sqrt(std::pow(va[size_t(v * 3)] - vb[size_t(v * 3)], 2) + std::pow(va[size_t(v * 3 + 1)] - vb[size_t(v * 3 + 1)], 2) +
                        std::pow(va[size_t(v * 3 + 2)] - vb[size_t(v * 3 + 2)], 2));
    e.vertex_mean += d / m.V;
    e.vertex_max = std::max(e.vertex_max, d);
  }
  for (int j = 0; j < 24; ++j) {
    const double d =
        1e3 * std::sqrt(std::pow(ja[size_t(j * 3)] - jb[size_t(j * 3)], 2) + std::pow(ja[size_t(j * 3 + 1)] - jb[size_t(j * 3 + 1)], 2) +
                        std::pow(ja[size_t(j * 3 + 2)] - jb[size_t(j * 3 + 2)], 2));
    e.joint_mean += d / 24;
    e.joint_max = std::max(e.joint_max, d);
  }
  return e;
}

// A rest-pose frame facing a camera 3.5 m away at chest height, exact keypoints.
Observation calibration_frame(const std::vector<double>& beta, RestPose rest, double yaw) {
  WorldPose wp{};
  (rest == RestPose::TPose ? t_pose : i_pose)(wp.pose + 3);
  wp.pose[1] = yaw;
  const std::vector<double> J = model().shaped_joints(beta.data(), int(beta.size()));
  wp.transl[0] = -J[0];
  wp.transl[1] = 1.0 - J[1];
  wp.transl[2] = -J[2];
  smpl::Camera K;
  K.fx = K.fy = 1500;
  K.width = 1080;
  K.height = 1920;
  K.cx = 539.5;
  K.cy = 959.5;
  // Camera at (0, 1.3, 3.5) looking toward -z (at the body), OpenCV axes.
  const double C[3] = {0, 1.3, 3.5};
  const smpl::Mat3 Rwc = (smpl::Mat3() << -1, 0, 0, 0, -1, 0, 0, 0, 1).finished() * smpl::axis_rotation('Y', M_PI);
  double R[9];
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) R[r * 3 + c] = Rwc(r, c);
  DetectorNoise off;
  off.enabled = false;
  nn::Rng rng(1);
  return Synthesizer(model(), {}, off).observe_with_camera(wp, beta, K, R, C, rng);
}

}  // namespace

TEST_CASE("camera/body ops pass gradient checks", "[shapify][gradcheck]") {
  using nn::Shape;
  nn::Rng rng(4);
  std::vector<nn::GradInput> in(4);
  in[0].shape = Shape{30};
  in[0].values.resize(30);
  for (double& x : in[0].values) x = rng.normal() * 0.3;
  in[1] = {Shape{6}, {0.1, -0.2, 0.05, -0.3, 0.2, 0.1}};
  in[2] = {Shape{6}, {0.1, 0.2, 3.0, -0.1, 0.0, 2.5}};
  in[3] = {Shape{3}, {0.2, -0.5, 0.1}};
  const double K4[8] = {1500, 1400, 960, 540, 1200, 1250, 500, 700};
  auto f = [&](nn::Tape<double>& tp, const std::vector<nn::Tensor<double>>& x) {
    double R0[18];
    for (int n = 0; n < 2; ++n) {
      const smpl::Mat3 R = facing_camera() * smpl::axis_rotation('Y', 0.3 * n);
      for (int k = 0; k < 9; ++k) R0[n * 9 + k] = R(k / 3, k % 3);
    }
    const nn::Tensor<double> X = place_in_camera(tp, nn::reshape(tp, x[0], Shape{2, 5, 3}), 1, nn::reshape(tp, x[1], Shape{2, 3}),
                                                 tp.constant(Shape{2, 3, 3}, R0), nn::reshape(tp, x[2], Shape{2, 3}));
    const nn::Tensor<double> uv = project_points(tp, X, tp.constant(Shape{2, 4}, K4));
    static const smpl::VolumePolynomial vol(model(), 3);
    const nn::Tensor<double> hw = height_weight(tp, model(), vol, nn::reshape(tp, x[3], Shape{1, 3}));
    return nn::add(tp, nn::scale(tp, nn::sum_all(tp, nn::square(tp, uv)), 1e-6), nn::sum_all(tp, nn::square(tp, hw)));
  };
  const nn::GradCheckResult r = nn::grad_check(f, in);
  INFO(r.message());
  CHECK(r.ok);
}

// Two frames of three keypoints, shared by the keypoint terms' tests: projections, observations,
// weights, and keypoint k of frame n's L1 residual |du| + |dv|.
namespace {
const double kUv[12] = {10, 20, 30, 40, 50, 60, -1, -2, -3, -4, -5, -6};
const double kObs[12] = {11, 18, 30, 41, 47, 60, 0, -2, -3, -1, -5, -9};
const double kW[6] = {0.5, 1, 2, 0.25, 0, 3};
double l1_residual(int n, int k) {
  const int e0 = (n * 3 + k) * 2;
  return std::fabs(kUv[e0] - kObs[e0]) + std::fabs(kUv[e0 + 1] - kObs[e0 + 1]);
}
}  // namespace

TEST_CASE("the keypoint term has one value per frame: that frame's weighted L1", "[shapify]") {
  using nn::Shape;
  nn::Tape<double> tp;
  const nn::Tensor<double> l =
      keypoint_l1(tp, tp.constant(Shape{2, 3, 2}, kUv), tp.constant(Shape{2, 3, 2}, kObs), tp.constant(Shape{2, 3, 1}, kW));
  REQUIRE(l.numel() == 2);
  for (int n = 0; n < 2; ++n) {
    double e = 0;
    for (int k = 0; k < 3; ++k) e += kW[n * 3 + k] * l1_residual(n, k);
    CHECK(l.data[n] == Approx(e));
  }
}

TEST_CASE("the robust keypoint term: per frame the weighted saturating L1 sigma e / (sigma + e)", "[shapify][robust]") {
  using nn::Shape;
  const double inv_sigma[2] = {0.2, 0.05};
  nn::Tape<double> tp;
  const nn::Tensor<double> l = keypoint_robust(tp, tp.constant(Shape{2, 3, 2}, kUv), tp.constant(Shape{2, 3, 2}, kObs),
                                               tp.constant(Shape{2, 3}, kW), tp.constant(Shape{2, 1}, inv_sigma));
  REQUIRE(l.numel() == 2);
  for (int n = 0; n < 2; ++n) {
    double want = 0;
    for (int k = 0; k < 3; ++k) {
      const double e = l1_residual(n, k), sigma = 1 / inv_sigma[n];
      want += kW[n * 3 + k] * sigma * e / (sigma + e);
    }
    CHECK(l.data[n] == Approx(want));
  }
  nn::Rng rng(6);
  std::vector<nn::GradInput> in(1);
  in[0].shape = Shape{2, 3, 2};
  for (int i = 0; i < 12; ++i) in[0].values.push_back(kObs[i] + 3 * rng.normal());
  auto f = [&](nn::Tape<double>& t, const std::vector<nn::Tensor<double>>& x) {
    return nn::sum_all(
        t, keypoint_robust(t, x[0], t.constant(Shape{2, 3, 2}, kObs), t.constant(Shape{2, 3}, kW), t.constant(Shape{2, 1}, inv_sigma)));
  };
  const nn::GradCheckResult r = nn::grad_check(f, in);
  INFO(r.message());
  CHECK(r.ok);
}

TEST_CASE("the volume polynomial equals the mesh volume", "[shapify][smpl]") {
  for (int nb : {3, 10}) {
    const smpl::VolumePolynomial vol(model(), nb);
    nn::Rng rng(nb);
    for (int trial = 0; trial < 3; ++trial) {
      std::vector<double> beta(static_cast<size_t>(nb)), g1(static_cast<size_t>(nb), 0.0), g2(static_cast<size_t>(nb), 0.0);
      for (double& b : beta) b = 1.5 * rng.normal();
      const double v1 = vol.volume(beta.data(), g1.data());
      const double v2 = smpl::body_volume(model(), beta.data(), nb, g2.data());
      CHECK(v1 == Approx(v2).epsilon(1e-10));
      for (int b = 0; b < nb; ++b) CHECK(g1[size_t(b)] == Approx(g2[size_t(b)]).epsilon(1e-8).margin(1e-12));
    }
  }
}

TEST_CASE("pelvis from the projection equations", "[shapify]") {
  const std::vector<double> beta(10, 0.0);
  const Observation o = calibration_frame(beta, RestPose::IPose, 0.2);
  double rel[45 * 3], p[3];
  for (int j = 0; j < 45; ++j)
    for (int c = 0; c < 3; ++c) rel[j * 3 + c] = o.joints45[size_t(j * 3 + c)] - o.joints45[size_t(c)];
  REQUIRE(solve_pelvis(rel, o.coco, o.K, p));
  for (int c = 0; c < 3; ++c) CHECK(p[c] == Approx(o.joints45[size_t(c)]).margin(1e-4));
}

TEST_CASE("SHAPify recovers the shape from a rest-pose frame", "[shapify]") {
  nn::Rng rng(21);
  double with_m = 0, without_m = 0, zero = 0, without_scaled = 0, zero_scaled = 0;
  const int subjects = 4;
  for (int s = 0; s < subjects; ++s) {
    std::vector<double> beta = sample_shape(model(), rng);
    beta.resize(10);
    const RestPose rest = s % 2 ? RestPose::IPose : RestPose::TPose;
    const Observation o = calibration_frame(beta, rest, 0.1 * (s - 1.5));
    ShapifyInput in;
    std::copy(o.coco, o.coco + 51, in.coco);
    in.K = o.K;
    in.rest = rest;
    const ShapifyResult free = shapify(model(), in);
    in.height = smpl::body_height(model(), beta.data(), 10);
    in.weight = smpl::body_weight(model(), beta.data(), 10);
    const ShapifyResult meas = shapify(model(), in);
    const ShapeError em = shape_error(meas.beta, beta), ef = shape_error(free.beta, beta),
                     ez = shape_error(std::vector<double>(10, 0.0), beta);
    std::printf(
        "SHAPify subject %d (%s): vertex error with measurements %.1f mm (max %.1f), without %.1f, zero shape %.1f; "
        "height %.3f / %.3f m, rep %.2f px, %.0f ms\n",
        s, s % 2 ? "I-pose" : "T-pose", em.vertex_mean, em.vertex_max, ef.vertex_mean, ez.vertex_mean, meas.height, in.height,
        meas.loss_rep, meas.seconds * 1e3);
    with_m += em.vertex_mean / subjects;
    without_scaled += ef.scaled_vertex_mean / subjects;
    zero_scaled += ez.scaled_vertex_mean / subjects;
    without_m += ef.vertex_mean / subjects;
    zero += ez.vertex_mean / subjects;
  }
  std::printf(
      "SHAPify mean vertex error: with measurements %.1f mm, without %.1f mm, zero shape %.1f mm; "
      "after a uniform scale: without %.1f mm, zero shape %.1f mm\n",
      with_m, without_m, zero, without_scaled, zero_scaled);
  CHECK(with_m < 10);
  CHECK(without_m > with_m);
  // Without measurements the scale is the population mean's (2D keypoints cannot tell a
  // small near person from a tall far one); the proportions must still beat the zero shape.
  CHECK(without_scaled < zero_scaled);
}

TEST_CASE("SHAPify meets a given height with an unusual weight, and calls a tiny person poor", "[shapify]") {
  nn::Rng rng(5);
  std::vector<double> beta = sample_shape(model(), rng);
  beta.resize(10);
  const Observation o = calibration_frame(beta, RestPose::TPose, 0.2);
  ShapifyInput in;
  std::copy(o.coco, o.coco + 51, in.coco);
  in.K = o.K;
  in.rest = RestPose::TPose;
  in.height = smpl::body_height(model(), beta.data(), 10);
  in.weight = smpl::body_weight(model(), beta.data(), 10) + 40;  // 40 kg more than the body in view
  const ShapifyResult heavy = shapify(model(), in);
  CHECK(heavy.height == Approx(in.height).margin(0.01));
  CHECK(heavy.weight == Approx(in.weight).margin(1.0));
  CHECK_FALSE(heavy.too_small);
  // The same frame shrunk about its first keypoint to a twentieth: a person some 25 px tall.
  for (int k = 1; k < 17; ++k)
    for (int d = 0; d < 2; ++d) in.coco[3 * k + d] = o.coco[d] + 0.05f * (o.coco[3 * k + d] - o.coco[d]);
  const ShapifyResult tiny = shapify(model(), in);
  CHECK(tiny.box_px < 100);
  CHECK(tiny.too_small);
  CHECK(tiny.poor);
  CHECK(tiny.shape() == tiny.fallback_beta);
}

TEST_CASE("SHAPify on the real Pose2Sim rest frames: keypoint error within the verdict or a fall-back", "[shapify][real]") {
  const std::string root = testutil::shared_data();
  if (root.empty()) {
    WARN("SKIPPED: ../shared/data is absent");
    return;
  }
  for (const char* cam : {"cam01", "cam03"}) {
    const std::string dir = root + "/real/pose2sim_balancing/" + cam;
    const Keypoints2D cal = read_keypoints_file(dir + "/calibration_body25b.json");
    ShapifyInput in;
    std::copy(cal.coco, cal.coco + 51, in.coco);
    in.K = read_camera(dir + "/camera.json");
    in.rest = RestPose::Auto;
    in.height = 1.72;
    in.weight = 70;
    const ShapifyResult r = shapify(model(), in);
    ShapifyOptions facing;
    facing.yaw_hypotheses = 1;
    facing.robust_sigma = 0;
    in.rest = RestPose::IPose;
    const ShapifyResult old = shapify(model(), in, facing);
    std::printf(
        "SHAPify %s: keypoint error %.1f px (threshold %.1f px: %s), start yaw %.0f deg, %s, height %.3f m, weight %.1f kg, %.0f ms; "
        "facing-only, plain L1: %.1f px\n",
        cam, r.loss_rep, r.poor_threshold_px, r.poor ? "poor, fall-back" : "ok", r.start_yaw * 180 / M_PI,
        r.rest == RestPose::IPose ? "I-pose" : "T-pose", r.height, r.weight, r.seconds * 1e3, old.loss_rep);
    CHECK((r.loss_rep <= 15 || r.poor));
    CHECK(r.loss_rep < old.loss_rep);
    CHECK(smpl::body_height(model(), r.shape().data(), int(r.shape().size())) == Approx(1.72).margin(0.03));
  }
}

TEST_CASE("the rest frame is picked by the 2D criterion; the fall-back shape has the height", "[shapify]") {
  const std::vector<double> beta(10, 0.0);
  std::vector<Keypoints2D> frames(3);
  for (Keypoints2D& f : frames) {
    const Observation o = calibration_frame(beta, RestPose::IPose, 1.2);
    std::copy(o.coco, o.coco + 51, f.coco);
    f.subject = 0;
  }
  frames[0].coco[13 * 3] += 150;  // a knee out to the side: a leg off the vertical
  frames[2].subject = -1;         // nobody
  CHECK(rest_pose_score(frames[1].coco) < 10);
  CHECK(rest_pose_score(frames[0].coco) > rest_pose_score(frames[1].coco) + 5);
  CHECK(pick_rest_frame(frames) == 1);
  frames[1].coco[16 * 3 + 2] = 0;  // an ankle missing: no candidate
  CHECK(std::isinf(rest_pose_score(frames[1].coco)));
  CHECK(pick_rest_frame(frames) == 0);
  for (double h : {1.5, 1.72, 1.95}) {
    const std::vector<double> b = height_shape(model(), h, 10);
    CHECK(smpl::body_height(model(), b.data(), 10) == Approx(h).margin(1e-5));
  }
  CHECK(height_shape(model(), 0, 10) == std::vector<double>(10, 0.0));
}
