// phd/fit/shapify.cpp — SHAPify (shapify.h): the starts, the objective's terms, the Adam loop per
// start, the height-scaled fall-back shape and the rest-frame pick.
#include "phd/fit/shapify.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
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

// Every input check (the messages start "shapify: "; tools/app strips the prefix).
void check_input(const ShapifyInput& in) {
  if (!(in.K.fx > 0) || !(in.K.fy > 0)) throw std::invalid_argument("shapify: the focal length must be positive");
  if (in.height < 0 || in.weight < 0 || !std::isfinite(in.height) || !std::isfinite(in.weight))
    throw std::invalid_argument("shapify: height and weight must be positive (or 0: unknown)");
  const float* kp = in.coco;
  auto seen = [&](int k) { return kp[k * 3 + 2] > 0; };
  auto apart = [&](int a, int b) { return seen(a) && seen(b) && std::hypot(kp[a * 3] - kp[b * 3], kp[a * 3 + 1] - kp[b * 3 + 1]) > 1; };
  if (!apart(5, 6) && !apart(11, 12))
    throw std::invalid_argument("shapify: the calibration frame needs both shoulders or both hips, more than a pixel apart");
  if (!seen(11) && !seen(12)) throw std::invalid_argument("shapify: the calibration frame needs a hip");
}

// One start of the fit: the rest pose and the yaw about the camera's vertical axis.
struct Start {
  RestPose rest;
  double yaw;
  smpl::Mat3 rotation() const { return smpl::axis_rotation('Y', yaw) * facing_camera(); }
};

std::vector<Start> starts(RestPose rest, int yaws) {
  std::vector<Start> out;
  const int n = std::max(yaws, 1);
  for (const RestPose r : {RestPose::TPose, RestPose::IPose})
    if (rest == RestPose::Auto || rest == r)
      for (int h = 0; h < n; ++h) out.push_back({r, 2 * M_PI * h / n});
  return out;
}

void rest_theta(RestPose rest, double* theta) { (rest == RestPose::IPose ? i_pose : t_pose)(theta); }

// The pelvis's start in camera coordinates (docs/method.md §6): solve_pelvis with the mean
// shape's rest-pose joints turned by the start's rotation; 5 m ahead if that fails or lands
// behind the camera.
smpl::Vec3 initial_pelvis(const smpl::BodyLayer<double>& layer, int nb, const ShapifyInput& in, const Start& st, double sigma_px) {
  nn::Tape<double> tp;
  nn::NoGrad<double> ng(tp);
  std::vector<double> pose(smpl::kPoseDims, 0.0);
  rest_theta(st.rest, pose.data() + 3);
  const Tensor<double> J = layer.joints45(tp, tp.zeros(Shape{1, nb}), tp.constant(Shape{1, smpl::kJoints, 3}, pose.data()));
  const smpl::Mat3 R = st.rotation();
  double rel[smpl::kJoints45 * 3];
  for (int j = 0; j < smpl::kJoints45; ++j) {
    const smpl::Vec3 r = R * smpl::Vec3(J.data[j * 3] - J.data[0], J.data[j * 3 + 1] - J.data[1], J.data[j * 3 + 2] - J.data[2]);
    for (int c = 0; c < 3; ++c) rel[j * 3 + c] = r[c];
  }
  double p[3] = {0, 0, 5};
  if (!solve_pelvis(rel, in.coco, in.K, p, sigma_px) || !(p[2] > 0.1)) p[0] = p[1] = 0, p[2] = 5;
  return smpl::Vec3(p[0], p[1], p[2]);
}

// The unknowns (shapify.h) on one store, and their optimiser with its per-group rates.
struct ShapifyParams {
  nn::ParamStore<double> ps;
  int pitch, yaw, roll, theta, beta, xy, z;
  std::unique_ptr<optim::Adam<double>> adam;

