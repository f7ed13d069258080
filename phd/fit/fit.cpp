// phd/fit/fit.cpp — prior-guided fitting (fit.h): a batch's optimisation as a FitState
// (set-up, forward and loss terms, Adam step, distillation round, finish).
#include "phd/fit/fit.h"

#include <chrono>
#include <cmath>
#include <memory>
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
using smpl::kPoints;
using smpl::kPoseDims;
using smpl::kThetaDims;
using clock_type = std::chrono::steady_clock;

uint64_t hypothesis_seed(uint64_t seed, int h) { return h > 0 ? seed + 0x632BE59BD9B4E019ULL * uint64_t(h) : seed; }

namespace {

constexpr int kPelvis = kPelvisPoint;

double seconds_since(clock_type::time_point t0) { return std::chrono::duration<double>(clock_type::now() - t0).count(); }

// One stream per (seed, frame, round, hypothesis), whatever the batch a frame is in;
// hypothesis 0 has the streams of the single-start fit.
uint64_t stream(uint64_t seed, int frame, int round, int hyp = 0) {
  seed = hypothesis_seed(seed, hyp);
  uint64_t z = seed * 0x9E3779B97F4A7C15ULL + uint64_t(frame) * 0xBF58476D1CE4E5B9ULL + uint64_t(round + 1) * 0x94D049BB133111EBULL;
  z ^= z >> 31;
  z *= 0xD6E8FEB86659FD93ULL;
  return z ^ (z >> 32);
}

// The keypoint schedule: 0 torso only, 1 + head, elbows and knees, 2 all.
bool scheduled(int k, int stage) {
  if (stage >= 2) return true;
  const bool torso = k == 5 || k == 6 || k == 11 || k == 12;
  const bool middle = k <= 4 || k == kHeadTopRow || k == 7 || k == 8 || k == 13 || k == 14;
  return torso || (stage == 1 && middle);
}

// The pelvis from the projection equations with the points pts [283 * 3] (camera-rotated,
// any translation) held: solve_pelvis on their pelvis-relative 45 joints (re-weighted
// against outliers when sigma_px > 0).
template <typename T>
bool pelvis_from_points(const T* pts, const FrameInput& f, double p[3], double sigma_px) {
  double rel[kJoints45 * 3];
  for (int j = 0; j < kJoints45; ++j)
    for (int c = 0; c < 3; ++c) rel[j * 3 + c] = double(pts[(kPelvis + j) * 3 + c]) - double(pts[kPelvis * 3 + c]);
  return solve_pelvis(rel, f.coco, f.K, p, sigma_px);
}

// The point fitter's reading of clouds [n * 283 * 3] with the shape held at beta.
std::vector<PointFit> fit_pose(const PointFitter& pf, int n, const float* clouds, const std::vector<double>& beta) {
  PointFitOptions po;
  po.fit_shape = false;
  po.beta_ref = beta;
  return pf.fit_batch(n, clouds, nullptr, {po});
}

// Whether the refresh at iteration it re-solves the pelvis (FitOptions::resolve_rounds).
bool resolves_at(const FitOptions& o, int it) {
  return o.resolve_pelvis && it > 0 && (o.resolve_rounds < 0 || it / o.refresh_every <= o.resolve_rounds);
}

}  // namespace

bool usable_keypoint(const float* p) { return std::isfinite(p[0]) && std::isfinite(p[1]) && std::isfinite(p[2]) && p[2] > 0; }

bool has_usable_keypoints(const FrameInput& f) {
  int seen = 0;
  for (int k = 0; k < smpl::kCocoKeypoints; ++k) seen += usable_keypoint(f.coco + k * 3);
  return seen >= 2;
}

void keypoint_rows(const FrameInput& f, float* K4, float* obs, float* conf, bool all) {
  K4[0] = float(f.K.fx);
  K4[1] = float(f.K.fy);
  K4[2] = float(f.K.cx);
  K4[3] = float(f.K.cy);
  for (int k = 0; k < (all ? kFitKeypoints : smpl::kCocoKeypoints); ++k) {
    const float* p = k < smpl::kCocoKeypoints ? f.coco + k * 3 : k < kHeadTopRow ? f.feet + (k - smpl::kCocoKeypoints) * 3 : f.head_top;
    const bool ok = usable_keypoint(p);
    obs[k * 2] = ok ? p[0] : 0.f;
    obs[k * 2 + 1] = ok ? p[1] : 0.f;
    conf[k] = ok ? p[2] : 0.f;
  }
}

