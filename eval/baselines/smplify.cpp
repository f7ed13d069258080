// eval/baselines/smplify.cpp — the SMPLify-style baseline (smplify.h): a batch's two stages as a BatchState.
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
using smpl::kCocoKeypoints;
using smpl::kJoints;
using smpl::kJoints45;
using smpl::kPoseDims;
using smpl::kThetaDims;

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
  if (gmm.D != kThetaDims || gmm.precisions().empty())
    throw std::invalid_argument("SmplifyFitter: the mixture must be a finalized one over 69 values");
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

smpl::Mat3 SmplifyFitter::upright(const double theta69[smpl::kThetaDims]) const {
  const int nb = int(beta_.size());
  std::vector<double> pose(kPoseDims, 0.0);
  std::copy(theta69, theta69 + kThetaDims, pose.begin() + 3);
  const smpl::BodyLayer<double> layer(*m_);
  nn::Tape<double> tp(size_t(1) << 20);
  nn::NoGrad<double> ng(tp);
  const Tensor<double> J = layer.joints24(tp, tp.constant(Shape{1, nb}, beta_.data()), tp.constant(Shape{1, kJoints, 3}, pose.data()));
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

// One batch's rows on one tape: each frame once with a given init, else twice, facing the
// camera and turned a half turn about the camera's vertical axis (SMPLify's two
// orientations). The parameters, the per-row constants, the stages and the finish.
class SmplifyFitter::BatchState {
 public:
  BatchState(const SmplifyFitter& fitter, const std::vector<FrameInput>& frames, const std::vector<int>& idx);
  // p: the projection equations on the torso keypoints with the initial pose.
  void init_pelvis();
  // Stage 1: the camera (root rotation and pelvis) on the torso keypoints.
  void camera_stage();
  // Stage 2: the body (root rotation and theta; p held unless body_stage_pelvis).
  void body_stage();
  // The final state and its terms into out; per frame the row of the lower final data term.
  void finish(std::vector<FrameFit>& out);

 private:
  enum Stage { Camera, Body, Final };
  // The body stage's terms, per row: the robust data term [N, 17, 2] (per coordinate),
  // E_gmm [N] and the bending exponentials [N * 4, 1]; total the weighted sum (backward).
  struct BodyTerms {
    Tensor<float> uv, data, gmm, bend, total;
  };

  const SmplifyFitter& f_;
  const SmplifyOptions& opt_;
  const std::vector<FrameInput>& frames_;
  const std::vector<int>& idx_;
  const int per, N;  // rows per frame, rows
  std::vector<double> theta0_;
  smpl::Mat3 R_front_, R_back_;
  nn::ParamStore<float> ps_;
  int id_delta_ = 0, id_theta_ = 0, id_p_ = 0;
  // Per row constants.
  std::vector<float> Rref_, K4_, obs_, conf_, scale_, kappa_, z0_;
  std::vector<float> w_cam_, w_body_, s_res_, sign_;
  std::vector<int> bend_rows_;
  std::vector<std::vector<double>> init_;
  std::vector<float> beta_f_;
  nn::Tape<float> tp_;

  const FrameInput& frame(int row) const { return frames_[size_t(idx_[size_t(row / per)])]; }
  void init_row(int i);
  Tensor<float> joints(Stage st);
  Tensor<float> project(const Tensor<float>& J);
  Tensor<float> robust_data(const Tensor<float>& uv);
  Tensor<float> bending(const Tensor<float>& theta);
  BodyTerms body_terms(Stage st);
};

SmplifyFitter::BatchState::BatchState(const SmplifyFitter& fitter, const std::vector<FrameInput>& frames, const std::vector<int>& idx)
    : f_(fitter),
      opt_(fitter.opt_),
      frames_(frames),
      idx_(idx),
      per(opt_.try_both_orientations && opt_.init != SmplifyInit::Given ? 2 : 1),
      N(int(idx.size()) * per),
      theta0_(size_t(kThetaDims), 0.0),
      Rref_(size_t(N) * 9),
      K4_(size_t(N) * 4),
      obs_(size_t(N) * smpl::kCocoKeypoints * 2),
      conf_(size_t(N) * smpl::kCocoKeypoints),
      scale_(static_cast<size_t>(N)),
      kappa_(static_cast<size_t>(N)),
      z0_(static_cast<size_t>(N)),
      w_cam_(size_t(N) * smpl::kCocoKeypoints * 2),
      w_body_(size_t(N) * smpl::kCocoKeypoints * 2),
      s_res_(size_t(N) * smpl::kCocoKeypoints * 2),
      sign_(size_t(N) * 4),
      bend_rows_(size_t(N) * 4),
      init_(static_cast<size_t>(N), std::vector<double>(size_t(kPoseDims), 0.0)),
      beta_f_(fitter.beta_.begin(), fitter.beta_.end()) {
  const Gmm& gmm = *f_.gmm_;
  if (opt_.init == SmplifyInit::GmmMean)
    for (int k = 0; k < kThetaDims; ++k) theta0_[size_t(k)] = gmm.means[size_t(gmm.heaviest() * kThetaDims + k)];
  R_front_ = facing_camera() * f_.upright(theta0_.data());
  R_back_ = R_front_;
  R_back_.row(0) *= -1;  // diag(-1, 1, -1) R_front: a half turn about the camera's y axis
  R_back_.row(2) *= -1;
  id_delta_ = ps_.add("delta", Shape{N, 3});
  id_theta_ = ps_.add("theta", Shape{N, kJoints - 1, 3});
  id_p_ = ps_.add("p", Shape{N, 3});
  ps_.allocate();
  for (int i = 0; i < N; ++i) init_row(i);
}

void SmplifyFitter::BatchState::init_row(int i) {
  const FrameInput& f = frame(i);
  std::vector<double>& pose = init_[size_t(i)];
  smpl::Mat3 R0;
  if (opt_.init == SmplifyInit::Given) {
    if (!f.has_init) throw std::invalid_argument("SmplifyFitter: frame " + std::to_string(idx_[size_t(i / per)]) + " has no initial pose");
    std::copy(f.init_pose, f.init_pose + kPoseDims, pose.begin());
    R0 = smpl::axis_angle_to_matrix(smpl::Vec3(pose[0], pose[1], pose[2]));
  } else {
    R0 = i % per == 0 ? R_front_ : R_back_;
    const smpl::Vec3 a = smpl::matrix_to_axis_angle(R0);
    for (int c = 0; c < 3; ++c) pose[size_t(c)] = a[c];
    std::copy(theta0_.begin(), theta0_.end(), pose.begin() + 3);
  }
  // The root is optimised as a delta about the initial root.
  for (int k = 0; k < 9; ++k) Rref_[size_t(i * 9 + k)] = float(R0(k / 3, k % 3));
  for (int k = 0; k < kThetaDims; ++k) ps_.get(id_theta_).data[i * kThetaDims + k] = float(pose[size_t(3 + k)]);
  keypoint_rows(f, &K4_[size_t(i) * 4], &obs_[size_t(i) * smpl::kCocoKeypoints * 2], &conf_[size_t(i) * smpl::kCocoKeypoints]);
  float box[4];
  const double side = person_box(f.coco, box) ? std::max(double(box[2]), 1.0) : double(std::max(f.K.width, f.K.height));
  scale_[size_t(i)] = opt_.crop_px > 0 ? float(opt_.crop_px / side) : 1.f;
  kappa_[size_t(i)] = opt_.crop_px > 0 ? float(opt_.ref_focal * scale_[size_t(i)] / f.K.fx) : 1.f;
  for (int k = 0; k < smpl::kCocoKeypoints; ++k)
    for (int c = 0; c < 2; ++c) {
      const size_t e = size_t((i * smpl::kCocoKeypoints + k) * 2 + c);
      s_res_[e] = scale_[size_t(i)];
      w_body_[e] = conf_[size_t(i * smpl::kCocoKeypoints + k)];
      w_cam_[e] = torso(k) ? conf_[size_t(i * smpl::kCocoKeypoints + k)] * scale_[size_t(i)] * scale_[size_t(i)] : 0.f;
    }
  for (int b = 0; b < 4; ++b) {
    bend_rows_[size_t(i * 4 + b)] = i * kThetaDims + kBendIndex[b];
    sign_[size_t(i * 4 + b)] = 2 * kBendSign[b];  // exp(sign theta)^2 = exp(2 sign theta)
  }
}

// The camera-space joints [N, 45, 3] of the current parameters; theta and p take part
// in backward only when their stage optimises them.
Tensor<float> SmplifyFitter::BatchState::joints(Stage st) {
  nn::Tape<float>& tp = tp_;
  const Tensor<float> beta = tp.constant(Shape{1, int(beta_f_.size())}, beta_f_.data());
  const Tensor<float> theta = st == Body ? ps_.get(id_theta_) : nn::detach(ps_.get(id_theta_));
  const Tensor<float> p = st == Camera || (st == Body && opt_.body_stage_pelvis) ? ps_.get(id_p_) : nn::detach(ps_.get(id_p_));
  const Tensor<float> delta = st == Final ? nn::detach(ps_.get(id_delta_)) : ps_.get(id_delta_);
  const Tensor<float> pose = nn::concat(tp, {tp.zeros(Shape{N, 1, 3}), theta}, 1);
  return place_in_camera(tp, f_.layer_.joints45(tp, beta, pose), 0, delta, tp.constant(Shape{N, 3, 3}, Rref_.data()), p);
}

Tensor<float> SmplifyFitter::BatchState::project(const Tensor<float>& J) {
  return project_points(tp_, coco_rows(tp_, J), tp_.constant(Shape{N, 4}, K4_.data()));
}

// The robust data term of uv [N, 17, 2] (a tape expression, per coordinate).
Tensor<float> SmplifyFitter::BatchState::robust_data(const Tensor<float>& uv) {
  nn::Tape<float>& tp = tp_;
  const Tensor<float> d = nn::mul(tp, nn::sub(tp, uv, tp.constant(Shape{N, smpl::kCocoKeypoints, 2}, obs_.data())),
                                  tp.constant(Shape{N, smpl::kCocoKeypoints, 2}, s_res_.data()));
  const Tensor<float> d2 = nn::square(tp, d);
  const double s2 = opt_.sigma * opt_.sigma;
  const Tensor<float> rho = nn::div(tp, nn::scale(tp, d2, s2), nn::scale(tp, d2, 1.0, s2));
  return nn::mul(tp, rho, tp.constant(Shape{N, smpl::kCocoKeypoints, 2}, w_body_.data()));
}

Tensor<float> SmplifyFitter::BatchState::bending(const Tensor<float>& theta) {  // [N * 4, 1]
  nn::Tape<float>& tp = tp_;
  const Tensor<float> rows = nn::gather_rows(tp, nn::reshape(tp, theta, Shape{N * kThetaDims, 1}), bend_rows_.data(), N * 4);
  return nn::exp(tp, nn::mul(tp, rows, tp.constant(Shape{N * 4, 1}, sign_.data())));
}

SmplifyFitter::BatchState::BodyTerms SmplifyFitter::BatchState::body_terms(Stage st) {
  nn::Tape<float>& tp = tp_;
  BodyTerms t;
  const Tensor<float> J = joints(st);
  const Tensor<float> theta = nn::reshape(tp, ps_.get(id_theta_), Shape{N, kThetaDims});
  t.uv = project(J);
  t.data = robust_data(t.uv);
  t.gmm = gmm_energy(tp, *f_.gmm_, theta);
  t.bend = bending(theta);
  t.total = nn::add(tp, nn::add(tp, nn::sum_all(tp, t.data), nn::scale(tp, nn::sum_all(tp, t.gmm), opt_.w_pose)),
                    nn::scale(tp, nn::sum_all(tp, t.bend), opt_.w_bend));
  return t;
}

void SmplifyFitter::BatchState::init_pelvis() {
  tp_.reset();
  nn::NoGrad<float> ng(tp_);
  const Tensor<float> J = joints(Final);  // p = 0: pelvis-relative, camera-rotated
  for (int i = 0; i < N; ++i) {
    double rel[kJoints45 * 3], p[3] = {0, 0, 5};
    for (int k = 0; k < kJoints45 * 3; ++k) rel[k] = J.data[i * kJoints45 * 3 + k];
    // The keypoints with missing or non-finite ones cleared, and their torso subset.
    float all[smpl::kCocoKeypoints * 3], tors[smpl::kCocoKeypoints * 3];
    int seen = 0;
    for (int k = 0; k < smpl::kCocoKeypoints; ++k) {
      all[k * 3] = obs_[size_t((i * smpl::kCocoKeypoints + k) * 2)];
      all[k * 3 + 1] = obs_[size_t((i * smpl::kCocoKeypoints + k) * 2 + 1)];
      all[k * 3 + 2] = conf_[size_t(i * smpl::kCocoKeypoints + k)];
      for (int c = 0; c < 3; ++c) tors[k * 3 + c] = all[k * 3 + c];
      if (!torso(k)) tors[k * 3 + 2] = 0;
      seen += torso(k) && all[k * 3 + 2] > 0;
    }
    if (!solve_pelvis(rel, seen >= 2 ? tors : all, frame(i).K, p) || !(p[2] > 0.1)) p[0] = p[1] = 0, p[2] = 5;
    for (int c = 0; c < 3; ++c) ps_.get(id_p_).data[i * 3 + c] = float(p[c]);
    z0_[size_t(i)] = float(p[2]);
  }
}

void SmplifyFitter::BatchState::camera_stage() {
  nn::Tape<float>& tp = tp_;
  optim::Adam<float> adam(ps_, optim::AdamConfig{});
  adam.add_group({id_delta_, id_p_}, opt_.lr_camera);
  adam.add_group({id_theta_}, 0.0);
  for (int it = 0; it < opt_.camera_iterations; ++it) {
    tp.reset();
    const Tensor<float> J = joints(Camera);
    const Tensor<float> d = nn::sub(tp, project(J), tp.constant(Shape{N, smpl::kCocoKeypoints, 2}, obs_.data()));
    const Tensor<float> data =
        nn::sum_all(tp, nn::mul(tp, nn::square(tp, d), tp.constant(Shape{N, smpl::kCocoKeypoints, 2}, w_cam_.data())));
    const Tensor<float> z = nn::reshape(tp, nn::slice(tp, ps_.get(id_p_), 1, 2, 3), Shape{N});
    const Tensor<float> dz = nn::mul(tp, nn::sub(tp, z, tp.constant(Shape{N}, z0_.data())), tp.constant(Shape{N}, kappa_.data()));
    const Tensor<float> loss = nn::add(tp, data, nn::scale(tp, nn::sum_all(tp, nn::square(tp, dz)), opt_.w_depth));
    adam.zero_grad();
    tp.backward(loss);
    adam.step();
  }
}

void SmplifyFitter::BatchState::body_stage() {
  optim::Adam<float> adam(ps_, optim::AdamConfig{});
  adam.add_group({id_delta_, id_theta_}, opt_.lr_body);
  adam.add_group({id_p_}, opt_.body_stage_pelvis ? opt_.lr_body : 0.0);
  for (int it = 0; it < opt_.body_iterations; ++it) {
    tp_.reset();
    const BodyTerms t = body_terms(Body);
    adam.zero_grad();
    tp_.backward(t.total);
    adam.step();
  }
}

void SmplifyFitter::BatchState::finish(std::vector<FrameFit>& out) {
  tp_.reset();
  nn::NoGrad<float> ng(tp_);
  const BodyTerms t = body_terms(Final);
  std::vector<double> dterm(static_cast<size_t>(N), 0.0), pterm(static_cast<size_t>(N)), bterm(static_cast<size_t>(N), 0.0);
  for (int i = 0; i < N; ++i) {
    for (int k = 0; k < smpl::kCocoKeypoints * 2; ++k) dterm[size_t(i)] += t.data.data[i * smpl::kCocoKeypoints * 2 + k];
    for (int b = 0; b < 4; ++b) bterm[size_t(i)] += opt_.w_bend * t.bend.data[i * 4 + b];
    pterm[size_t(i)] = opt_.w_pose * t.gmm.data[i];
  }
  const std::vector<double> J0 = f_.m_->shaped_joints(f_.beta_.data(), int(f_.beta_.size()));
  for (int q = 0; q < int(idx_.size()); ++q) {
    int i = q * per;
    if (per == 2 && dterm[size_t(i + 1)] < dterm[size_t(i)]) ++i;  // SMPLify keeps the lower 2D error
    FrameFit& r = out[size_t(idx_[size_t(q)])];
    smpl::Mat3 R0;
    for (int k = 0; k < 9; ++k) R0(k / 3, k % 3) = Rref_[size_t(i * 9 + k)];
    finish_frame(r, ps_.get(id_delta_).data + i * 3, R0, ps_.get(id_theta_).data + i * kThetaDims, ps_.get(id_p_).data + i * 3, J0.data(),
                 t.uv.data + i * smpl::kCocoKeypoints * 2, &obs_[size_t(i) * smpl::kCocoKeypoints * 2],
                 &conf_[size_t(i) * smpl::kCocoKeypoints], init_[size_t(i)]);
    r.data = dterm[size_t(i)];
    r.point_loss = pterm[size_t(i)];
    r.angle_loss = bterm[size_t(i)];
  }
}

void SmplifyFitter::fit_batch(const std::vector<FrameInput>& frames, const std::vector<int>& idx, std::vector<FrameFit>& out) const {
  BatchState s(*this, frames, idx);
  s.init_pelvis();
  s.camera_stage();
  s.body_stage();
  s.finish(out);
}

}  // namespace phd
