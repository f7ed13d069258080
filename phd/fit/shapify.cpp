// phd/fit/shapify.cpp — SHAPify (shapify.h): the start, the objective's terms, the Adam loop.
#include "phd/fit/shapify.h"

#include <chrono>
#include <cmath>
#include <memory>
#include <stdexcept>
#include <string>

#include "nn/parallel.h"
#include "nn/params.h"
#include "optim/adam.h"
#include "phd/fit/losses.h"
#include "smpl/body_layer.h"
#include "smpl/rotation.h"

namespace phd {

using nn::Shape;
using nn::Tensor;

Shapifier::Shapifier(const smpl::BodyModel& model, const ShapifyOptions& opt)
    : m_(&model), opt_(opt), vol_(model, std::min(opt.shape_dims, model.B)) {
  if (opt.shape_dims <= 0) throw std::invalid_argument("shapify: shape_dims must be positive");
}

namespace {

// The pelvis's start in camera coordinates: depth Z = f * (3D width) / (2D width) of the
// shoulders against the mean shape's (docs/method.md §6), or without both shoulders of the
// hips the same way; x, y from the 2D pelvis (mid-hips) at that depth.
smpl::Vec3 initial_pelvis(const smpl::BodyModel& model, const ShapifyInput& in) {
  const float* kp = in.coco;
  auto seen = [&](int k) { return kp[k * 3 + 2] > 0; };
  auto joint_distance = [&](int a, int b) {
    const std::vector<double> J = model.shaped_joints(nullptr, 0);
    return std::sqrt(std::pow(J[size_t(a * 3)] - J[size_t(b * 3)], 2) + std::pow(J[size_t(a * 3 + 1)] - J[size_t(b * 3 + 1)], 2) +
                     std::pow(J[size_t(a * 3 + 2)] - J[size_t(b * 3 + 2)], 2));
  };
  double Z = 0;
  for (const auto& pair : {std::pair<int, int>{5, 6}, std::pair<int, int>{11, 12}}) {
    if (!seen(pair.first) || !seen(pair.second)) continue;
    const double d2 = std::hypot(kp[pair.first * 3] - kp[pair.second * 3], kp[pair.first * 3 + 1] - kp[pair.second * 3 + 1]);
    if (!(d2 > 1)) continue;
    const double d3 = pair.first == 5 ? smpl::shoulder_width(model, nullptr, 0) : joint_distance(1, 2);  // COCO hips = SMPL hips
    Z = in.K.fx * d3 / d2;
    break;
  }
  if (!(Z > 0)) throw std::invalid_argument("shapify: the calibration frame needs both shoulders or both hips, more than a pixel apart");
  if (!seen(11) && !seen(12)) throw std::invalid_argument("shapify: the calibration frame needs a hip");
  const double xp = seen(11) && seen(12) ? 0.5 * (kp[11 * 3] + kp[12 * 3]) : seen(11) ? kp[11 * 3] : kp[12 * 3];
  const double yp = seen(11) && seen(12) ? 0.5 * (kp[11 * 3 + 1] + kp[12 * 3 + 1]) : seen(11) ? kp[11 * 3 + 1] : kp[12 * 3 + 1];
  return smpl::Vec3((xp - in.K.cx) * Z / in.K.fx, (yp - in.K.cy) * Z / in.K.fy, Z);
}

// The unknowns (shapify.h) on one store, and their optimiser with its per-group rates.
struct ShapifyParams {
  nn::ParamStore<double> ps;
  int pitch, yaw_roll, theta, beta, xy, z;
  std::unique_ptr<optim::Adam<double>> adam;