void finish_frame(FrameFit& r, const float* d, const smpl::Mat3& R_ref, const float* theta, const float* p, const double* J0,
                  const float* uv, const float* obs, const float* conf, const std::vector<double>& init, int keypoints) {
  r.ok = true;
  const smpl::Vec3 phi = smpl::matrix_to_axis_angle(smpl::axis_angle_to_matrix(smpl::Vec3(d[0], d[1], d[2])) * R_ref);
  for (int c = 0; c < 3; ++c) r.pose[c] = phi[c];
  for (int k = 0; k < kThetaDims; ++k) r.pose[3 + k] = theta[k];
  for (int c = 0; c < 3; ++c) {
    r.pelvis[c] = p[c];
    r.transl[c] = r.pelvis[c] - J0[c];
  }
  std::copy(init.begin(), init.end(), r.init_pose);
  double e = 0, cs = 0, worst = -1, worst_c = 0;
  int seen = 0;
  for (int k = 0; k < keypoints; ++k) {
    const double c = conf[k];
    if (c <= 0) continue;
    const double ek = std::hypot(uv[k * 2] - obs[k * 2], uv[k * 2 + 1] - obs[k * 2 + 1]);
    e += c * ek;
    cs += c;
    ++seen;
    if (ek > worst) worst = ek, worst_c = c;
  }
  r.reprojection_px = cs > 0 ? e / cs : 0;
  r.reprojection_trimmed_px = seen >= 8 ? (e - worst_c * worst) / (cs - worst_c) : r.reprojection_px;
}

void rotate_root(double* pose, const smpl::Mat3& R) {
  const smpl::Vec3 w = smpl::matrix_to_axis_angle(R * smpl::axis_angle_to_matrix(smpl::Vec3(pose[0], pose[1], pose[2])));
  for (int c = 0; c < 3; ++c) pose[c] = w[c];
}

void rotate_fit(FrameFit& f, const smpl::Mat3& R, const double* J0) {
  const smpl::Mat3 Rt = R.transpose();
  rotate_root(f.pose, Rt);
  rotate_root(f.init_pose, Rt);
  const smpl::Vec3 p = Rt * smpl::Vec3(f.pelvis[0], f.pelvis[1], f.pelvis[2]);
  for (int c = 0; c < 3; ++c) {
    f.pelvis[c] = p[c];
    f.transl[c] = p[c] - J0[c];
  }
}

Fitter::Fitter(const smpl::BodyModel& model, const PointPrior* prior, std::vector<double> beta, FitOptions opt)
    : m_(&model),
      prior_(prior),
      beta_(std::move(beta)),
      opt_(opt),
      layer_(model),
      point_fitter_(model, std::min<int>(int(beta_.size()), model.B)) {
  if (beta_.empty() || int(beta_.size()) > model.B)
    throw std::invalid_argument("Fitter: beta must have 1 .. " + std::to_string(model.B) + " components");
  head_ = head_top_rows(model, beta_.data(), int(beta_.size()));
  if ((opt_.prior || opt_.init == InitSource::PriorSample) && !prior_)
    throw std::invalid_argument("Fitter: the prior is needed (point distillation or prior-sample init)");
  if (opt_.iterations < 0 || opt_.refresh_every < 1 || opt_.batch < 1 || opt_.sampler_steps < 1)
    throw std::invalid_argument("Fitter: bad iteration settings");
  if (!(opt_.lr_final >= 0 && opt_.lr_final <= 1)) throw std::invalid_argument("Fitter: lr_final must lie in [0, 1]");
}

std::vector<float> Fitter::sample(const std::vector<FrameInput>& frames, const std::vector<int>& idx, const std::vector<int>& hyp,
                                  int round, const float* start, FitTiming& timing) const {
  const int n = int(idx.size());
  std::vector<PriorCondition> cond(static_cast<size_t>(n));
  std::vector<uint64_t> seeds(static_cast<size_t>(n));
  for (int i = 0; i < n; ++i) {
    cond[size_t(i)] = make_condition(frames[size_t(idx[size_t(i)])].coco, frames[size_t(idx[size_t(i)])].K);
    seeds[size_t(i)] = stream(opt_.seed, idx[size_t(i)], round, hyp.empty() ? 0 : hyp[size_t(i)]);
  }
  SamplerOptions so;
  so.schedule.steps = opt_.sampler_steps;
  so.guidance = opt_.guidance;
  if (start) so.start_level = opt_.renoise_level;
  const double net0 = prior_->network_seconds();
  int calls = 0;
  std::vector<float> clouds = prior_->sample(n, cond.data(), beta_, so, seeds.data(), start, &calls);
  timing.network += prior_->network_seconds() - net0;
  timing.network_calls += calls;
  timing.network_rows += int64_t(calls) * n;
  return clouds;
}

std::vector<std::vector<double>> Fitter::prior_init(const std::vector<FrameInput>& frames, const std::vector<int>& idx,
                                                    const std::vector<int>& hyp, FitTiming& timing) const {
  const std::vector<float> clouds = sample(frames, idx, hyp, -1, nullptr, timing);
  const auto t0 = clock_type::now();
  const std::vector<PointFit> fits = fit_pose(point_fitter_, int(idx.size()), clouds.data(), beta_);
  timing.point_fitter += seconds_since(t0);
  std::vector<std::vector<double>> out;
  for (const PointFit& f : fits) out.emplace_back(f.pose, f.pose + kPoseDims);
  return out;
}

