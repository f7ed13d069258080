#include "phd/fit/fit.h"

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
using clock_type = std::chrono::steady_clock;

namespace {

constexpr int kPelvis = smpl::kSurface;  // the pelvis joint among the 283 points

double seconds_since(clock_type::time_point t0) { return std::chrono::duration<double>(clock_type::now() - t0).count(); }

// One stream per (seed, frame, round), whatever the batch a frame is in.
uint64_t stream(uint64_t seed, int frame, int round) {
  uint64_t z = seed * 0x9E3779B97F4A7C15ULL + uint64_t(frame) * 0xBF58476D1CE4E5B9ULL + uint64_t(round + 1) * 0x94D049BB133111EBULL;
  z ^= z >> 31;
  z *= 0xD6E8FEB86659FD93ULL;
  return z ^ (z >> 32);
}

// The keypoint schedule: 0 torso only, 1 + head, elbows and knees, 2 all.
bool scheduled(int k, int stage) {
  if (stage >= 2) return true;
  const bool torso = k == 5 || k == 6 || k == 11 || k == 12;
  const bool middle = k <= 4 || k == 7 || k == 8 || k == 13 || k == 14;
  return torso || (stage == 1 && middle);
}

}  // namespace

bool has_usable_keypoints(const FrameInput& f) {
  int seen = 0;
  for (int k = 0; k < 17; ++k) {
    const float* p = f.coco + k * 3;
    if (std::isfinite(p[0]) && std::isfinite(p[1]) && std::isfinite(p[2]) && p[2] > 0) ++seen;
  }
  return seen >= 2;
}

void finish_frame(FrameFit& r, const float* d, const smpl::Mat3& R_ref, const float* theta, const float* p, const double* J0,
                  const float* uv, const float* obs, const float* conf, const std::vector<double>& init) {
  r.ok = true;
  const smpl::Vec3 phi = smpl::matrix_to_axis_angle(smpl::axis_angle_to_matrix(smpl::Vec3(d[0], d[1], d[2])) * R_ref);
  for (int c = 0; c < 3; ++c) r.pose[c] = phi[c];
  for (int k = 0; k < 69; ++k) r.pose[3 + k] = theta[k];
  for (int c = 0; c < 3; ++c) {
    r.pelvis[c] = p[c];
    r.transl[c] = r.pelvis[c] - J0[c];
  }
  std::copy(init.begin(), init.end(), r.init_pose);
  double e = 0, cs = 0;
  for (int k = 0; k < 17; ++k) {
    const double c = conf[k];
    if (c <= 0) continue;
    e += c * std::hypot(uv[k * 2] - obs[k * 2], uv[k * 2 + 1] - obs[k * 2 + 1]);
    cs += c;
  }
  r.reprojection_px = cs > 0 ? e / cs : 0;
}

Fitter::Fitter(const smpl::BodyModel& model, const PointPrior* prior, std::vector<double> beta, FitOptions opt)
    : m_(&model), prior_(prior), beta_(std::move(beta)), opt_(opt), layer_(model), fitter_(model, std::min<int>(int(beta_.size()), model.B)) {
  if (beta_.empty() || int(beta_.size()) > model.B) throw std::invalid_argument("Fitter: beta must have 1 .. " + std::to_string(model.B) + " components");
  if ((opt_.prior || opt_.init == InitSource::PriorSample) && !prior_) throw std::invalid_argument("Fitter: the prior is needed (point distillation or prior-sample init)");
  if (opt_.iterations < 0 || opt_.refresh_every < 1 || opt_.batch < 1) throw std::invalid_argument("Fitter: bad iteration settings");
}

