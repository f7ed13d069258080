// phd/fit/sequence.cpp — the sequence stage (sequence.h): segments and cuts, the filling
// of skipped frames, and the windowed joint optimisation (a Window per window).
#include "phd/fit/sequence.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <memory>
#include <stdexcept>

#include "nn/parallel.h"
#include "nn/params.h"
#include "optim/adam.h"
#include "phd/fit/judge.h"
#include "phd/fit/losses.h"
#include "smpl/rotation.h"

namespace phd {

using nn::Shape;
using nn::Tensor;
using smpl::kCocoKeypoints;
using smpl::kJoints;
using smpl::kPoseDims;
using smpl::kThetaDims;

namespace {

// The person box side of a frame (pixels), or 0 without a box.
float box_side(const FrameInput& f) {
  float box[4];
  return person_box(f.coco, box) ? box[2] : 0.f;
}

smpl::Mat3 joint_matrix(const double* pose, int j) {
  return smpl::axis_angle_to_matrix(smpl::Vec3(pose[j * 3], pose[j * 3 + 1], pose[j * 3 + 2]));
}

// Frame r as the interpolation of fitted frames a and b at t in [0, 1]: every joint
// rotation by slerp (the shorter way), the pelvis linearly; at t = 0 exactly a (a held frame).
void interpolate(const FrameFit& a, const FrameFit& b, double t, const double* J0, FrameFit& r) {
  r = a;
  for (int j = 0; j < kJoints && t > 0; ++j) {
    const Eigen::Quaterniond qa(joint_matrix(a.pose, j)), qb(joint_matrix(b.pose, j));
    const smpl::Vec3 w = smpl::matrix_to_axis_angle(qa.slerp(t, qb).toRotationMatrix());
    for (int c = 0; c < 3; ++c) r.pose[j * 3 + c] = w[c];
  }
  for (int c = 0; c < 3; ++c) {
    r.pelvis[c] = (1 - t) * a.pelvis[c] + t * b.pelvis[c];
    r.transl[c] = r.pelvis[c] - J0[c];
  }
  std::copy(r.pose, r.pose + kPoseDims, r.init_pose);
  r.reprojection_px = r.reprojection_trimmed_px = r.data = r.point_loss = r.angle_loss = 0;
}

// Charbonnier penalties per row of a [rows, 3] (or [rows, 1]) acceleration: sqrt(|a|^2 + eps^2) - eps.
Tensor<float> charbonnier(nn::Tape<float>& tp, const Tensor<float>& a, int axis, double eps) {
  return nn::scale(tp, nn::sqrt(tp, nn::scale(tp, nn::sum(tp, nn::square(tp, a), axis), 1.0, eps * eps)), 1.0, -eps);
}

// The second difference along axis 0 of x [W, ...] -> [W - 2, ...].
Tensor<float> second_difference(nn::Tape<float>& tp, const Tensor<float>& x) {
  const int W = x.dim(0);
  const Tensor<float> mid = nn::scale(tp, nn::slice(tp, x, 0, 1, W - 1), -2.0);
  return nn::add(tp, nn::add(tp, nn::slice(tp, x, 0, 2, W), mid), nn::slice(tp, x, 0, 0, W - 2));
}

}  // namespace

bool is_cut(const FrameInput& a, const FrameInput& b, double fraction) {
  const double limit = fraction * std::max(box_side(a), box_side(b));
  int common = 0;
  for (int k = 0; k < kCocoKeypoints; ++k) {
    const float* p = a.coco + k * 3;
    const float* q = b.coco + k * 3;
    if (!usable_keypoint(p) || !usable_keypoint(q)) continue;
    if (std::hypot(double(p[0]) - q[0], double(p[1]) - q[1]) <= limit) return false;
    ++common;
  }
  return common >= 2;
}

// One window's optimisation: frames [begin, end) of the sequence, the first `held` fixed;
// parameters as the per-frame fitter's (a root delta about the start's rotation, theta, p).
class SequenceFitter::Window {
 public:
  Window(const SequenceFitter& s, const std::vector<FrameInput>& frames, const std::vector<FrameFit>& targets,
         const std::vector<uint8_t>& interpolated, int begin, int end, int held, const std::vector<FrameFit>& cur,
         const std::vector<FrameFit>* motion);
  // Adam step it on the window's loss (the held frames put back after it).
  void step(int it);
  // The optimised frames into cur (the held ones unchanged).
  void finish(std::vector<FrameFit>& cur);