std::vector<double> Fitter::rest_start() const {
  // No prior: upright, facing the camera, in the model's rest pose.
  std::vector<double> p(kPoseDims, 0.0);
  const smpl::Vec3 a = smpl::matrix_to_axis_angle(facing_camera());
  for (int c = 0; c < 3; ++c) p[size_t(c)] = a[c];
  return p;
}

void Fitter::fit_chains(const std::vector<FrameInput>& frames, const std::vector<int>& good, std::vector<FrameFit>& out, FitTiming& timing,
                        const std::function<void(int, int)>& progress) const {
  const int n = int(good.size());
  const int chains = std::max(1, std::min(opt_.batch, n / std::max(1, opt_.min_chain)));
  // Chain c holds good[first[c], first[c + 1]); step i fits the i-th frame of every chain.
  std::vector<int> first(size_t(chains) + 1);
  for (int c = 0; c <= chains; ++c) first[size_t(c)] = int(int64_t(c) * n / chains);
  std::vector<std::vector<double>> prev(static_cast<size_t>(chains));
  int done = 0;
  for (int i = 0; done < n; ++i) {
    std::vector<int> idx, fresh, chain;
    for (int c = 0; c < chains; ++c)
      if (first[size_t(c)] + i < first[size_t(c) + 1]) {
        idx.push_back(good[size_t(first[size_t(c)] + i)]);
        chain.push_back(c);
        if (i == 0) fresh.push_back(idx.back());
      }
    std::vector<std::vector<double>> init;
    if (i == 0)
      init = prior_ ? prior_init(frames, fresh, {}, timing) : std::vector<std::vector<double>>(fresh.size(), rest_start());
    else
      for (int c : chain) init.push_back(prev[size_t(c)]);
    fit_batch(frames, idx, out, init, timing);
    for (size_t r = 0; r < idx.size(); ++r) prev[size_t(chain[r])].assign(out[size_t(idx[r])].pose, out[size_t(idx[r])].pose + kPoseDims);
    done += int(idx.size());
    if (progress) progress(done, n);
  }
}

std::vector<FrameFit> Fitter::fit(const std::vector<FrameInput>& frames, FitTiming* timing_out,
                                  const std::function<void(int, int)>& progress) const {
  const auto t0 = clock_type::now();
  FitTiming timing;
  std::vector<FrameFit> out(frames.size());
  std::vector<int> good;
  for (size_t i = 0; i < frames.size(); ++i)
    if (has_usable_keypoints(frames[i])) good.push_back(int(i));
  if (opt_.init == InitSource::Previous) {
    fit_chains(frames, good, out, timing, progress);
  } else {
    for (size_t b = 0; b < good.size(); b += size_t(opt_.batch)) {
      const std::vector<int> idx(good.begin() + long(b), good.begin() + long(std::min(good.size(), b + size_t(opt_.batch))));
      std::vector<std::vector<double>> init;
      if (opt_.init == InitSource::PriorSample && (opt_.hypotheses > 1 || opt_.hypothesis_warmup > 0)) {
        fit_hypotheses(frames, idx, out, timing);
        if (progress) progress(int(b + idx.size()), int(good.size()));
        continue;
      }
      if (opt_.init == InitSource::PriorSample) {
        init = prior_init(frames, idx, {}, timing);
      } else {
        for (int f : idx) {
          if (!frames[size_t(f)].has_init) throw std::invalid_argument("Fitter: frame " + std::to_string(f) + " has no initial pose");
          init.emplace_back(frames[size_t(f)].init_pose, frames[size_t(f)].init_pose + kPoseDims);
        }
      }
      fit_batch(frames, idx, out, init, timing);
      if (progress) progress(int(b + idx.size()), int(good.size()));
    }
  }
  timing.frames = int(good.size());
  timing.total = seconds_since(t0);
  if (timing_out) *timing_out = timing;
  return out;
}

// One batch of frames fitted together on one tape: the parameters (root delta, theta,
// pelvis) and their optimiser, each frame's constants, and the distillation targets.
class Fitter::FitState {
 public:
  // The loss of one forward pass, per frame ([N] each; point and angle undefined until
  // the first distillation round, or without the prior / the angle term): the backward
  // runs on the sum of `total`, the final report reads the terms frame by frame.
  struct Terms {
    Tensor<float> uv;  // [N, kFitKeypoints, 2] pixels
    Tensor<float> data, point, angle, total;
  };