  ShapifyParams(int nb, RestPose rest, const smpl::Vec3& pelvis, const ShapifyOptions& opt) {
    pitch = ps.add("pitch", Shape{1, 1});
    yaw = ps.add("yaw", Shape{1, 1});
    roll = ps.add("roll", Shape{1, 1});
    theta = ps.add("theta", Shape{1, smpl::kJoints - 1, 3});
    beta = ps.add("beta", Shape{1, nb});
    xy = ps.add("p_xy", Shape{1, 2});
    z = ps.add("p_z", Shape{1, 1});
    ps.allocate();
    rest_theta(rest, ps.get(theta).data);
    for (int c = 0; c < 2; ++c) ps.get(xy).data[c] = pelvis[c];
    ps.get(z).data[0] = pelvis[2];
    adam = std::make_unique<optim::Adam<double>>(ps, optim::AdamConfig{});
    adam->add_group({beta}, opt.lr_beta);
    adam->add_group({pitch}, opt.lr_pitch);
    adam->add_group({z}, opt.lr_depth);
    adam->add_group({yaw}, opt.lr_yaw);
    adam->add_group({roll}, opt.lr_roll);
    adam->add_group({theta}, opt.lr_pose);
    adam->add_group({xy}, opt.lr_xy);
  }
};

// The objective's constants: the keypoints and their confidences normalised to sum 1, the
// robust scale, the start's reference rotation and the camera, the measurements and lambdas.
struct Objective {
  double obs[smpl::kCocoKeypoints * 2], wk[smpl::kCocoKeypoints], R0[9], K4[4], target_hw[2], lam_hw[2], lam_beta;
  double box_side = 0, sigma_px = 0, inv_sigma = 0;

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
    box_side = robust_sigma_px(in.coco, in.K, 1.0);
    sigma_px = opt.robust_sigma * box_side;
    inv_sigma = sigma_px > 0 ? 1 / sigma_px : 0;
    const double K[4] = {in.K.fx, in.K.fy, in.K.cx, in.K.cy};
    std::copy(K, K + 4, K4);
  }
  void set_start(const Start& st) {
    const smpl::Mat3 R = st.rotation();
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) R0[r * 3 + c] = R(r, c);
  }
  // The plain keypoint error (px) of the pixels uv [17 * 2].
  double keypoint_error(const double* uv) const {
    double e = 0;
    for (int k = 0; k < smpl::kCocoKeypoints; ++k)
      if (wk[k] > 0) e += wk[k] * (std::fabs(uv[k * 2] - obs[k * 2]) + std::fabs(uv[k * 2 + 1] - obs[k * 2 + 1]));
    return e;
  }
};

// The objective's terms for the current parameters: uv the keypoints' pixels, rep the
// keypoint term as optimised, lb lambda_beta |beta|^2, hw (H, W), lhw the two measurement
// terms, total their sum.
struct Terms {
  Tensor<double> uv, rep, lb, hw, lhw, total;
};

Terms objective(nn::Tape<double>& tp, const smpl::BodyModel& model, const smpl::BodyLayer<double>& layer, const smpl::VolumePolynomial& vol,
                const ShapifyParams& prm, const Objective& o) {
  const double zero3[3] = {0, 0, 0};
  tp.reset();
  const nn::ParamStore<double>& ps = prm.ps;
  const Tensor<double> delta = nn::concat(tp, {ps.get(prm.pitch), ps.get(prm.yaw), ps.get(prm.roll)}, 1);
  const Tensor<double> pose = nn::concat(tp, {tp.constant(Shape{1, 1, 3}, zero3), ps.get(prm.theta)}, 1);
  const Tensor<double> beta = ps.get(prm.beta);
  const Tensor<double> p = nn::concat(tp, {ps.get(prm.xy), ps.get(prm.z)}, 1);
  const Tensor<double> X = place_in_camera(tp, layer.joints45(tp, beta, pose), 0, delta, tp.constant(Shape{1, 3, 3}, o.R0), p);
  Terms t;
  t.uv = project_points(tp, coco_rows(tp, X), tp.constant(Shape{1, 4}, o.K4));
  const Tensor<double> obs = tp.constant(Shape{1, smpl::kCocoKeypoints, 2}, o.obs);
  t.rep = o.inv_sigma > 0
              ? keypoint_robust(tp, t.uv, obs, tp.constant(Shape{1, smpl::kCocoKeypoints}, o.wk), tp.constant(Shape{1, 1}, &o.inv_sigma))
              : keypoint_l1(tp, t.uv, obs, tp.constant(Shape{1, smpl::kCocoKeypoints, 1}, o.wk));
  t.lb = nn::scale(tp, nn::sum_all(tp, nn::square(tp, beta)), o.lam_beta);
  t.hw = height_weight(tp, model, vol, beta);
  t.lhw = nn::mul(tp, nn::abs(tp, nn::sub(tp, t.hw, tp.constant(Shape{1, 2}, o.target_hw))), tp.constant(Shape{1, 2}, o.lam_hw));
  t.total = nn::add(tp, nn::add(tp, t.rep, t.lb), nn::sum_all(tp, t.lhw));
  return t;
}