std::vector<std::vector<double>> Fitter::prior_init(const std::vector<FrameInput>& frames, const std::vector<int>& idx,
                                                    FitTiming& timing) const {
  const int n = int(idx.size());
  std::vector<PriorCondition> cond(static_cast<size_t>(n));
  std::vector<uint64_t> seeds(static_cast<size_t>(n));
  for (int i = 0; i < n; ++i) {
    cond[size_t(i)] = make_condition(frames[size_t(idx[size_t(i)])].coco, frames[size_t(idx[size_t(i)])].K);
    seeds[size_t(i)] = stream(opt_.seed, idx[size_t(i)], -1);
  }
  SamplerOptions so;
  so.schedule.steps = opt_.sampler_steps;
  so.guidance = opt_.guidance;
  const double net0 = prior_->network_seconds();
  int calls = 0;
  const std::vector<float> clouds = prior_->sample(n, cond.data(), beta_, so, seeds.data(), nullptr, &calls);
  timing.network += prior_->network_seconds() - net0;
  timing.network_calls += calls;
  const auto t0 = clock_type::now();
  PointFitOptions po;
  po.fit_shape = false;
  po.beta_ref = beta_;
  const std::vector<PointFit> fits = fitter_.fit_batch(n, clouds.data(), nullptr, {po});
  timing.point_fitter += seconds_since(t0);
  std::vector<std::vector<double>> out;
  for (const PointFit& f : fits) out.emplace_back(f.pose, f.pose + 72);
  return out;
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
    std::vector<double> prev;
    for (const int& f : good) {
      std::vector<std::vector<double>> init;
      if (prev.empty()) {
        if (prior_) {
          init = prior_init(frames, {f}, timing);
        } else {
          // No prior: upright, facing the camera, in the model's rest pose.
          std::vector<double> p(72, 0.0);
          const smpl::Vec3 a = smpl::matrix_to_axis_angle(facing_camera());
          for (int c = 0; c < 3; ++c) p[size_t(c)] = a[c];
          init.push_back(p);
        }
      } else {
        init.push_back(prev);
      }
      fit_batch(frames, {f}, out, init, timing);
      prev.assign(out[size_t(f)].pose, out[size_t(f)].pose + 72);
      if (progress) progress(int(&f - good.data()) + 1, int(good.size()));
    }
  } else {
    for (size_t b = 0; b < good.size(); b += size_t(opt_.batch)) {
      const std::vector<int> idx(good.begin() + long(b), good.begin() + long(std::min(good.size(), b + size_t(opt_.batch))));
      std::vector<std::vector<double>> init;
      if (opt_.init == InitSource::PriorSample) {
        init = prior_init(frames, idx, timing);
      } else {
        for (int f : idx) {
          if (!frames[size_t(f)].has_init) throw std::invalid_argument("Fitter: frame " + std::to_string(f) + " has no initial pose");
          init.emplace_back(frames[size_t(f)].init_pose, frames[size_t(f)].init_pose + 72);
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

void Fitter::fit_batch(const std::vector<FrameInput>& frames, const std::vector<int>& idx, std::vector<FrameFit>& out,
                       const std::vector<std::vector<double>>& init, FitTiming& timing) const {
  const smpl::BodyModel& m = *m_;
  const int N = int(idx.size()), P = smpl::kPoints, nb = int(beta_.size());
  const std::vector<double> J0 = m.shaped_joints(beta_.data(), nb);

  // Per frame constants: the reference rotation, intrinsics, observations, box side.
  std::vector<float> Rref(size_t(N) * 9), K4(size_t(N) * 4), obs(size_t(N) * 34), conf(size_t(N) * 17), side(static_cast<size_t>(N));
  std::vector<smpl::Mat3> Rref_m(static_cast<size_t>(N));
  nn::ParamStore<float> ps;
  const int id_delta = ps.add("delta", Shape{N, 3});
  const int id_theta = ps.add("theta", Shape{N, 23, 3});
  const int id_p = ps.add("p", Shape{N, 3});
  ps.allocate();
  const std::vector<double> zero_t = {0, 0, 0};
  for (int i = 0; i < N; ++i) {
    const FrameInput& f = frames[size_t(idx[size_t(i)])];
    const std::vector<double>& pose = init[size_t(i)];
    Rref_m[size_t(i)] = smpl::axis_angle_to_matrix(smpl::Vec3(pose[0], pose[1], pose[2]));
    for (int k = 0; k < 9; ++k) Rref[size_t(i * 9 + k)] = float(Rref_m[size_t(i)](k / 3, k % 3));
    for (int k = 0; k < 69; ++k) ps.get(id_theta).data[i * 69 + k] = float(pose[size_t(3 + k)]);
    K4[size_t(i * 4)] = float(f.K.fx);
    K4[size_t(i * 4 + 1)] = float(f.K.fy);
    K4[size_t(i * 4 + 2)] = float(f.K.cx);
    K4[size_t(i * 4 + 3)] = float(f.K.cy);
    for (int k = 0; k < 17; ++k) {
      const float* p = f.coco + k * 3;
      const bool ok = std::isfinite(p[0]) && std::isfinite(p[1]) && std::isfinite(p[2]) && p[2] > 0;
      obs[size_t(i * 34 + k * 2)] = ok ? p[0] : 0.f;
      obs[size_t(i * 34 + k * 2 + 1)] = ok ? p[1] : 0.f;
      conf[size_t(i * 17 + k)] = ok ? p[2] : 0.f;
    }
    float box[4];
    side[size_t(i)] = person_box(f.coco, box) ? std::max(box[2], 1.f) : float(std::max(f.K.width, f.K.height));
    // p from the projection equations with the initial pose.
    const std::vector<double> pts = fitter_.points(pose.data(), zero_t.data(), beta_);
    double rel[45 * 3], p[3] = {0, 0, 5};
    for (int j = 0; j < 45; ++j)
      for (int c = 0; c < 3; ++c) rel[j * 3 + c] = pts[size_t((kPelvis + j) * 3 + c)] - pts[size_t(kPelvis * 3 + c)];
    solve_pelvis(rel, f.coco, f.K, p);
    if (!(p[2] > 0.1)) p[2] = 5;  // behind the camera: start in front
    for (int c = 0; c < 3; ++c) ps.get(id_p).data[i * 3 + c] = float(p[c]);
  }
  optim::AdamConfig cfg;
  optim::Adam<float> adam(ps, cfg);
  adam.add_group({id_theta}, opt_.lr_theta);
  adam.add_group({id_delta}, opt_.lr_phi);
  adam.add_group({id_p}, opt_.lr_p);

  std::vector<float> beta_f(beta_.begin(), beta_.end());
  // Point weights of L_p: mean over the 24 joints + 0.1 x mean over the 259 vertices.
  std::vector<float> wpoint(static_cast<size_t>(P));
  for (int k = 0; k < P; ++k) wpoint[size_t(k)] = (k >= kPelvis && k < kPelvis + 24) ? 1.f / 24 : 0.1f / float(P - 24);
  std::vector<PriorCondition> cond;
  if (opt_.prior)
    for (int i = 0; i < N; ++i) cond.push_back(make_condition(frames[size_t(idx[size_t(i)])].coco, frames[size_t(idx[size_t(i)])].K));
  std::vector<float> x0;                                           // [N, 283, 3] pelvis-relative targets
  std::vector<float> delta_g(size_t(N) * 3), theta_g(size_t(N) * 69);
  std::vector<float> current(size_t(N) * P * 3);                   // the last forward's points
  std::vector<float> wk(size_t(N) * 17 * 2);
  nn::Tape<float> tp;

  auto forward = [&](int it, bool train) {
    const auto t_body = clock_type::now();
    tp.reset();
    const Tensor<float> beta = tp.constant(Shape{1, nb}, beta_f.data());
    const Tensor<float> zeros = tp.zeros(Shape{N, 1, 3});
    const Tensor<float> pose = nn::concat(tp, {zeros, ps.get(id_theta)}, 1);
    const Tensor<float> X = place_in_camera(tp, layer_.points(tp, beta, pose), kPelvis, ps.get(id_delta),
                                            tp.constant(Shape{N, 3, 3}, Rref.data()), ps.get(id_p));
    std::copy(X.data, X.data + X.numel(), current.begin());
    const auto t_losses = clock_type::now();
    timing.body_model += std::chrono::duration<double>(t_losses - t_body).count();
    const int stage = !opt_.keypoint_schedule || opt_.iterations == 0 ? 2 : (4 * it < opt_.iterations ? 0 : 2 * it < opt_.iterations ? 1 : 2);
    for (int i = 0; i < N; ++i)
      for (int k = 0; k < 17; ++k) {
        const float w = scheduled(k, stage) ? float(opt_.lambda_data) * conf[size_t(i * 17 + k)] / side[size_t(i)] : 0.f;
        wk[size_t(i * 34 + k * 2)] = wk[size_t(i * 34 + k * 2 + 1)] = w;
      }
    const Tensor<float> uv = project_points(tp, coco_rows(tp, nn::slice(tp, X, 1, kPelvis, P)), tp.constant(Shape{N, 4}, K4.data()));
    Tensor<float> loss = keypoint_l1(tp, uv, tp.constant(Shape{N, 17, 2}, obs.data()), tp.constant(Shape{N, 17, 2}, wk.data()));
    if (opt_.prior && !x0.empty()) {
      const Tensor<float> rel = nn::sub(tp, X, nn::slice(tp, X, 1, kPelvis, kPelvis + 1));
      const Tensor<float> d = nn::sub(tp, rel, tp.constant(Shape{N, P, 3}, x0.data()));
      const Tensor<float> dist = nn::sqrt(tp, nn::scale(tp, nn::sum(tp, nn::square(tp, d), 2), 1.0, 1e-12));
      const Tensor<float> lp = nn::scale(tp, nn::sum_all(tp, nn::mul(tp, dist, tp.constant(Shape{1, P}, wpoint.data()))),
                                         opt_.lambda_prior * opt_.lambda_p);
      loss = nn::add(tp, loss, lp);
      if (opt_.angle_term) {
        auto norm_rows = [&](const Tensor<float>& a, const std::vector<float>& b, int cols) {
          const Tensor<float> diff = nn::sub(tp, nn::reshape(tp, a, Shape{N, cols}), tp.constant(Shape{N, cols}, b.data()));
          return nn::sum_all(tp, nn::sqrt(tp, nn::scale(tp, nn::sum(tp, nn::square(tp, diff), 1), 1.0, 1e-12)));
        };
        const Tensor<float> la = nn::add(tp, nn::scale(tp, norm_rows(ps.get(id_delta), delta_g, 3), opt_.lambda_prior * opt_.lambda_phi),
                                         nn::scale(tp, norm_rows(ps.get(id_theta), theta_g, 69), opt_.lambda_prior * opt_.lambda_theta));
        loss = nn::add(tp, loss, la);
      }
    }
    const auto t_backward = clock_type::now();
    timing.losses += std::chrono::duration<double>(t_backward - t_losses).count();
    if (train) {
      adam.zero_grad();
      tp.backward(loss);
      const auto t_step = clock_type::now();
      timing.backward += std::chrono::duration<double>(t_step - t_backward).count();
      adam.step();
      timing.optimiser += seconds_since(t_step);
    }
    return uv;
  };

  auto refresh = [&](int round) {
    // Pelvis-relative current points -> re-noised, denoised targets.
    std::vector<float> rel(current.size());
    for (int i = 0; i < N; ++i)
      for (int k = 0; k < P; ++k)
        for (int c = 0; c < 3; ++c)
          rel[size_t((i * P + k) * 3 + c)] = current[size_t((i * P + k) * 3 + c)] - current[size_t((i * P + kPelvis) * 3 + c)];
    std::vector<uint64_t> seeds(static_cast<size_t>(N));
    for (int i = 0; i < N; ++i) seeds[size_t(i)] = stream(opt_.seed, idx[size_t(i)], round);
    SamplerOptions so;
    so.schedule.steps = opt_.sampler_steps;
    so.guidance = opt_.guidance;
    so.start_level = opt_.renoise_level;
    const double net0 = prior_->network_seconds();
    int calls = 0;
    x0 = prior_->sample(N, cond.data(), beta_, so, seeds.data(), rel.data(), &calls);
    timing.network += prior_->network_seconds() - net0;
    timing.network_calls += calls;
    // Re-express x0 pelvis-relative (the sampler's pelvis is not exactly 0).
    for (int i = 0; i < N; ++i)
      for (int k = P - 1; k >= 0; --k)
        for (int c = 0; c < 3; ++c) x0[size_t((i * P + k) * 3 + c)] -= k == kPelvis ? 0.f : x0[size_t((i * P + kPelvis) * 3 + c)];
    for (int i = 0; i < N; ++i)
      for (int c = 0; c < 3; ++c) x0[size_t((i * P + kPelvis) * 3 + c)] = 0.f;
    if (opt_.angle_term) {
      const auto t0 = clock_type::now();
      PointFitOptions po;
      po.fit_shape = false;
      po.beta_ref = beta_;
      const std::vector<PointFit> g = fitter_.fit_batch(N, x0.data(), nullptr, {po});
      for (int i = 0; i < N; ++i) {
        const smpl::Mat3 Rg = smpl::axis_angle_to_matrix(smpl::Vec3(g[size_t(i)].pose[0], g[size_t(i)].pose[1], g[size_t(i)].pose[2]));
        const smpl::Vec3 dg = smpl::matrix_to_axis_angle(Rg * Rref_m[size_t(i)].transpose());
        for (int c = 0; c < 3; ++c) delta_g[size_t(i * 3 + c)] = float(dg[c]);
        for (int k = 0; k < 69; ++k) theta_g[size_t(i * 69 + k)] = float(g[size_t(i)].pose[3 + k]);
      }
      timing.point_fitter += seconds_since(t0);
    }
  };

  auto resolve = [&] {
    for (int i = 0; i < N; ++i) {
      const FrameInput& f = frames[size_t(idx[size_t(i)])];
      double rel[45 * 3], p[3];
      for (int j = 0; j < 45; ++j)
        for (int c = 0; c < 3; ++c) rel[j * 3 + c] = double(current[size_t((i * P + kPelvis + j) * 3 + c)]) - current[size_t((i * P + kPelvis) * 3 + c)];
      if (solve_pelvis(rel, f.coco, f.K, p) && p[2] > 0.1)
        for (int c = 0; c < 3; ++c) ps.get(id_p).data[i * 3 + c] = float(p[c]);
    }
  };
  for (int it = 0; it < opt_.iterations; ++it) {
    if (it % opt_.refresh_every == 0 && (opt_.prior || (opt_.resolve_pelvis && it > 0))) {
      {
        nn::NoGrad<float> ng(tp);
        forward(it, false);  // the current points
      }
      if (opt_.resolve_pelvis && it > 0) resolve();
      if (opt_.prior) refresh(it / opt_.refresh_every);
    }
    forward(it, true);
  }
  // The final state (and its losses).
  const Tensor<float> uv = [&] {
    nn::NoGrad<float> ng(tp);
    return forward(opt_.iterations, false);
  }();
  for (int i = 0; i < N; ++i) {
    FrameFit& r = out[size_t(idx[size_t(i)])];
    const float* d = ps.get(id_delta).data + i * 3;
    finish_frame(r, d, Rref_m[size_t(i)], ps.get(id_theta).data + i * 69, ps.get(id_p).data + i * 3, J0.data(), uv.data + i * 34,
                 &obs[size_t(i) * 34], &conf[size_t(i) * 17], init[size_t(i)]);
    // This frame's share of each term (the tape's are sums over the batch).
    double data = 0;
    for (int k = 0; k < 34; ++k) data += wk[size_t(i * 34 + k)] * std::fabs(uv.data[i * 34 + k] - obs[size_t(i * 34 + k)]);
    r.data = data;
    r.point_loss = r.angle_loss = 0;
    if (opt_.prior && !x0.empty()) {
      double lp = 0;
      for (int k = 0; k < P; ++k) {
        double d2 = 0;
        for (int c = 0; c < 3; ++c) {
          const double rel = current[size_t((i * P + k) * 3 + c)] - current[size_t((i * P + kPelvis) * 3 + c)];
          d2 += std::pow(rel - x0[size_t((i * P + k) * 3 + c)], 2);
        }
        lp += wpoint[size_t(k)] * std::sqrt(d2);
      }
      r.point_loss = opt_.lambda_prior * opt_.lambda_p * lp;
      if (opt_.angle_term) {
        double a = 0, b = 0;
        for (int c = 0; c < 3; ++c) a += std::pow(d[c] - delta_g[size_t(i * 3 + c)], 2);
        for (int k = 0; k < 69; ++k) b += std::pow(ps.get(id_theta).data[i * 69 + k] - theta_g[size_t(i * 69 + k)], 2);
        r.angle_loss = opt_.lambda_prior * (opt_.lambda_phi * std::sqrt(a) + opt_.lambda_theta * std::sqrt(b));
      }
    }
  }
}

}  // namespace phd