  // hyp[i]: row i's hypothesis (its streams; empty: all 0).
  FitState(const Fitter& fitter, const std::vector<FrameInput>& frames, std::vector<int> idx, std::vector<int> hyp,
           std::vector<std::vector<double>> init, FitTiming& timing);
  // The rows `rows` of `from` going on alone: parameters, optimiser state, constants and
  // targets copied.
  FitState(const FitState& from, const std::vector<int>& rows);
  // The fitting objective per row at iteration it (all keypoints: data + L_p + L_a).
  std::vector<double> objective(int it);
  // The tape for iteration it (its keypoint schedule, or stage >= 0: that stage): the body
  // model, then the terms.
  Terms forward(int it, int stage = -1);
  // One Adam step on the loss of iteration it.
  void step(int it);
  // The refresh before iteration it: the pelvis re-solved if due (resolves_at), then a
  // distillation round (the points re-noised and denoised into the targets x0, which the
  // point fitter reads as the angle term's targets).
  void refresh(int it);
  // The final state's parameters, reprojection error and loss terms into out.
  void finish(std::vector<FrameFit>& out);
  // Row i (made from all's row i * K) set to the mean of all's rows i * K .. i * K + K - 1:
  // the root rotation and each joint's by the chordal mean, p by the mean
  // (FitOptions::hypothesis_mean).
  void set_mean(const FitState& all, int K);

 private:
  const Fitter& f_;
  const FitOptions& opt_;
  const std::vector<FrameInput>& frames_;
  const std::vector<int> idx_, hyp_;
  const std::vector<std::vector<double>> init_;
  FitTiming& timing_;
  const int N;
  // Per frame constants: the reference rotation, intrinsics, observations, box side, and
  // the robust term's 1 / sigma (pixels; FitOptions::robust_sigma).
  std::vector<float> Rref_, K4_, obs_, conf_, side_, inv_sigma_;
  std::vector<smpl::Mat3> Rref_m_;
  std::vector<float> beta_f_, wpoint_;
  nn::ParamStore<float> ps_;
  int id_delta_ = 0, id_theta_ = 0, id_p_ = 0;
  std::unique_ptr<optim::Adam<float>> adam_;
  nn::Tape<float> tp_;
  std::vector<float> current_;            // [N, 283, 3] the last forward's points
  std::vector<float> wk_;                 // [N, kFitKeypoints, 2] the last forward's data weights
  std::vector<float> wr_;                 // [N, kFitKeypoints] the same per keypoint, for the robust term
  std::vector<float> x0_;                 // [N, 283, 3] pelvis-relative targets (empty before the first round)
  std::vector<float> delta_g_, theta_g_;  // the targets' root delta and theta

  void init_frame(int i);
  void setup_optimiser();
  // Frame i's robust scale in pixels (0: the robust term off).
  double sigma_px(int i) const { return inv_sigma_[size_t(i)] > 0 ? 1.0 / double(inv_sigma_[size_t(i)]) : 0.0; }
  int schedule_stage(int it) const;
  Tensor<float> point_term(const Tensor<float>& X);
  Tensor<float> angle_term();
  // p re-solved from the current points, the rotations held, where the solve succeeds.
  void resolve_pelvis();
  void denoise_targets(int round);
  void fit_targets();
};

Fitter::FitState::FitState(const Fitter& fitter, const std::vector<FrameInput>& frames, std::vector<int> idx, std::vector<int> hyp,
                           std::vector<std::vector<double>> init, FitTiming& timing)
    : f_(fitter),
      opt_(fitter.opt_),
      frames_(frames),
      idx_(std::move(idx)),
      hyp_(std::move(hyp)),
      init_(std::move(init)),
      timing_(timing),
      N(int(idx_.size())),
      Rref_(size_t(N) * 9),
      K4_(size_t(N) * 4),
      obs_(size_t(N) * kFitKeypoints * 2),
      conf_(size_t(N) * kFitKeypoints),
      side_(static_cast<size_t>(N)),
      inv_sigma_(static_cast<size_t>(N)),
      Rref_m_(static_cast<size_t>(N)),
      beta_f_(fitter.beta_.begin(), fitter.beta_.end()),
      wpoint_(static_cast<size_t>(kPoints)),
      current_(size_t(N) * kPoints * 3),
      wk_(size_t(N) * kFitKeypoints * 2),
      wr_(size_t(N) * kFitKeypoints),
      delta_g_(size_t(N) * 3),
      theta_g_(size_t(N) * kThetaDims) {
  setup_optimiser();
  for (int i = 0; i < N; ++i) init_frame(i);
}

void Fitter::FitState::setup_optimiser() {
  id_delta_ = ps_.add("delta", Shape{N, 3});
  id_theta_ = ps_.add("theta", Shape{N, kJoints - 1, 3});
  id_p_ = ps_.add("p", Shape{N, 3});
  ps_.allocate();
  adam_ = std::make_unique<optim::Adam<float>>(ps_, optim::AdamConfig{});
  adam_->add_group({id_theta_}, opt_.lr_theta);
  adam_->add_group({id_delta_}, opt_.lr_phi);
  adam_->add_group({id_p_}, opt_.lr_p);
  // Point weights of L_p: mean over the 24 joints + 0.1 x mean over the 259 vertices.
  for (int k = 0; k < kPoints; ++k)
    wpoint_[size_t(k)] = (k >= kPelvis && k < kPelvis + kJoints) ? 1.f / kJoints : 0.1f / float(kPoints - kJoints);
}