// One start's fit to the end: its parameters and final objective.
struct StartFit {
  std::unique_ptr<ShapifyParams> prm;
  double total = 0;
};

StartFit fit_start(const smpl::BodyModel& model, const smpl::BodyLayer<double>& layer, const smpl::VolumePolynomial& vol,
                   const ShapifyInput& in, const ShapifyOptions& opt, Objective& obj, const Start& st) {
  obj.set_start(st);
  StartFit f;
  f.prm = std::make_unique<ShapifyParams>(vol.nbeta(), st.rest, initial_pelvis(layer, vol.nbeta(), in, st, obj.sigma_px), opt);
  nn::Tape<double> tp;
  for (int it = 0; it < opt.iterations; ++it) {
    const double t = opt.iterations > 1 ? double(it) / double(opt.iterations - 1) : 0.0;
    f.prm->adam->lr_scale = optim::cosine_decay(t, opt.lr_final);
    const Terms terms = objective(tp, model, layer, vol, *f.prm, obj);
    f.prm->adam->zero_grad();
    tp.backward(terms.total);
    f.prm->adam->step();
  }
  f.total = objective(tp, model, layer, vol, *f.prm, obj).total.item();
  return f;
}

// The 2D angle (degrees) between the segment a -> b of kp and the direction (dx, dy).
double segment_angle(const float* kp, int a, int b, double dx, double dy) {
  const double ux = kp[b * 3] - kp[a * 3], uy = kp[b * 3 + 1] - kp[a * 3 + 1];
  const double n = std::hypot(ux, uy);
  if (!(n > 0)) return 90;
  return std::acos(std::clamp((ux * dx + uy * dy) / n, -1.0, 1.0)) * 180 / M_PI;
}

}  // namespace

ShapifyResult Shapifier::run(const ShapifyInput& in) const {
  const auto t0 = std::chrono::steady_clock::now();
  // One frame: every loop is small, and splitting them over threads costs more than it
  // saves (measured: 14 ms on one thread, 38 ms or more on two). Results do not depend on it.
  const nn::ThreadLimit one_thread(1);
  const smpl::BodyModel& model = *m_;
  const int nb = vol_.nbeta();
  check_input(in);
  Objective obj(model, in, opt_);
  const smpl::BodyLayer<double> layer(model);
  StartFit best;
  Start best_start{};
  for (const Start& st : starts(in.rest, opt_.yaw_hypotheses)) {
    StartFit f = fit_start(model, layer, vol_, in, opt_, obj, st);
    if (!best.prm || f.total < best.total) best = std::move(f), best_start = st;
  }
  obj.set_start(best_start);
  nn::Tape<double> tp;
  const ShapifyParams& prm = *best.prm;
  const Terms terms = objective(tp, model, layer, vol_, prm, obj);

  ShapifyResult res;
  res.loss_rep = obj.keypoint_error(terms.uv.data);
  res.loss_beta = terms.lb.item();
  res.loss_height = terms.lhw.data[0];
  res.loss_weight = terms.lhw.data[1];
  res.height = terms.hw.data[0];
  res.weight = terms.hw.data[1];
  res.start_yaw = best_start.yaw;
  res.rest = best_start.rest;
  const nn::ParamStore<double>& ps = prm.ps;
  const Tensor<double> beta = ps.get(prm.beta);
  res.beta.assign(beta.data, beta.data + nb);
  const smpl::Vec3 delta(ps.get(prm.pitch).data[0], ps.get(prm.yaw).data[0], ps.get(prm.roll).data[0]);
  const smpl::Vec3 phi = smpl::matrix_to_axis_angle(smpl::axis_angle_to_matrix(delta) * best_start.rotation());
  for (int c = 0; c < 3; ++c) res.pose[c] = phi[c];
  std::copy(ps.get(prm.theta).data, ps.get(prm.theta).data + smpl::kThetaDims, res.pose + 3);
  const std::vector<double> J = model.shaped_joints(res.beta.data(), nb);
  const double* pp[3] = {ps.get(prm.xy).data, ps.get(prm.xy).data + 1, ps.get(prm.z).data};
  for (int c = 0; c < 3; ++c) res.transl[c] = *pp[c] - J[size_t(c)];
  res.poor_threshold_px = opt_.poor_share * obj.box_side;
  res.box_px = obj.box_side;
  res.too_small = !(obj.box_side >= opt_.min_box_px);
  res.poor = !(res.loss_rep <= res.poor_threshold_px) || res.too_small;
  res.fallback_beta = height_shape(model, in.height, nb);
  res.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return res;
}