 private:
  const SequenceFitter& s_;
  const SequenceOptions& opt_;
  const int begin_, held_, W;
  std::vector<float> Rref_, K4_, obs_, conf_, wk_, wr_, inv_sigma_, rel_target_, theta_target_, p_target_, beta_f_;
  std::vector<float> smooth_w_;  // [W - 2, 24]: each joint's acceleration weight (lambda_smooth / 24, limbs scaled)
  std::vector<float> rel_w_;     // [W - 2, 24]: the pelvis-relative term's (lambda_smooth_rel / 24, still joints boosted)
  std::vector<smpl::Mat3> Rref_m_;
  std::vector<float> held_theta_, held_p_;  // the held frames' parameters
  std::vector<std::vector<double>> start_;  // each frame's starting pose (FrameFit::init_pose)
  nn::ParamStore<float> ps_;
  int id_delta_ = 0, id_theta_ = 0, id_p_ = 0;
  std::unique_ptr<optim::Adam<float>> adam_;
  nn::Tape<float> tp_;
  Tensor<float> uv_, data_;  // the last forward's pixels [W, kFitKeypoints, 2] and data terms [W]

  void init_frame(int i, const FrameInput& f, const FrameFit& target, bool interpolated, const FrameFit& start);
  // The pelvis-relative camera-space joints [W, 24, 3] of fits[begin, begin + W).
  std::vector<float> relative_joints(const std::vector<FrameFit>& fits);
  // rel_w_ from the motion of motion_rel [W, 24, 3] (SequenceOptions::still_boost); uniform when empty.
  void set_relative_weights(const std::vector<float>& motion_rel);
  Tensor<float> forward();
};

SequenceFitter::Window::Window(const SequenceFitter& s, const std::vector<FrameInput>& frames, const std::vector<FrameFit>& targets,
                               const std::vector<uint8_t>& interpolated, int begin, int end, int held, const std::vector<FrameFit>& cur,
                               const std::vector<FrameFit>* motion)
    : s_(s),
      opt_(s.opt_),
      begin_(begin),
      held_(held),
      W(end - begin),
      Rref_(size_t(W) * 9),
      K4_(size_t(W) * 4),
      obs_(size_t(W) * kFitKeypoints * 2),
      conf_(size_t(W) * kFitKeypoints),
      wk_(size_t(W) * kFitKeypoints * 2),
      wr_(size_t(W) * kFitKeypoints),
      inv_sigma_(size_t(W), 0.f),
      rel_target_(size_t(W) * kJoints * 3),
      theta_target_(size_t(W) * kThetaDims),
      p_target_(size_t(W) * 3),
      beta_f_(s.beta_.begin(), s.beta_.end()),
      Rref_m_(size_t(W)),
      start_(size_t(W)) {
  id_delta_ = ps_.add("delta", Shape{W, 3});
  id_theta_ = ps_.add("theta", Shape{W, kJoints - 1, 3});
  id_p_ = ps_.add("p", Shape{W, 3});
  ps_.allocate();
  // The limbs' joints (knees, ankles, feet, elbows, wrists, hands) move fastest in real motion.
  static const int kLimbs[] = {4, 5, 7, 8, 10, 11, 18, 19, 20, 21, 22, 23};
  std::vector<float> w(kJoints, float(opt_.lambda_smooth / kJoints));
  for (int j : kLimbs) w[size_t(j)] *= float(opt_.smooth_limbs);
  for (int i = 0; i + 2 < W; ++i) smooth_w_.insert(smooth_w_.end(), w.begin(), w.end());
  for (int i = 0; i < W; ++i)
    init_frame(i, frames[size_t(begin + i)], targets[size_t(begin + i)], interpolated[size_t(begin + i)], cur[size_t(begin + i)]);
  const Tensor<float> theta = ps_.get(id_theta_), p = ps_.get(id_p_);
  held_theta_.assign(theta.data, theta.data + held * kThetaDims);
  held_p_.assign(p.data, p.data + held * 3);
  // The pull's joint targets: the per-frame fits' pelvis-relative camera-space joints.
  rel_target_ = relative_joints(targets);
  set_relative_weights(motion ? relative_joints(*motion) : std::vector<float>());
  adam_ = std::make_unique<optim::Adam<float>>(ps_, optim::AdamConfig{});
  adam_->add_group({id_theta_}, opt_.lr_theta);
  adam_->add_group({id_delta_}, opt_.lr_phi);
  adam_->add_group({id_p_}, opt_.lr_p);
}

std::vector<float> SequenceFitter::Window::relative_joints(const std::vector<FrameFit>& fits) {
  nn::NoGrad<float> ng(tp_);
  std::vector<float> pose(size_t(W) * kPoseDims, 0.f), rel(size_t(W) * kJoints * 3);
  for (int i = 0; i < W; ++i)
    std::copy(fits[size_t(begin_ + i)].pose, fits[size_t(begin_ + i)].pose + kPoseDims, &pose[size_t(i) * kPoseDims]);
  const Tensor<float> J =
      s_.layer_.joints24(tp_, tp_.constant(Shape{1, int(beta_f_.size())}, beta_f_.data()), tp_.constant(Shape{W, kJoints, 3}, pose.data()));
  for (int i = 0; i < W; ++i)
    for (int j = 0; j < kJoints; ++j)
      for (int c = 0; c < 3; ++c) rel[size_t((i * kJoints + j) * 3 + c)] = J.data[(i * kJoints + j) * 3 + c] - J.data[i * kJoints * 3 + c];
  tp_.reset();
  return rel;
}

void SequenceFitter::Window::set_relative_weights(const std::vector<float>& motion_rel) {
  const float base = float(opt_.lambda_smooth_rel / kJoints);
  rel_w_.assign(size_t(std::max(W - 2, 0)) * kJoints, base);
  if (motion_rel.empty() || opt_.still_boost == 1) return;
  for (int i = 0; i + 2 < W; ++i) {  // the acceleration at frame c = i + 1
    const int c = i + 1, lo = std::max(c - 2, 0), hi = std::min(c + 2, W - 1);
    for (int j = 0; j < kJoints; ++j) {
      double d2 = 0;
      for (int k = 0; k < 3; ++k) {
        const double d = double(motion_rel[size_t((hi * kJoints + j) * 3 + k)]) - motion_rel[size_t((lo * kJoints + j) * 3 + k)];
        d2 += d * d;
      }
      const double v = std::sqrt(d2) / (hi - lo) / opt_.still_speed;  // speed in units of still_speed
      rel_w_[size_t(i * kJoints + j)] = float(base * (1 + (opt_.still_boost - 1) * std::exp(-v * v)));
    }
  }
}

// Frame i's constants and start: the rotation reference is the start's root, so delta starts at 0.
void SequenceFitter::Window::init_frame(int i, const FrameInput& f, const FrameFit& target, bool interpolated, const FrameFit& start) {
  Rref_m_[size_t(i)] = joint_matrix(start.pose, 0);
  for (int k = 0; k < 9; ++k) Rref_[size_t(i * 9 + k)] = float(Rref_m_[size_t(i)](k / 3, k % 3));
  for (int k = 0; k < kThetaDims; ++k) ps_.get(id_theta_).data[i * kThetaDims + k] = float(start.pose[3 + k]);
  for (int c = 0; c < 3; ++c) ps_.get(id_p_).data[i * 3 + c] = float(start.pelvis[c]);
  start_[size_t(i)].assign(start.pose, start.pose + kPoseDims);
  keypoint_rows(f, &K4_[size_t(i) * 4], &obs_[size_t(i) * kFitKeypoints * 2], &conf_[size_t(i) * kFitKeypoints], true);
  const float side = std::max(box_side(f), 1.f);
  for (int k = 0; k < kFitKeypoints; ++k) {
    const float w = interpolated ? 0.f : float(opt_.lambda_data) * conf_[size_t(i * kFitKeypoints + k)] / side;
    wk_[size_t((i * kFitKeypoints + k) * 2)] = wk_[size_t((i * kFitKeypoints + k) * 2 + 1)] = w;
    wr_[size_t(i * kFitKeypoints + k)] = w;
  }
  // The robust term's scale, as the per-frame fit's (so that a keypoint it discounted stays discounted).
  if (opt_.robust_sigma > 0 && !interpolated) inv_sigma_[size_t(i)] = float(1 / robust_sigma_px(f.coco, f.K, opt_.robust_sigma));
  for (int k = 0; k < kThetaDims; ++k) theta_target_[size_t(i * kThetaDims + k)] = float(target.pose[3 + k]);
  for (int c = 0; c < 3; ++c) p_target_[size_t(i * 3 + c)] = float(target.pelvis[c]);
}

// The window's loss (sequence.h) as one scalar; keeps the pixels and data terms for finish().
Tensor<float> SequenceFitter::Window::forward() {
  nn::Tape<float>& tp = tp_;
  tp.reset();
  auto rows_norm = [&](const Tensor<float>& a, const std::vector<float>& b, int cols) {  // [W]: |a_i - b_i| per frame
    const Tensor<float> d = nn::sub(tp, nn::reshape(tp, a, Shape{W, cols}), tp.constant(Shape{W, cols}, b.data()));
    return nn::sqrt(tp, nn::scale(tp, nn::sum(tp, nn::square(tp, d), 1), 1.0, 1e-12));
  };
  const Tensor<float> beta = tp.constant(Shape{1, int(beta_f_.size())}, beta_f_.data());
  const Tensor<float> pose = nn::concat(tp, {tp.zeros(Shape{W, 1, 3}), ps_.get(id_theta_)}, 1);
  const Tensor<float> X = place_in_camera(tp, s_.layer_.joints45(tp, beta, pose), 0, ps_.get(id_delta_),
                                          tp.constant(Shape{W, 3, 3}, Rref_.data()), ps_.get(id_p_));
  uv_ = project_points(tp, fit_rows(tp, X, s_.fitter_.head_top()), tp.constant(Shape{W, 4}, K4_.data()));
  const Tensor<float> obs = tp.constant(Shape{W, kFitKeypoints, 2}, obs_.data());
  data_ = opt_.robust_sigma > 0
              ? keypoint_robust(tp, uv_, obs, tp.constant(Shape{W, kFitKeypoints}, wr_.data()), tp.constant(Shape{W, 1}, inv_sigma_.data()))
              : keypoint_l1(tp, uv_, obs, tp.constant(Shape{W, kFitKeypoints, 2}, wk_.data()));
  Tensor<float> total = nn::sum_all(tp, data_);
  // The pull toward the per-frame fits: pelvis-relative joints, theta, pelvis.
  const Tensor<float> J = nn::slice(tp, X, 1, 0, kJoints);
  const Tensor<float> rel = nn::sub(tp, J, nn::slice(tp, X, 1, 0, 1));
  const Tensor<float> jd = nn::sub(tp, rel, tp.constant(Shape{W, kJoints, 3}, rel_target_.data()));
  const Tensor<float> jdist = nn::sqrt(tp, nn::scale(tp, nn::sum(tp, nn::square(tp, jd), 2), 1.0, 1e-12));
  total = nn::add(tp, total, nn::scale(tp, nn::sum_all(tp, jdist), opt_.lambda_joints / kJoints));
  total = nn::add(tp, total, nn::scale(tp, nn::sum_all(tp, rows_norm(ps_.get(id_theta_), theta_target_, kThetaDims)), opt_.lambda_theta));
  total = nn::add(tp, total, nn::scale(tp, nn::sum_all(tp, rows_norm(ps_.get(id_p_), p_target_, 3)), opt_.lambda_pelvis));
  if (W >= 3 && opt_.smooth)
    total = nn::add(tp, total,
                    nn::sum_all(tp, nn::mul(tp, charbonnier(tp, second_difference(tp, J), 2, opt_.eps_smooth),
                                            tp.constant(Shape{W - 2, kJoints}, smooth_w_.data()))));
  if (W >= 3 && opt_.smooth && opt_.lambda_smooth_rel > 0)
    total = nn::add(tp, total,
                    nn::sum_all(tp, nn::mul(tp, charbonnier(tp, second_difference(tp, rel), 2, opt_.eps_smooth),
                                            tp.constant(Shape{W - 2, kJoints}, rel_w_.data()))));
  if (W >= 3 && opt_.depth) {
    const Tensor<float> z = nn::slice(tp, ps_.get(id_p_), 1, 2, 3);
    total =
        nn::add(tp, total, nn::scale(tp, nn::sum_all(tp, charbonnier(tp, second_difference(tp, z), 1, opt_.eps_depth)), opt_.lambda_depth));
  }
  return total;
}

void SequenceFitter::Window::step(int it) {
  // The rates follow a cosine down to lr_final: Adam's steps keep their size near the optimum, and at
  // full rate their jitter alone would be an acceleration.
  const double t = opt_.iterations > 1 ? double(it) / (opt_.iterations - 1) : 1.0;
  adam_->lr_scale = optim::cosine_decay(t, opt_.lr_final);
  const Tensor<float> loss = forward();
  adam_->zero_grad();
  tp_.backward(loss);
  adam_->step();
  // The held frames stay at the previous window's result.
  std::fill(ps_.get(id_delta_).data, ps_.get(id_delta_).data + held_ * 3, 0.f);
  std::copy(held_theta_.begin(), held_theta_.end(), ps_.get(id_theta_).data);
  std::copy(held_p_.begin(), held_p_.end(), ps_.get(id_p_).data);
}

void SequenceFitter::Window::finish(std::vector<FrameFit>& cur) {
  {
    nn::NoGrad<float> ng(tp_);
    forward();
  }
  const std::vector<double> J0 = s_.m_->shaped_joints(s_.beta_.data(), int(s_.beta_.size()));
  for (int i = held_; i < W; ++i) {
    FrameFit& r = cur[size_t(begin_ + i)];
    const FrameFit before = r;
    finish_frame(r, ps_.get(id_delta_).data + i * 3, Rref_m_[size_t(i)], ps_.get(id_theta_).data + i * kThetaDims,
                 ps_.get(id_p_).data + i * 3, J0.data(), uv_.data + i * kFitKeypoints * 2, &obs_[size_t(i) * kFitKeypoints * 2],
                 &conf_[size_t(i) * kFitKeypoints], start_[size_t(i)], kFitKeypoints);
    std::copy(before.init_pose, before.init_pose + kPoseDims, r.init_pose);  // where the per-frame fit started
    r.data = data_.data[i];
    r.point_loss = before.point_loss;
    r.angle_loss = before.angle_loss;
  }
}

void SequenceOptions::check() const {
  const std::string wo = " (window " + std::to_string(window) + ", overlap " + std::to_string(overlap) + ")";
  if (window < 4) throw std::invalid_argument("sequence stage: window must be at least 4" + wo);
  if (overlap < 0) throw std::invalid_argument("sequence stage: overlap must not be negative" + wo);
  if (window - overlap < 3) throw std::invalid_argument("sequence stage: window - overlap must be at least 3" + wo);
  if (iterations < 0) throw std::invalid_argument("sequence stage: iterations must not be negative (" + std::to_string(iterations) + ")");
  if (per_frame_hypotheses < 0)
    throw std::invalid_argument("sequence stage: per_frame_hypotheses must not be negative (" + std::to_string(per_frame_hypotheses) + ")");
  if (!(smooth_limbs >= 0))
    throw std::invalid_argument("sequence stage: smooth_limbs must not be negative (" + std::to_string(smooth_limbs) + ")");
  if (!(still_boost >= 1))
    throw std::invalid_argument("sequence stage: still_boost must be at least 1 (" + std::to_string(still_boost) + ")");
  if (!(still_speed > 0)) throw std::invalid_argument("sequence stage: still_speed must be positive (" + std::to_string(still_speed) + ")");
}

FitOptions under_stage(FitOptions fit, const SequenceOptions& opt) {
  if (opt.per_frame_hypotheses > 0) fit.hypotheses = opt.per_frame_hypotheses;
  return fit;
}

SequenceFitter::SequenceFitter(const smpl::BodyModel& model, const PointPrior* prior, std::vector<double> beta, FitOptions fit,
                               SequenceOptions opt)
    : m_(&model), beta_(beta), fitter_(model, prior, std::move(beta), under_stage(fit, opt)), opt_(opt), layer_(model) {
  opt_.check();
}

void SequenceFitter::optimise(const std::vector<FrameInput>& frames, const std::vector<FrameFit>& targets,
                              const std::vector<uint8_t>& interpolated, int begin, int end, int held, std::vector<FrameFit>& cur,
                              const std::vector<FrameFit>* motion) const {
  // One thread: a window's loops are small (32 frames x 45 joints), and on the shared 2 cores two threads
  // made the stage 35x slower (3.5 ms against 124 ms per frame on the tuning set).
  nn::ThreadLimit one(1);
  Window w(*this, frames, targets, interpolated, begin, end, held, cur, motion);
  for (int it = 0; it < opt_.iterations; ++it) w.step(it);
  w.finish(cur);
}

SequenceFit SequenceFitter::fit(const std::vector<FrameInput>& frames, FitTiming* timing, const std::function<void(int, int)>& progress,
                                const std::function<void(int, int)>& refine_progress) const {
  FitTiming t;
  const std::vector<FrameFit> per_frame = fitter_.fit(frames, &t, progress);
  SequenceFit r = refine(frames, per_frame, refine_progress);
  t.total += r.seconds;
  if (timing) *timing = t;
  return r;
}

std::vector<uint32_t> SequenceFitter::rejected_fits(const std::vector<FrameInput>& frames, const std::vector<FrameFit>& per_frame,
                                                    const std::vector<char>& fitted) const {
  const size_t n = frames.size();
  std::vector<uint32_t> rejected(n, 0);
  size_t first = 0, count = 0;
  while (first < n && !fitted[first]) ++first;
  if (!opt_.reject_flagged || first == n) return rejected;
  std::vector<FrameEvidence> evidence(n);
  for (size_t i = 0; i < n; ++i) evidence[i].coco = frames[i].coco;
  const std::vector<uint32_t> flags =
      judge_frames(per_frame, evidence, frames[first].K, smpl::body_height(*m_, beta_.data(), int(beta_.size())));
  const uint32_t bad = kHighReprojection | kImplausibleDepth | kOutsideView | kFacingFlip;
  size_t total = 0;
  for (size_t i = 0; i < n; ++i) {
    if (!fitted[i]) continue;
    ++total;
    rejected[i] = flags[i] & bad;
    count += rejected[i] != 0;
  }
  if (3 * count > total) std::fill(rejected.begin(), rejected.end(), 0u);
  return rejected;
}

SequenceFit SequenceFitter::refine(const std::vector<FrameInput>& frames, const std::vector<FrameFit>& per_frame,
                                   const std::function<void(int, int)>& progress) const {
  if (per_frame.size() != frames.size()) throw std::invalid_argument("SequenceFitter::refine: one per-frame fit per frame");
  const auto t0 = std::chrono::steady_clock::now();
  const int n = int(frames.size());
  SequenceFit out;
  out.frames = per_frame;
  out.interpolated.assign(size_t(n), 0);
  out.segment.assign(size_t(n), -1);
  // The fitted frames: a per-frame fit that is not finite (a wild keypoint's overflow) is
  // filled like a skipped one; in a window it would make every frame's result NaN.
  std::vector<char> fitted(static_cast<size_t>(n));
  for (int i = 0; i < n; ++i) fitted[size_t(i)] = per_frame[size_t(i)].ok && fit_is_finite(per_frame[size_t(i)]);
  out.rejected = rejected_fits(frames, per_frame, fitted);
  for (int i = 0; i < n; ++i)
    if (out.rejected[size_t(i)]) fitted[size_t(i)] = 0;
  // The segments [first, last] of fitted frames, split at cuts and at gaps in the frame
  // numbers (a gap before a skipped frame splits at the next fitted one).
  std::vector<std::pair<int, int>> segs;
  int prev = -1;
  bool gap = false;
  for (int i = 0; i < n; ++i) {
    gap = gap || frames[size_t(i)].gap_before;
    if (!fitted[size_t(i)]) continue;
    if (prev < 0 || gap || is_cut(frames[size_t(prev)], frames[size_t(i)], opt_.cut_fraction)) segs.push_back({i, i});
    segs.back().second = i;
    prev = i;
    gap = false;
  }
  const std::vector<double> J0 = m_->shaped_joints(beta_.data(), int(beta_.size()));
  for (size_t s = 0; s < segs.size(); ++s) {
    const int a = segs[s].first, b = segs[s].second;
    // Skipped frames inside: interpolated from the per-frame fits, then smoothed with the others.
    int last = a;
    for (int i = a; i <= b; ++i) {
      out.segment[size_t(i)] = int(s);
      if (!fitted[size_t(i)]) continue;
      for (int k = last + 1; k < i; ++k) {
        interpolate(per_frame[size_t(last)], per_frame[size_t(i)], double(k - last) / (i - last), J0.data(), out.frames[size_t(k)]);
        out.interpolated[size_t(k)] = 1;
      }
      last = i;
    }
  }
  // The windows of each segment, one after another. Progress 0 first, so that a bar drawn
  // from these calls times the stage from its start, not from the end of its first window.
  if (progress) progress(0, n);
  // With still_boost, the first pass is a probe: its result's motion weighs the still joints
  // up in a second pass, which starts again from the per-frame fits. Without the
  // pelvis-relative term there is nothing to weigh, and the second pass would repeat the first.
  const std::vector<FrameFit> targets = out.frames;
  const bool weighed = opt_.still_boost != 1 && opt_.smooth && opt_.lambda_smooth_rel > 0;
  const int passes = weighed ? 2 : 1;
  std::vector<FrameFit> probe;
  for (int pass = 0; pass < passes; ++pass) {
    if (pass == 1) probe = out.frames, out.frames = targets;
    for (const auto& seg : segs) {
      const int a = seg.first, end = seg.second + 1;
      if (end - a < 3) continue;
      int s = a, held = 0;
      while (true) {
        const int e = std::min(s + opt_.window, end);
        optimise(frames, targets, out.interpolated, s, e, held, out.frames, pass > 0 ? &probe : nullptr);
        if (progress) progress(int((long(pass) * n + e) / passes), n);
        if (e == end) break;
        s = e - opt_.overlap - 2;
        held = 2;
      }
    }
  }
  // Before the first segment, between segments and after the last: the nearest result held.
  for (size_t s = 0; s < segs.size(); ++s) {
    const int a = segs[s].first, b = segs[s].second;
    const int lo = s == 0 ? 0 : (segs[s - 1].second + a) / 2 + 1, hi = s + 1 == segs.size() ? n - 1 : (b + segs[s + 1].first) / 2;
    for (int k = lo; k <= hi; ++k)
      if (k < a || k > b) {
        const FrameFit& near = out.frames[size_t(k < a ? a : b)];
        interpolate(near, near, 0.0, J0.data(), out.frames[size_t(k)]);
        out.interpolated[size_t(k)] = 1;
        out.segment[size_t(k)] = int(s);
      }
  }
  if (progress) progress(n, n);
  out.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return out;
}

}  // namespace phd