namespace {

// Rows `rows` of a per-row array of `width` values per row.
template <typename V>
V pick_rows(const V& a, const std::vector<int>& rows, size_t width) {
  V out;
  if (a.empty()) return out;
  out.reserve(rows.size() * width);
  for (int r : rows)
    out.insert(out.end(), a.begin() + std::ptrdiff_t(size_t(r) * width), a.begin() + std::ptrdiff_t(size_t(r + 1) * width));
  return out;
}

}  // namespace

Fitter::FitState::FitState(const FitState& from, const std::vector<int>& rows)
    : f_(from.f_),
      opt_(from.opt_),
      frames_(from.frames_),
      idx_(pick_rows(from.idx_, rows, 1)),
      hyp_(pick_rows(from.hyp_, rows, 1)),
      init_(pick_rows(from.init_, rows, 1)),
      timing_(from.timing_),
      N(int(rows.size())),
      Rref_(pick_rows(from.Rref_, rows, 9)),
      K4_(pick_rows(from.K4_, rows, 4)),
      obs_(pick_rows(from.obs_, rows, kFitKeypoints * 2)),
      conf_(pick_rows(from.conf_, rows, kFitKeypoints)),
      side_(pick_rows(from.side_, rows, 1)),
      inv_sigma_(pick_rows(from.inv_sigma_, rows, 1)),
      Rref_m_(pick_rows(from.Rref_m_, rows, 1)),
      beta_f_(from.beta_f_),
      wpoint_(static_cast<size_t>(kPoints)),
      current_(pick_rows(from.current_, rows, kPoints * 3)),
      wk_(size_t(N) * kFitKeypoints * 2),
      wr_(size_t(N) * kFitKeypoints),
      x0_(pick_rows(from.x0_, rows, kPoints * 3)),
      delta_g_(pick_rows(from.delta_g_, rows, 3)),
      theta_g_(pick_rows(from.theta_g_, rows, kThetaDims)) {
  setup_optimiser();
  // The parameters and Adam's moments, row by row (each parameter is [rows, ...]).
  std::vector<float> m(size_t(ps_.size())), v(size_t(ps_.size()));
  for (int id : {id_delta_, id_theta_, id_p_}) {
    const auto& dst = ps_.entry(id);
    const auto& src = from.ps_.entry(id);
    const int64_t w = dst.shape.numel() / N;
    for (int i = 0; i < N; ++i) {
      const int64_t a = src.offset + int64_t(rows[size_t(i)]) * w, b = dst.offset + int64_t(i) * w;
      std::copy(from.ps_.values() + a, from.ps_.values() + a + w, ps_.values() + b);
      std::copy(from.adam_->m().begin() + a, from.adam_->m().begin() + a + w, m.begin() + b);
      std::copy(from.adam_->v().begin() + a, from.adam_->v().begin() + a + w, v.begin() + b);
    }
  }
  adam_->set_state(from.adam_->steps(), m, v, adam_->vmax());
}

std::vector<double> Fitter::FitState::objective(int it) {
  nn::NoGrad<float> ng(tp_);
  const Terms t = forward(it, 2);
  std::vector<double> o(static_cast<size_t>(N));
  for (int i = 0; i < N; ++i) o[size_t(i)] = t.total.data[i];
  return o;
}

void Fitter::FitState::init_frame(int i) {
  const FrameInput& f = frames_[size_t(idx_[size_t(i)])];
  const std::vector<double>& pose = init_[size_t(i)];
  Rref_m_[size_t(i)] = smpl::axis_angle_to_matrix(smpl::Vec3(pose[0], pose[1], pose[2]));
  for (int k = 0; k < 9; ++k) Rref_[size_t(i * 9 + k)] = float(Rref_m_[size_t(i)](k / 3, k % 3));
  for (int k = 0; k < kThetaDims; ++k) ps_.get(id_theta_).data[i * kThetaDims + k] = float(pose[size_t(3 + k)]);
  keypoint_rows(f, &K4_[size_t(i) * 4], &obs_[size_t(i) * kFitKeypoints * 2], &conf_[size_t(i) * kFitKeypoints], true);
  float box[4];
  side_[size_t(i)] = person_box(f.coco, box) ? std::max(box[2], 1.f) : float(std::max(f.K.width, f.K.height));
  inv_sigma_[size_t(i)] = opt_.robust_sigma > 0 ? float(1 / robust_sigma_px(f.coco, f.K, opt_.robust_sigma)) : 0.f;
  // p from the projection equations with the initial pose.
  const double zero_t[3] = {0, 0, 0};
  const std::vector<double> pts = f_.point_fitter_.points(pose.data(), zero_t, f_.beta_);
  double p[3] = {0, 0, 5};
  pelvis_from_points(pts.data(), f, p, sigma_px(i));
  if (!(p[2] > 0.1)) p[2] = 5;  // behind the camera: start in front
  for (int c = 0; c < 3; ++c) ps_.get(id_p_).data[i * 3 + c] = float(p[c]);
}

