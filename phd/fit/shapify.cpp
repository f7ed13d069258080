#include "phd/fit/shapify.h"

#include <chrono>
#include <cmath>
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

ShapifyResult Shapifier::run(const ShapifyInput& in) const {
  const auto t0 = std::chrono::steady_clock::now();
  // One frame: every loop is small, and splitting them over threads costs more than it
  // saves (measured: 14 ms on one thread, 38 ms or more on two). Results do not depend on it.
  const nn::ThreadLimit one_thread(1);
  const smpl::BodyModel& model = *m_;
  const ShapifyOptions& opt = opt_;
  const int nb = vol_.nbeta();
  if (!(in.K.fx > 0) || !(in.K.fy > 0)) throw std::invalid_argument("shapify: the focal length must be positive");
  if (in.height < 0 || in.weight < 0 || !std::isfinite(in.height) || !std::isfinite(in.weight))
    throw std::invalid_argument("shapify: height and weight must be positive (or 0: unknown)");
  const float* kp = in.coco;
  auto seen = [&](int k) { return kp[k * 3 + 2] > 0; };
  // Depth from the 2D shoulder width against the mean shape's (docs/method.md §6); without
  // both shoulders, from the hips' width the same way.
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

  nn::ParamStore<double> ps;
  const int id_pitch = ps.add("pitch", Shape{1, 1});
  const int id_yawroll = ps.add("yaw_roll", Shape{1, 2});
  const int id_theta = ps.add("theta", Shape{1, 23, 3});
  const int id_beta = ps.add("beta", Shape{1, nb});
  const int id_xy = ps.add("p_xy", Shape{1, 2});
  const int id_z = ps.add("p_z", Shape{1, 1});
  ps.allocate();
  double theta0[69];
  (in.rest == RestPose::TPose ? t_pose : i_pose)(theta0);
  std::copy(theta0, theta0 + 69, ps.get(id_theta).data);
  ps.get(id_xy).data[0] = (xp - in.K.cx) * Z / in.K.fx;
  ps.get(id_xy).data[1] = (yp - in.K.cy) * Z / in.K.fy;
  ps.get(id_z).data[0] = Z;

  optim::AdamConfig cfg;
  optim::Adam<double> adam(ps, cfg);
  adam.add_group({id_beta}, opt.lr_beta);
  adam.add_group({id_pitch}, opt.lr_pitch);
  adam.add_group({id_z}, opt.lr_depth);
  adam.add_group({id_yawroll}, opt.lr_roll_yaw);
  adam.add_group({id_theta}, opt.lr_pose);
  adam.add_group({id_xy}, opt.lr_xy);

  const bool measured = in.height > 0 && in.weight > 0;
  const double* lam = measured ? opt.with_measurements : opt.without_measurements;
  const double h = in.height > 0 ? in.height : model.mean_height;
  const double w = in.weight > 0 ? in.weight : model.mean_weight;

  double obs[34], wk[17], csum = 0;
  for (int k = 0; k < 17; ++k) {
    obs[k * 2] = kp[k * 3];
    obs[k * 2 + 1] = kp[k * 3 + 1];
    const double c = std::isfinite(kp[k * 3 + 2]) && kp[k * 3 + 2] > 0 ? kp[k * 3 + 2] : 0.0;
    wk[k] = c;
    csum += c;
  }
  for (double& x : wk) x /= csum;
  const smpl::Mat3 R0 = facing_camera();
  double R0d[9];
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) R0d[r * 3 + c] = R0(r, c);
  const double K4[4] = {in.K.fx, in.K.fy, in.K.cx, in.K.cy};
  const double target_hw[2] = {h, w}, lam_hw[2] = {lam[1], lam[2]};
  const double zero3[3] = {0, 0, 0};

  const smpl::BodyLayer<double> layer(model);
  nn::Tape<double> tp;
  ShapifyResult res;
  auto evaluate = [&](bool train) {
    tp.reset();
    const Tensor<double> delta = nn::concat(tp, {ps.get(id_pitch), ps.get(id_yawroll)}, 1);
    const Tensor<double> pose = nn::concat(tp, {tp.constant(Shape{1, 1, 3}, zero3), ps.get(id_theta)}, 1);
    const Tensor<double> beta = ps.get(id_beta);
    const Tensor<double> p = nn::concat(tp, {ps.get(id_xy), ps.get(id_z)}, 1);
    const Tensor<double> X = place_in_camera(tp, layer.joints45(tp, beta, pose), 0, delta, tp.constant(Shape{1, 3, 3}, R0d), p);
    const Tensor<double> uv = project_points(tp, coco_rows(tp, X), tp.constant(Shape{1, 4}, K4));
    const Tensor<double> rep = keypoint_l1(tp, uv, tp.constant(Shape{1, 17, 2}, obs), tp.constant(Shape{1, 17, 1}, wk));
    const Tensor<double> lb = nn::scale(tp, nn::sum_all(tp, nn::square(tp, beta)), lam[0]);
    const Tensor<double> hw = height_weight(tp, model, vol_, beta);
    const Tensor<double> lhw = nn::mul(tp, nn::abs(tp, nn::sub(tp, hw, tp.constant(Shape{1, 2}, target_hw))),
                                       tp.constant(Shape{1, 2}, lam_hw));
    const Tensor<double> loss = nn::add(tp, nn::add(tp, rep, lb), nn::sum_all(tp, lhw));
    if (train) {
      adam.zero_grad();
      tp.backward(loss);
      adam.step();
    } else {
      res.loss_rep = rep.item();
      res.loss_beta = lb.item();
      res.loss_height = lhw.data[0];
      res.loss_weight = lhw.data[1];
      res.height = hw.data[0];
      res.weight = hw.data[1];
    }
  };
  for (int it = 0; it < opt.iterations; ++it) {
    const double t = opt.iterations > 1 ? double(it) / double(opt.iterations - 1) : 0.0;
    adam.lr_scale = opt.lr_final + (1 - opt.lr_final) * 0.5 * (1 + std::cos(M_PI * t));
    evaluate(true);
  }
  evaluate(false);

  const Tensor<double> beta = ps.get(id_beta);
  res.beta.assign(beta.data, beta.data + nb);
  const double* d = ps.get(id_pitch).data;
  const double* yr = ps.get(id_yawroll).data;
  const smpl::Mat3 R = smpl::axis_angle_to_matrix(smpl::Vec3(d[0], yr[0], yr[1])) * R0;
  const smpl::Vec3 phi = smpl::matrix_to_axis_angle(R);
  for (int c = 0; c < 3; ++c) res.pose[c] = phi[c];
  std::copy(ps.get(id_theta).data, ps.get(id_theta).data + 69, res.pose + 3);
  const std::vector<double> J = model.shaped_joints(res.beta.data(), nb);
  const double* pp[3] = {ps.get(id_xy).data, ps.get(id_xy).data + 1, ps.get(id_z).data};
  for (int c = 0; c < 3; ++c) res.transl[c] = *pp[c] - J[size_t(c)];
  res.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return res;
}

}  // namespace phd