std::vector<double> height_shape(const smpl::BodyModel& model, double height, int dims) {
  std::vector<double> beta(size_t(std::max(dims, 0)), 0.0), g(beta.size(), 0.0), gt(beta.size(), 0.0);
  if (!(height > 0) || beta.empty()) return beta;
  smpl::body_height(model, beta.data(), dims, g.data());
  double gn = 0;
  for (const double x : g) gn += x * x;
  gn = std::sqrt(gn);
  if (!(gn > 0)) return beta;
  // H is nearly linear along g: Newton converges in a few steps; 20 bound the loop.
  double t = 0;
  for (int it = 0; it < 20; ++it) {
    for (size_t k = 0; k < beta.size(); ++k) beta[k] = t * g[k] / gn;
    std::fill(gt.begin(), gt.end(), 0.0);
    const double H = smpl::body_height(model, beta.data(), dims, gt.data());
    double slope = 0;
    for (size_t k = 0; k < beta.size(); ++k) slope += gt[k] * g[k] / gn;
    if (std::fabs(H - height) < 1e-7 || !(std::fabs(slope) > 1e-9)) break;
    t -= (H - height) / slope;
  }
  return beta;
}

double rest_pose_score(const float coco[smpl::kCocoKeypoints * 3]) {
  for (int k = 5; k <= 16; ++k)
    if (!(coco[k * 3 + 2] >= 0.3f) || !std::isfinite(coco[k * 3]) || !std::isfinite(coco[k * 3 + 1]))
      return std::numeric_limits<double>::infinity();
  // The torso: mid-shoulders -> mid-hips (as a two-point keypoint list) against the image's down (+v).
  float mid[6] = {0, 0, 1, 0, 0, 1};
  for (int c = 0; c < 2; ++c) {
    mid[c] = 0.5f * (coco[5 * 3 + c] + coco[6 * 3 + c]);
    mid[3 + c] = 0.5f * (coco[11 * 3 + c] + coco[12 * 3 + c]);
  }
  double sum = segment_angle(mid, 0, 1, 0, 1);
  for (const auto& leg : {std::pair<int, int>{11, 13}, {13, 15}, {12, 14}, {14, 16}})
    sum += segment_angle(coco, leg.first, leg.second, 0, 1);
  for (const auto& arm : {std::pair<int, int>{5, 7}, {7, 9}, {6, 8}, {8, 10}}) {
    const double down = segment_angle(coco, arm.first, arm.second, 0, 1);
    const double level = std::min(segment_angle(coco, arm.first, arm.second, 1, 0), segment_angle(coco, arm.first, arm.second, -1, 0));
    sum += std::min(down, level);
  }
  return sum / 9;
}

int pick_rest_frame(const std::vector<Keypoints2D>& frames) {
  int best = -1;
  double best_score = std::numeric_limits<double>::infinity();
  for (size_t i = 0; i < frames.size(); ++i) {
    if (frames[i].subject < 0) continue;
    const double s = rest_pose_score(frames[i].coco);
    if (s < best_score) best_score = s, best = int(i);
  }
  return best;
}

}  // namespace phd