int Fitter::FitState::schedule_stage(int it) const {
  if (!opt_.keypoint_schedule || opt_.iterations == 0) return 2;
  return 4 * it < opt_.iterations ? 0 : 2 * it < opt_.iterations ? 1 : 2;
}

// L_p per frame: lambda_prior lambda_p sum_k w_k |rel_k - x0_k| of the pelvis-relative points.
Tensor<float> Fitter::FitState::point_term(const Tensor<float>& X) {
  nn::Tape<float>& tp = tp_;
  const Tensor<float> rel = nn::sub(tp, X, nn::slice(tp, X, 1, kPelvis, kPelvis + 1));
  const Tensor<float> d = nn::sub(tp, rel, tp.constant(Shape{N, kPoints, 3}, x0_.data()));
  const Tensor<float> dist = nn::sqrt(tp, nn::scale(tp, nn::sum(tp, nn::square(tp, d), 2), 1.0, 1e-12));
  const Tensor<float> weighted = nn::mul(tp, dist, tp.constant(Shape{1, kPoints}, wpoint_.data()));
  return nn::scale(tp, nn::sum(tp, weighted, 1), opt_.lambda_prior * opt_.lambda_p);
}

// L_a per frame: lambda_prior (lambda_phi |delta_g - delta| + lambda_theta |theta_g - theta|).
Tensor<float> Fitter::FitState::angle_term() {
  nn::Tape<float>& tp = tp_;
  auto norm_rows = [&](const Tensor<float>& a, const std::vector<float>& b, int cols) {
    const Tensor<float> diff = nn::sub(tp, nn::reshape(tp, a, Shape{N, cols}), tp.constant(Shape{N, cols}, b.data()));
    return nn::sqrt(tp, nn::scale(tp, nn::sum(tp, nn::square(tp, diff), 1), 1.0, 1e-12));
  };
  return nn::add(tp, nn::scale(tp, norm_rows(ps_.get(id_delta_), delta_g_, 3), opt_.lambda_prior * opt_.lambda_phi),
                 nn::scale(tp, norm_rows(ps_.get(id_theta_), theta_g_, kThetaDims), opt_.lambda_prior * opt_.lambda_theta));
}

Fitter::FitState::Terms Fitter::FitState::forward(int it, int stage_override) {
  nn::Tape<float>& tp = tp_;
  const auto t_body = clock_type::now();
  tp.reset();
  const Tensor<float> beta = tp.constant(Shape{1, int(beta_f_.size())}, beta_f_.data());
  const Tensor<float> pose = nn::concat(tp, {tp.zeros(Shape{N, 1, 3}), ps_.get(id_theta_)}, 1);
  const Tensor<float> X = place_in_camera(tp, f_.layer_.points(tp, beta, pose), kPelvis, ps_.get(id_delta_),
                                          tp.constant(Shape{N, 3, 3}, Rref_.data()), ps_.get(id_p_));
  std::copy(X.data, X.data + X.numel(), current_.begin());
  const auto t_losses = clock_type::now();
  timing_.body_model += std::chrono::duration<double>(t_losses - t_body).count();
  const int stage = stage_override >= 0 ? stage_override : schedule_stage(it);
  for (int i = 0; i < N; ++i)
    for (int k = 0; k < kFitKeypoints; ++k) {
      const float w = scheduled(k, stage) ? float(opt_.lambda_data) * conf_[size_t(i * kFitKeypoints + k)] / side_[size_t(i)] : 0.f;
      wk_[size_t((i * kFitKeypoints + k) * 2)] = wk_[size_t((i * kFitKeypoints + k) * 2 + 1)] = w;
      wr_[size_t(i * kFitKeypoints + k)] = w;
    }
  Terms t;
  t.uv = project_points(tp, fit_rows(tp, nn::slice(tp, X, 1, kPelvis, kPoints), f_.head_), tp.constant(Shape{N, 4}, K4_.data()));
  const Tensor<float> obs = tp.constant(Shape{N, kFitKeypoints, 2}, obs_.data());
  t.data = opt_.robust_sigma > 0 ? keypoint_robust(tp, t.uv, obs, tp.constant(Shape{N, kFitKeypoints}, wr_.data()),
                                                   tp.constant(Shape{N, 1}, inv_sigma_.data()))
                                 : keypoint_l1(tp, t.uv, obs, tp.constant(Shape{N, kFitKeypoints, 2}, wk_.data()));
  t.total = t.data;
  if (opt_.prior && !x0_.empty()) {
    t.point = point_term(X);
    t.total = nn::add(tp, t.total, t.point);
    if (opt_.angle_term) {
      t.angle = angle_term();
      t.total = nn::add(tp, t.total, t.angle);
    }
  }
  timing_.losses += seconds_since(t_losses);
  return t;
}