  ShapifyParams(int nb, const ShapifyInput& in, const smpl::Vec3& pelvis, const ShapifyOptions& opt) {
    pitch = ps.add("pitch", Shape{1, 1});
    yaw_roll = ps.add("yaw_roll", Shape{1, 2});
    theta = ps.add("theta", Shape{1, smpl::kJoints - 1, 3});
    beta = ps.add("beta", Shape{1, nb});
    xy = ps.add("p_xy", Shape{1, 2});
    z = ps.add("p_z", Shape{1, 1});
    ps.allocate();
    (in.rest == RestPose::TPose ? t_pose : i_pose)(ps.get(theta).data);
    for (int c = 0; c < 2; ++c) ps.get(xy).data[c] = pelvis[c];
    ps.get(z).data[0] = pelvis[2];
    adam = std::make_unique<optim::Adam<double>>(ps, optim::AdamConfig{});
    adam->add_group({beta}, opt.lr_beta);
    adam->add_group({pitch}, opt.lr_pitch);
    adam->add_group({z}, opt.lr_depth);
    adam->add_group({yaw_roll}, opt.lr_roll_yaw);
    adam->add_group({theta}, opt.lr_pose);
    adam->add_group({xy}, opt.lr_xy);
  }
};

// The objective's constants: the keypoints and their confidences normalised to sum 1, the
// root's reference rotation and the camera, the measurements and the lambdas.
struct Objective {
  double obs[smpl::kCocoKeypoints * 2], wk[smpl::kCocoKeypoints], R0[9], K4[4], target_hw[2], lam_hw[2], lam_beta;

  Objective(const smpl::BodyModel& model, const ShapifyInput& in, const ShapifyOptions& opt) {
    const bool measured = in.height > 0 && in.weight > 0;
    const double* lam = measured ? opt.with_measurements : opt.without_measurements;
    lam_beta = lam[0];
    lam_hw[0] = lam[1];
    lam_hw[1] = lam[2];
    target_hw[0] = in.height > 0 ? in.height : model.mean_height;
    target_hw[1] = in.weight > 0 ? in.weight : model.mean_weight;
    const float* kp = in.coco;
    double csum = 0;
    for (int k = 0; k < smpl::kCocoKeypoints; ++k) {
      obs[k * 2] = kp[k * 3];
      obs[k * 2 + 1] = kp[k * 3 + 1];
      const double c = std::isfinite(kp[k * 3 + 2]) && kp[k * 3 + 2] > 0 ? kp[k * 3 + 2] : 0.0;
      wk[k] = c;
      csum += c;
    }
    for (double& x : wk) x /= csum;
    const smpl::Mat3 R = facing_camera();
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) R0[r * 3 + c] = R(r, c);
    const double K[4] = {in.K.fx, in.K.fy, in.K.cx, in.K.cy};
    std::copy(K, K + 4, K4);
  }
};

// The objective's terms for the current parameters: rep the reprojection term, lb
// lambda_beta |beta|^2, hw (H, W), lhw the two measurement terms, total their sum.
struct Terms {
  Tensor<double> rep, lb, hw, lhw, total;
};

Terms objective(nn::Tape<double>& tp, const smpl::BodyModel& model, const smpl::BodyLayer<double>& layer, const smpl::VolumePolynomial& vol,
                const ShapifyParams& prm, const Objective& o) {
  const double zero3[3] = {0, 0, 0};
  tp.reset();
  const nn::ParamStore<double>& ps = prm.ps;
  const Tensor<double> delta = nn::concat(tp, {ps.get(prm.pitch), ps.get(prm.yaw_roll)}, 1);
  const Tensor<double> pose = nn::concat(tp, {tp.constant(Shape{1, 1, 3}, zero3), ps.get(prm.theta)}, 1);
  const Tensor<double> beta = ps.get(prm.beta);
  const Tensor<double> p = nn::concat(tp, {ps.get(prm.xy), ps.get(prm.z)}, 1);
  const Tensor<double> X = place_in_camera(tp, layer.joints45(tp, beta, pose), 0, delta, tp.constant(Shape{1, 3, 3}, o.R0), p);
  const Tensor<double> uv = project_points(tp, coco_rows(tp, X), tp.constant(Shape{1, 4}, o.K4));
  Terms t;
  t.rep = keypoint_l1(tp, uv, tp.constant(Shape{1, smpl::kCocoKeypoints, 2}, o.obs), tp.constant(Shape{1, smpl::kCocoKeypoints, 1}, o.wk));
  t.lb = nn::scale(tp, nn::sum_all(tp, nn::square(tp, beta)), o.lam_beta);
  t.hw = height_weight(tp, model, vol, beta);
  t.lhw = nn::mul(tp, nn::abs(tp, nn::sub(tp, t.hw, tp.constant(Shape{1, 2}, o.target_hw))), tp.constant(Shape{1, 2}, o.lam_hw));
  t.total = nn::add(tp, nn::add(tp, t.rep, t.lb), nn::sum_all(tp, t.lhw));
  return t;
}

}  // namespace

