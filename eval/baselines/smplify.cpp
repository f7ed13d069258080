#include "eval/baselines/smplify.h"

#include <chrono>
#include <cmath>
#include <stdexcept>

#include "nn/params.h"
#include "optim/adam.h"
#include "phd/fit/losses.h"
#include "smpl/rotation.h"

namespace phd {

using nn::Shape;
using nn::Tensor;

// Which theta component bends elbows and knees in OUR model. The rest pose stands Y up,
// facing +Z, the subject's left at +X, and every joint's rest frame is the world's (the
// kinematic chain composes the relative rotations with the rest offsets), so:
//  - knees (joints 4, 5): the shin hangs along -Y; a rotation +a about X takes (0, -1, 0)
//    to (0, -cos a, -sin a), the foot backwards (-Z): natural flexion is +x, so the
//    penalty is exp(-theta_x). The pose dataset agrees: the knees' x component is
//    positive in 99-100 % of the training frames (mean +0.64 rad).
//  - elbows (joints 18, 19): in the T-pose the left forearm points along +X; a rotation
//    +a about Y takes (1, 0, 0) to (cos a, 0, -sin a), the hand backwards, so natural
//    flexion is -y for the left elbow (exp(+theta_y)) and, mirrored, +y for the right
//    one (exp(-theta_y)). The dataset: left elbow y < 0 in 100 % of the frames (mean
//    -0.89 rad), right elbow y > 0 in 100 % (the retargeted elbows also carry a smaller
//    z component, +-0.47 rad on average, which SMPLify's prior leaves free, as here).
// These are SMPL's own components and signs (SPIN's angle_prior: pose[55], pose[58],
// pose[12], pose[15] of the 72-vector with signs +1, -1, -1, -1); tests/eval/test_smplify.cpp
// checks the directions on the model's joints.
const int SmplifyFitter::kBendIndex[4] = {(18 - 1) * 3 + 1, (19 - 1) * 3 + 1, (4 - 1) * 3 + 0, (5 - 1) * 3 + 0};
const float SmplifyFitter::kBendSign[4] = {1.f, -1.f, -1.f, -1.f};

namespace {

using clock_type = std::chrono::steady_clock;

bool torso(int k) { return k == 5 || k == 6 || k == 11 || k == 12; }  // COCO shoulders and hips

}  // namespace

SmplifyFitter::SmplifyFitter(const smpl::BodyModel& model, const Gmm& gmm, std::vector<double> beta, SmplifyOptions opt)
    : m_(&model), gmm_(&gmm), beta_(std::move(beta)), opt_(opt), layer_(model) {
  if (beta_.empty() || int(beta_.size()) > model.B)
    throw std::invalid_argument("SmplifyFitter: beta must have 1 .. " + std::to_string(model.B) + " components");
  if (gmm.D != 69 || gmm.precisions().empty()) throw std::invalid_argument("SmplifyFitter: the mixture must be a finalized one over 69 values");
  if (opt_.camera_iterations < 0 || opt_.body_iterations < 0 || opt_.batch < 1 || !(opt_.sigma > 0))
    throw std::invalid_argument("SmplifyFitter: bad iteration, batch or sigma settings");
}

std::vector<FrameFit> SmplifyFitter::fit(const std::vector<FrameInput>& frames, FitTiming* timing_out,
                                         const std::function<void(int, int)>& progress) const {
  const auto t0 = clock_type::now();
  std::vector<FrameFit> out(frames.size());
  std::vector<int> good;
  for (size_t i = 0; i < frames.size(); ++i)
    if (has_usable_keypoints(frames[i])) good.push_back(int(i));
  for (size_t b = 0; b < good.size(); b += size_t(opt_.batch)) {
    const std::vector<int> idx(good.begin() + long(b), good.begin() + long(std::min(good.size(), b + size_t(opt_.batch))));
    fit_batch(frames, idx, out);
    if (progress) progress(int(b + idx.size()), int(good.size()));
  }
  if (timing_out) {
    *timing_out = FitTiming{};
    timing_out->frames = int(good.size());
    timing_out->total = std::chrono::duration<double>(clock_type::now() - t0).count();
  }
  return out;
}

smpl::Mat3 SmplifyFitter::upright(const double theta69[69]) const {
  const int nb = int(beta_.size());
  std::vector<double> pose(72, 0.0);
  std::copy(theta69, theta69 + 69, pose.begin() + 3);
  const smpl::BodyLayer<double> layer(*m_);
  nn::Tape<double> tp(size_t(1) << 20);
  nn::NoGrad<double> ng(tp);
  const Tensor<double> J = layer.joints24(tp, tp.constant(Shape{1, nb}, beta_.data()), tp.constant(Shape{1, 24, 3}, pose.data()));
  auto at = [&](int j) { return smpl::Vec3(J.data[j * 3], J.data[j * 3 + 1], J.data[j * 3 + 2]); };
  // Body axes: up = hips' midpoint -> shoulders' midpoint, left = right -> left (hips and
  // shoulders), front = left x up. In the rest pose they are +Y, +X and +Z.
  const smpl::Vec3 up = (0.5 * (at(16) + at(17)) - 0.5 * (at(1) + at(2))).normalized();
  smpl::Vec3 left = at(1) - at(2) + at(16) - at(17);
  left = (left - left.dot(up) * up).normalized();
  smpl::Mat3 B;
  B.col(0) = left;
  B.col(1) = up;
  B.col(2) = left.cross(up);
  if (!B.allFinite()) return smpl::Mat3::Identity();
  return B.transpose();  // takes the body's axes to the model's rest axes
}

void SmplifyFitter::fit_batch(const std::vector<FrameInput>& frames, const std::vector<int>& idx, std::vector<FrameFit>& out) const {
  const smpl::BodyModel& m = *m_;
  const int nb = int(beta_.size());
  const std::vector<double> J0 = m.shaped_joints(beta_.data(), nb);
  // Rows of the batch: each frame once with a given init, else twice, facing the camera
  // and turned a half turn about the camera's vertical axis (SMPLify's two orientations).
  const bool both = opt_.try_both_orientations && opt_.init != SmplifyInit::Given;
  const int F = int(idx.size()), per = both ? 2 : 1, N = F * per;
  std::vector<double> theta0(69, 0.0);
  if (opt_.init == SmplifyInit::GmmMean)
    for (int k = 0; k < 69; ++k) theta0[size_t(k)] = gmm_->means[size_t(gmm_->heaviest() * 69 + k)];
  smpl::Mat3 R_front = facing_camera() * upright(theta0.data()), R_back = R_front;
  R_back.row(0) *= -1;  // diag(-1, 1, -1) R_front: a half turn about the camera's y axis
  R_back.row(2) *= -1;

  nn::ParamStore<float> ps;
  const int id_delta = ps.add("delta", Shape{N, 3});
  const int id_theta = ps.add("theta", Shape{N, 23, 3});
  const int id_p = ps.add("p", Shape{N, 3});
  ps.allocate();

  // Per row constants.
  std::vector<float> Rref(size_t(N) * 9), K4(size_t(N) * 4), obs(size_t(N) * 34), conf(size_t(N) * 17), scale(static_cast<size_t>(N)),
      kappa(static_cast<size_t>(N)), z0(static_cast<size_t>(N));
  std::vector<float> w_cam(size_t(N) * 34), w_body(size_t(N) * 34), s_res(size_t(N) * 34), sign(size_t(N) * 4);
  std::vector<int> bend_rows(size_t(N) * 4);
  std::vector<std::vector<double>> init(static_cast<size_t>(N), std::vector<double>(72, 0.0));
  for (int i = 0; i < N; ++i) {
    const FrameInput& f = frames[size_t(idx[size_t(i / per)])];
    std::vector<double>& pose = init[size_t(i)];
    smpl::Mat3 R0;
    if (opt_.init == SmplifyInit::Given) {
      if (!f.has_init) throw std::invalid_argument("SmplifyFitter: frame " + std::to_string(idx[size_t(i / per)]) + " has no initial pose");
      std::copy(f.init_pose, f.init_pose + 72, pose.begin());
      R0 = smpl::axis_angle_to_matrix(smpl::Vec3(pose[0], pose[1], pose[2]));
    } else {
      R0 = i % per == 0 ? R_front : R_back;
      const smpl::Vec3 a = smpl::matrix_to_axis_angle(R0);
      for (int c = 0; c < 3; ++c) pose[size_t(c)] = a[c];
      std::copy(theta0.begin(), theta0.end(), pose.begin() + 3);
    }
    // The root is optimised as a delta about the initial root.
    for (int k = 0; k < 9; ++k) Rref[size_t(i * 9 + k)] = float(R0(k / 3, k % 3));
    for (int k = 0; k < 69; ++k) ps.get(id_theta).data[i * 69 + k] = float(pose[size_t(3 + k)]);
    K4[size_t(i * 4)] = float(f.K.fx);
    K4[size_t(i * 4 + 1)] = float(f.K.fy);
    K4[size_t(i * 4 + 2)] = float(f.K.cx);
    K4[size_t(i * 4 + 3)] = float(f.K.cy);
    float box[4];
    const double side = person_box(f.coco, box) ? std::max(double(box[2]), 1.0) : double(std::max(f.K.width, f.K.height));
    scale[size_t(i)] = opt_.crop_px > 0 ? float(opt_.crop_px / side) : 1.f;
    kappa[size_t(i)] = opt_.crop_px > 0 ? float(opt_.ref_focal * scale[size_t(i)] / f.K.fx) : 1.f;
    for (int k = 0; k < 17; ++k) {
      const float* p = f.coco + k * 3;
      const bool ok = std::isfinite(p[0]) && std::isfinite(p[1]) && std::isfinite(p[2]) && p[2] > 0;
      obs[size_t(i * 34 + k * 2)] = ok ? p[0] : 0.f;
      obs[size_t(i * 34 + k * 2 + 1)] = ok ? p[1] : 0.f;
      conf[size_t(i * 17 + k)] = ok ? p[2] : 0.f;
      for (int c = 0; c < 2; ++c) {
        const size_t e = size_t(i * 34 + k * 2 + c);
        s_res[e] = scale[size_t(i)];
        w_body[e] = conf[size_t(i * 17 + k)];
        w_cam[e] = torso(k) ? conf[size_t(i * 17 + k)] * scale[size_t(i)] * scale[size_t(i)] : 0.f;
      }
    }
    for (int b = 0; b < 4; ++b) {
      bend_rows[size_t(i * 4 + b)] = i * 69 + kBendIndex[b];
      sign[size_t(i * 4 + b)] = 2 * kBendSign[b];  // exp(sign theta)^2 = exp(2 sign theta)
    }
  }

  std::vector<float> beta_f(beta_.begin(), beta_.end());
  nn::Tape<float> tp;
  enum Stage { Camera, Body, Final };
  // The camera-space joints [N, 45, 3] of the current parameters; theta and p take part
  // in backward only when their stage optimises them.
  auto joints = [&](Stage st) {
    const Tensor<float> beta = tp.constant(Shape{1, nb}, beta_f.data());
    const Tensor<float> theta = st == Body ? ps.get(id_theta) : nn::detach(ps.get(id_theta));
    const Tensor<float> p = st == Camera || (st == Body && opt_.body_stage_pelvis) ? ps.get(id_p) : nn::detach(ps.get(id_p));
    const Tensor<float> delta = st == Final ? nn::detach(ps.get(id_delta)) : ps.get(id_delta);
    const Tensor<float> pose = nn::concat(tp, {tp.zeros(Shape{N, 1, 3}), theta}, 1);
    return place_in_camera(tp, layer_.joints45(tp, beta, pose), 0, delta, tp.constant(Shape{N, 3, 3}, Rref.data()), p);
  };
  auto project = [&](const Tensor<float>& J) { return project_points(tp, coco_rows(tp, J), tp.constant(Shape{N, 4}, K4.data())); };

  // p: the projection equations on the torso keypoints with the initial pose.
  {
    tp.reset();
    nn::NoGrad<float> ng(tp);
    const Tensor<float> J = joints(Final);  // p = 0: pelvis-relative, camera-rotated
    for (int i = 0; i < N; ++i) {
      const FrameInput& f = frames[size_t(idx[size_t(i / per)])];
      double rel[45 * 3], p[3] = {0, 0, 5};
      for (int k = 0; k < 45 * 3; ++k) rel[k] = J.data[i * 135 + k];
      // The keypoints with missing or non-finite ones cleared, and their torso subset.
      float all[51], tors[51];
      int seen = 0;
      for (int k = 0; k < 17; ++k) {
        all[k * 3] = obs[size_t(i * 34 + k * 2)];
        all[k * 3 + 1] = obs[size_t(i * 34 + k * 2 + 1)];
        all[k * 3 + 2] = conf[size_t(i * 17 + k)];
        for (int c = 0; c < 3; ++c) tors[k * 3 + c] = all[k * 3 + c];
        if (!torso(k)) tors[k * 3 + 2] = 0;
        seen += torso(k) && all[k * 3 + 2] > 0;
      }
      if (!solve_pelvis(rel, seen >= 2 ? tors : all, f.K, p) || !(p[2] > 0.1)) p[0] = p[1] = 0, p[2] = 5;
      for (int c = 0; c < 3; ++c) ps.get(id_p).data[i * 3 + c] = float(p[c]);
      z0[size_t(i)] = float(p[2]);
    }
  }

  // The robust data term of uv [N, 17, 2] (a tape expression, per coordinate).
  auto robust_data = [&](const Tensor<float>& uv) {
    const Tensor<float> d = nn::mul(tp, nn::sub(tp, uv, tp.constant(Shape{N, 17, 2}, obs.data())), tp.constant(Shape{N, 17, 2}, s_res.data()));
    const Tensor<float> d2 = nn::square(tp, d);
    const double s2 = opt_.sigma * opt_.sigma;
    const Tensor<float> rho = nn::div(tp, nn::scale(tp, d2, s2), nn::scale(tp, d2, 1.0, s2));
    return nn::mul(tp, rho, tp.constant(Shape{N, 17, 2}, w_body.data()));
  };
  auto bending = [&](const Tensor<float>& theta) {  // [N * 4, 1]
    const Tensor<float> rows = nn::gather_rows(tp, nn::reshape(tp, theta, Shape{N * 69, 1}), bend_rows.data(), N * 4);
    return nn::exp(tp, nn::mul(tp, rows, tp.constant(Shape{N * 4, 1}, sign.data())));
  };

  // Stage 1: the camera (root rotation and pelvis) on the torso keypoints.
  {
    optim::Adam<float> adam(ps, optim::AdamConfig{});
    adam.add_group({id_delta, id_p}, opt_.lr_camera);
    adam.add_group({id_theta}, 0.0);
    for (int it = 0; it < opt_.camera_iterations; ++it) {
      tp.reset();
      const Tensor<float> J = joints(Camera);
      const Tensor<float> d = nn::sub(tp, project(J), tp.constant(Shape{N, 17, 2}, obs.data()));
      const Tensor<float> data = nn::sum_all(tp, nn::mul(tp, nn::square(tp, d), tp.constant(Shape{N, 17, 2}, w_cam.data())));
      const Tensor<float> z = nn::reshape(tp, nn::slice(tp, ps.get(id_p), 1, 2, 3), Shape{N});
      const Tensor<float> dz = nn::mul(tp, nn::sub(tp, z, tp.constant(Shape{N}, z0.data())), tp.constant(Shape{N}, kappa.data()));
      const Tensor<float> loss = nn::add(tp, data, nn::scale(tp, nn::sum_all(tp, nn::square(tp, dz)), opt_.w_depth));
      adam.zero_grad();
      tp.backward(loss);
      adam.step();
    }
  }
  // Stage 2: the body (root rotation and theta; p held unless body_stage_pelvis).
  {
    optim::Adam<float> adam(ps, optim::AdamConfig{});
    adam.add_group({id_delta, id_theta}, opt_.lr_body);
    adam.add_group({id_p}, opt_.body_stage_pelvis ? opt_.lr_body : 0.0);
    for (int it = 0; it < opt_.body_iterations; ++it) {
      tp.reset();
      const Tensor<float> J = joints(Body);
      const Tensor<float> theta = nn::reshape(tp, ps.get(id_theta), Shape{N, 69});
      Tensor<float> loss = nn::sum_all(tp, robust_data(project(J)));
      loss = nn::add(tp, loss, nn::scale(tp, nn::sum_all(tp, gmm_energy(tp, *gmm_, theta)), opt_.w_pose));
      loss = nn::add(tp, loss, nn::scale(tp, nn::sum_all(tp, bending(theta)), opt_.w_bend));
      adam.zero_grad();
      tp.backward(loss);
      adam.step();
    }
  }

  // The final state and its terms; per frame the row of the lower final data term.
  tp.reset();
  nn::NoGrad<float> ng(tp);
  const Tensor<float> uv = project(joints(Final));
  const Tensor<float> theta = nn::reshape(tp, ps.get(id_theta), Shape{N, 69});
  const Tensor<float> data = robust_data(uv), e_gmm = gmm_energy(tp, *gmm_, theta), bend = bending(theta);
  std::vector<double> dterm(static_cast<size_t>(N), 0.0), pterm(static_cast<size_t>(N)), bterm(static_cast<size_t>(N), 0.0);
  for (int i = 0; i < N; ++i) {
    for (int k = 0; k < 34; ++k) dterm[size_t(i)] += data.data[i * 34 + k];
    for (int b = 0; b < 4; ++b) bterm[size_t(i)] += opt_.w_bend * bend.data[i * 4 + b];
    pterm[size_t(i)] = opt_.w_pose * e_gmm.data[i];
  }
  for (int q = 0; q < F; ++q) {
    int i = q * per;
    if (per == 2 && dterm[size_t(i + 1)] < dterm[size_t(i)]) ++i;  // SMPLify keeps the lower 2D error
    FrameFit& r = out[size_t(idx[size_t(q)])];
    smpl::Mat3 R0;
    for (int k = 0; k < 9; ++k) R0(k / 3, k % 3) = Rref[size_t(i * 9 + k)];
    finish_frame(r, ps.get(id_delta).data + i * 3, R0, ps.get(id_theta).data + i * 69, ps.get(id_p).data + i * 3, J0.data(),
                 uv.data + i * 34, &obs[size_t(i) * 34], &conf[size_t(i) * 17], init[size_t(i)]);
    r.data = dterm[size_t(i)];
    r.point_loss = pterm[size_t(i)];
    r.angle_loss = bterm[size_t(i)];
  }
}

}  // namespace phd