void Fitter::FitState::step(int it) {
  // The rates' cosine decay (FitOptions::lr_final): with point distillation from prior-sample starts only.
  if (opt_.prior && opt_.init == InitSource::PriorSample && opt_.lr_final != 1)
    adam_->lr_scale = optim::cosine_decay(opt_.iterations > 1 ? double(it) / (opt_.iterations - 1) : 1.0, opt_.lr_final);
  const Terms t = forward(it);
  const auto t_backward = clock_type::now();
  adam_->zero_grad();
  tp_.backward(nn::sum_all(tp_, t.total));
  const auto t_step = clock_type::now();
  timing_.backward += std::chrono::duration<double>(t_step - t_backward).count();
  adam_->step();
  timing_.optimiser += seconds_since(t_step);
}

void Fitter::FitState::resolve_pelvis() {
  for (int i = 0; i < N; ++i) {
    double p[3];
    if (pelvis_from_points(&current_[size_t(i) * kPoints * 3], frames_[size_t(idx_[size_t(i)])], p, sigma_px(i)) && p[2] > 0.1)
      for (int c = 0; c < 3; ++c) ps_.get(id_p_).data[i * 3 + c] = float(p[c]);
  }
}

void Fitter::FitState::set_mean(const FitState& all, int K) {
  const float* delta = all.ps_.get(all.id_delta_).data;
  const float* theta = all.ps_.get(all.id_theta_).data;
  const float* p = all.ps_.get(all.id_p_).data;
  auto rot = [](const float* a) { return smpl::axis_angle_to_matrix(smpl::Vec3(a[0], a[1], a[2])); };
  for (int i = 0; i < N; ++i) {
    smpl::Mat3 root = smpl::Mat3::Zero();
    double pm[3] = {0, 0, 0};
    for (int h = 0; h < K; ++h) {
      const int r = i * K + h;
      root += rot(delta + r * 3) * all.Rref_m_[size_t(r)];
      for (int c = 0; c < 3; ++c) pm[c] += double(p[r * 3 + c]) / K;
    }
    const smpl::Vec3 d = smpl::matrix_to_axis_angle(smpl::project_to_so3(root) * Rref_m_[size_t(i)].transpose());
    for (int c = 0; c < 3; ++c) {
      ps_.get(id_delta_).data[i * 3 + c] = float(d[c]);
      ps_.get(id_p_).data[i * 3 + c] = float(pm[c]);
    }
    for (int j = 0; j < kThetaDims / 3; ++j) {
      smpl::Mat3 sum = smpl::Mat3::Zero();
      for (int h = 0; h < K; ++h) sum += rot(theta + (i * K + h) * kThetaDims + j * 3);
      const smpl::Vec3 a = smpl::matrix_to_axis_angle(smpl::project_to_so3(sum));
      for (int c = 0; c < 3; ++c) ps_.get(id_theta_).data[i * kThetaDims + j * 3 + c] = float(a[c]);
    }
  }
}

// The pelvis-relative current points -> re-noised, denoised targets x0 (pelvis-relative).
void Fitter::FitState::denoise_targets(int round) {
  std::vector<float> rel(current_.size());
  for (int i = 0; i < N; ++i) {
    const float* x = &current_[size_t(i) * kPoints * 3];
    for (int k = 0; k < kPoints; ++k)
      for (int c = 0; c < 3; ++c) rel[size_t((i * kPoints + k) * 3 + c)] = x[k * 3 + c] - x[kPelvis * 3 + c];
  }
  x0_ = f_.sample(frames_, idx_, hyp_, round, rel.data(), timing_);
  // Re-express x0 pelvis-relative (the sampler's pelvis is not exactly 0).
  for (int i = 0; i < N; ++i) {
    float* x = &x0_[size_t(i) * kPoints * 3];
    for (int k = kPoints - 1; k >= 0; --k)
      for (int c = 0; c < 3; ++c) x[k * 3 + c] -= k == kPelvis ? 0.f : x[kPelvis * 3 + c];
    for (int c = 0; c < 3; ++c) x[kPelvis * 3 + c] = 0.f;
  }
}

// The point fitter's reading of the targets: the angle term's root delta (about R_ref) and theta.
void Fitter::FitState::fit_targets() {
  const auto t0 = clock_type::now();
  const std::vector<PointFit> g = fit_pose(f_.point_fitter_, N, x0_.data(), f_.beta_);
  for (int i = 0; i < N; ++i) {
    const smpl::Mat3 Rg = smpl::axis_angle_to_matrix(smpl::Vec3(g[size_t(i)].pose[0], g[size_t(i)].pose[1], g[size_t(i)].pose[2]));
    const smpl::Vec3 dg = smpl::matrix_to_axis_angle(Rg * Rref_m_[size_t(i)].transpose());
    for (int c = 0; c < 3; ++c) delta_g_[size_t(i * 3 + c)] = float(dg[c]);
    for (int k = 0; k < kThetaDims; ++k) theta_g_[size_t(i * kThetaDims + k)] = float(g[size_t(i)].pose[3 + k]);
  }
  timing_.point_fitter += seconds_since(t0);
}