ShapifyResult Shapifier::run(const ShapifyInput& in) const {
  const auto t0 = std::chrono::steady_clock::now();
  // One frame: every loop is small, and splitting them over threads costs more than it
  // saves (measured: 14 ms on one thread, 38 ms or more on two). Results do not depend on it.
  const nn::ThreadLimit one_thread(1);
  const smpl::BodyModel& model = *m_;
  const int nb = vol_.nbeta();
  if (!(in.K.fx > 0) || !(in.K.fy > 0)) throw std::invalid_argument("shapify: the focal length must be positive");
  if (in.height < 0 || in.weight < 0 || !std::isfinite(in.height) || !std::isfinite(in.weight))
    throw std::invalid_argument("shapify: height and weight must be positive (or 0: unknown)");
  ShapifyParams prm(nb, in, initial_pelvis(model, in), opt_);
  const Objective obj(model, in, opt_);
  const smpl::BodyLayer<double> layer(model);
  nn::Tape<double> tp;
  for (int it = 0; it < opt_.iterations; ++it) {
    const double t = opt_.iterations > 1 ? double(it) / double(opt_.iterations - 1) : 0.0;
    prm.adam->lr_scale = opt_.lr_final + (1 - opt_.lr_final) * 0.5 * (1 + std::cos(M_PI * t));
    const Terms terms = objective(tp, model, layer, vol_, prm, obj);
    prm.adam->zero_grad();
    tp.backward(terms.total);
    prm.adam->step();
  }
  const Terms terms = objective(tp, model, layer, vol_, prm, obj);

  ShapifyResult res;
  res.loss_rep = terms.rep.item();
  res.loss_beta = terms.lb.item();
  res.loss_height = terms.lhw.data[0];
  res.loss_weight = terms.lhw.data[1];
  res.height = terms.hw.data[0];
  res.weight = terms.hw.data[1];
  const nn::ParamStore<double>& ps = prm.ps;
  const Tensor<double> beta = ps.get(prm.beta);
  res.beta.assign(beta.data, beta.data + nb);
  const double* d = ps.get(prm.pitch).data;
  const double* yr = ps.get(prm.yaw_roll).data;
  const smpl::Mat3 R = smpl::axis_angle_to_matrix(smpl::Vec3(d[0], yr[0], yr[1])) * facing_camera();
  const smpl::Vec3 phi = smpl::matrix_to_axis_angle(R);
  for (int c = 0; c < 3; ++c) res.pose[c] = phi[c];
  std::copy(ps.get(prm.theta).data, ps.get(prm.theta).data + smpl::kThetaDims, res.pose + 3);
  const std::vector<double> J = model.shaped_joints(res.beta.data(), nb);
  const double* pp[3] = {ps.get(prm.xy).data, ps.get(prm.xy).data + 1, ps.get(prm.z).data};
  for (int c = 0; c < 3; ++c) res.transl[c] = *pp[c] - J[size_t(c)];
  res.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return res;
}

}  // namespace phd