void Fitter::FitState::refresh(int it) {
  {
    nn::NoGrad<float> ng(tp_);
    forward(it);  // the current points
  }
  if (resolves_at(opt_, it)) resolve_pelvis();
  if (!opt_.prior) return;
  denoise_targets(it / opt_.refresh_every);
  if (opt_.angle_term) fit_targets();
}

void Fitter::FitState::finish(std::vector<FrameFit>& out) {
  nn::NoGrad<float> ng(tp_);
  const Terms t = forward(opt_.iterations);
  const std::vector<double> J0 = f_.m_->shaped_joints(f_.beta_.data(), int(f_.beta_.size()));
  for (int i = 0; i < N; ++i) {
    FrameFit& r = out[size_t(idx_[size_t(i)])];
    finish_frame(r, ps_.get(id_delta_).data + i * 3, Rref_m_[size_t(i)], ps_.get(id_theta_).data + i * kThetaDims,
                 ps_.get(id_p_).data + i * 3, J0.data(), t.uv.data + i * kFitKeypoints * 2, &obs_[size_t(i) * kFitKeypoints * 2],
                 &conf_[size_t(i) * kFitKeypoints], init_[size_t(i)], kFitKeypoints);
    r.data = t.data.data[i];
    r.hypothesis = hyp_.empty() ? 0 : hyp_[size_t(i)];
    r.point_loss = t.point.data ? t.point.data[i] : 0;
    r.angle_loss = t.angle.data ? t.angle.data[i] : 0;
  }
}

void Fitter::run(FitState& s, int from, int to) const {
  for (int it = from; it < to; ++it) {
    if (it % opt_.refresh_every == 0 && (opt_.prior || resolves_at(opt_, it))) s.refresh(it);
    s.step(it);
  }
}

void Fitter::fit_batch(const std::vector<FrameInput>& frames, const std::vector<int>& idx, std::vector<FrameFit>& out,
                       const std::vector<std::vector<double>>& init, FitTiming& timing) const {
  FitState s(*this, frames, idx, {}, init, timing);
  run(s, 0, opt_.iterations);
  s.finish(out);
}

void Fitter::fit_hypotheses(const std::vector<FrameInput>& frames, const std::vector<int>& idx, std::vector<FrameFit>& out,
                            FitTiming& timing) const {
  const int K = opt_.hypotheses, n = int(idx.size());
  std::vector<int> rows_idx, rows_hyp;  // row i * K + h: frame idx[i], hypothesis h
  for (int i = 0; i < n; ++i)
    for (int h = 0; h < K; ++h) {
      rows_idx.push_back(idx[size_t(i)]);
      rows_hyp.push_back(h);
    }
  if (opt_.hypothesis_average) {
    // The mean of each frame's K sampled clouds (pelvis-relative), read by the point fitter.
    const std::vector<float> clouds = sample(frames, rows_idx, rows_hyp, -1, nullptr, timing);
    const size_t per = size_t(kPoints) * 3;
    std::vector<float> mean(size_t(n) * per, 0.f);
    for (int i = 0; i < n; ++i)
      for (int h = 0; h < K; ++h) {
        const float* c = &clouds[size_t(i * K + h) * per];
        for (size_t k = 0; k < per; ++k) mean[size_t(i) * per + k] += (c[k] - c[kPelvis * 3 + k % 3]) / float(K);
      }
    const auto t0 = clock_type::now();
    const std::vector<PointFit> fits = fit_pose(point_fitter_, n, mean.data(), beta_);
    timing.point_fitter += seconds_since(t0);
    std::vector<std::vector<double>> init;
    for (const PointFit& f : fits) init.emplace_back(f.pose, f.pose + kPoseDims);
    fit_batch(frames, idx, out, init, timing);
    return;
  }
  std::vector<std::vector<double>> init = prior_init(frames, rows_idx, rows_hyp, timing);
  FitState all(*this, frames, rows_idx, rows_hyp, std::move(init), timing);
  if (opt_.hypothesis_mean && K > 1) {
    run(all, 0, opt_.iterations);
    std::vector<int> first(static_cast<size_t>(n));
    for (int i = 0; i < n; ++i) first[size_t(i)] = i * K;
    FitState s(all, first);
    s.set_mean(all, K);
    s.finish(out);
    return;
  }
  const int warm = std::max(0, std::min(opt_.hypothesis_warmup, opt_.iterations));
  run(all, 0, warm);
  const std::vector<double> o = all.objective(warm);
  std::vector<int> best(static_cast<size_t>(n));
  for (int i = 0; i < n; ++i) {
    int b = i * K;
    for (int r = i * K + 1; r < (i + 1) * K; ++r)  // the lowest; a non-finite objective never wins
      if (std::isfinite(o[size_t(r)]) && (!std::isfinite(o[size_t(b)]) || o[size_t(r)] < o[size_t(b)])) b = r;
    best[size_t(i)] = b;
  }
  FitState s(all, best);
  run(s, warm, opt_.iterations);
  s.finish(out);
}

}  // namespace phd
