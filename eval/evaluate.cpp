// eval/evaluate.cpp — the evaluation (evaluate.h): shapes per subject, each method's fits and their scores, the report.
#include "eval/evaluate.h"

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <memory>
#include <sstream>
#include <stdexcept>
#include <string>
#include <utility>

#include "eval/baselines/smplify.h"
#include "eval/metrics.h"
#include "nn/io/io.h"
#include "phd/fit/shapify.h"
#include "smpl/body_layer.h"
#include "smpl/rotation.h"

namespace eval {

using phd::InitSource;

const char* shape_source_name(ShapeSource s) {
  switch (s) {
    case ShapeSource::Zero: return "zero shape";
    case ShapeSource::Mean: return "mean shape";
    case ShapeSource::ShapifyNoMeasurements: return "SHAPify w/o measurements";
    case ShapeSource::Shapify: return "SHAPify";
    case ShapeSource::Truth: return "true shape";
  }
  return "?";
}

const std::vector<Method>& known_methods() {
  static const std::vector<Method> m = [] {
    std::vector<Method> v;
    auto add = [&](const char* name, const char* what) {
      Method x;
      x.name = name;
      x.description = what;
      v.push_back(x);
      return &v.back();
    };
    Method* x =
        add("sample", "the fitter's start alone: one prior sample (--sampler-steps; 1: the one-step estimate) through the point fitter");
    x->optimise = false;
    x->prior = false;
    x = add("data", "data term only (prior-sample init, SHAPify shape)");
    x->prior = false;
    x = add("phd-no-angle", "point distillation with L_p only");
    x->angle_term = false;
    add("phd", "the full method (prior-sample init, SHAPify with measurements)");
    x = add("phd-zero-shape", "the full method with the zero shape");
    x->shape = ShapeSource::Zero;
    x = add("phd-mean-shape", "the full method with the per-subject mean of per-frame shape estimates");
    x->shape = ShapeSource::Mean;
    x = add("phd-shapify-nom", "the full method, SHAPify without height and weight");
    x->shape = ShapeSource::ShapifyNoMeasurements;
    x = add("phd-true-shape", "the full method with the true shape");
    x->shape = ShapeSource::Truth;
    x = add("phd-regressor-init", "the full method started from the truth perturbed like a regressor");
    x->init = InitSource::Given;
    x->noisy_truth_init = true;
    x = add("phd-structured-init",
            "the full method started from the truth with a regressor's structured errors (parts turned 10-20 deg, yaw, swapped limbs)");
    x->init = InitSource::Given;
    x->structured_init = true;
    x = add("phd-previous-init", "the full method, each frame started from the previous one (chains side by side, FitOptions::min_chain)");
    x->init = InitSource::Previous;
    x = add("phd-seq", "the full method, then the sequence stage over each subject's frames (phd/fit/sequence.h)");
    x->sequence = true;
    x = add("phd-seq-no-smooth", "the sequence stage without the joints' acceleration terms (camera-space and pelvis-relative)");
    x->sequence = true;
    x->sequence_smooth = false;
    x = add("phd-seq-no-depth", "the sequence stage without the pelvis depth's acceleration term");
    x->sequence = true;
    x->sequence_depth = false;
    x = add("phd-seq-previous-init", "phd-previous-init's fits, then the sequence stage");
    x->sequence = true;
    x->init = InitSource::Previous;
    x = add("data-zero-shape", "data term only with the zero shape");
    x->prior = false;
    x->shape = ShapeSource::Zero;
    x = add("smplify", "SMPLify-style baseline: Geman-McClure data term, GMM pose prior, bending prior, per-subject mean shape");
    x->fitting = Fitting::SmplifyBaseline;
    x->prior = false;
    x->shape = ShapeSource::Mean;
    x = add("smplify-zero-shape", "SMPLify-style baseline with the zero shape");
    x->fitting = Fitting::SmplifyBaseline;
    x->prior = false;
    x->shape = ShapeSource::Zero;
    return v;
  }();
  return m;
}

std::vector<Method> parse_methods(const std::string& list) {
  std::vector<Method> out;
  std::stringstream ss(list);
  std::string name;
  while (std::getline(ss, name, ',')) {
    if (name.empty()) continue;
    if (name == "all") {  // every method, in the table order
      for (const Method& m : known_methods()) out.push_back(m);
      continue;
    }
    bool found = false;
    for (const Method& m : known_methods())
      if (m.name == name) {
        out.push_back(m);
        found = true;
      }
    if (!found) {
      std::string names;
      for (const Method& m : known_methods()) names += (names.empty() ? "" : ", ") + m.name;
      throw std::invalid_argument("unknown method '" + name + "' (known: " + names + ")");
    }
  }
  return out;
}

ShapeResult shape_error(const smpl::BodyModel& m, const std::vector<double>& a, const std::vector<double>& b) {
  const std::vector<double> va = m.shaped_vertices(a.data(), int(a.size())), vb = m.shaped_vertices(b.data(), int(b.size()));
  const std::vector<double> ja = m.shaped_joints(a.data(), int(a.size())), jb = m.shaped_joints(b.data(), int(b.size()));
  ShapeResult r;
  auto walk = [](const std::vector<double>& x, const std::vector<double>& y, double* mean, double* mx) {
    const size_t n = x.size() / 3;
    for (size_t i = 0; i < n; ++i) {
      const double d = 1e3 * std::sqrt(std::pow(x[i * 3] - y[i * 3], 2) + std::pow(x[i * 3 + 1] - y[i * 3 + 1], 2) +
                                       std::pow(x[i * 3 + 2] - y[i * 3 + 2], 2));
      *mean += d / double(n);
      *mx = std::max(*mx, d);
    }
  };
  walk(va, vb, &r.vertex_mean, &r.vertex_max);
  walk(ja, jb, &r.joint_mean, &r.joint_max);
  return r;
}

namespace {

uint64_t mix(uint64_t a, uint64_t b) {
  uint64_t z = a * 0x9E3779B97F4A7C15ULL ^ (b + 0x632BE59BD9B4E019ULL);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
  return z ^ (z >> 31);
}

struct Shapes {
  std::vector<double> zero, mean, shapify_nom, shapify, truth;
  const std::vector<double>& get(ShapeSource s) const {
    switch (s) {
      case ShapeSource::Zero: return zero;
      case ShapeSource::Mean: return mean;
      case ShapeSource::ShapifyNoMeasurements: return shapify_nom;
      case ShapeSource::Shapify: return shapify;
      case ShapeSource::Truth: return truth;
    }
    return zero;
  }
};

// The per-subject mean of per-frame shape estimates: the point fitter (shape free) on one
// shape-blind prior sample per frame.
std::vector<double> mean_shape(const smpl::BodyModel& model, const phd::PointPrior& prior, const BenchSubject& s, int nb, uint64_t seed) {
  const int n = int(s.frames.size());
  std::vector<phd::PriorCondition> cond;
  std::vector<uint64_t> seeds;
  for (int f = 0; f < n; ++f) {
    cond.push_back(phd::make_condition(s.frames[size_t(f)].coco, s.K));
    seeds.push_back(mix(seed, uint64_t(f) + 77));
  }
  phd::SamplerOptions so;
  const std::vector<float> clouds = prior.sample(n, cond.data(), std::vector<double>(size_t(nb), 0.0), so, seeds.data());
  const phd::PointFitter pf(model, nb);
  const std::vector<phd::PointFit> fits = pf.fit_batch(n, clouds.data(), nullptr, {phd::PointFitOptions{}});
  std::vector<double> mean(size_t(nb), 0.0);
  for (const phd::PointFit& f : fits)
    for (int b = 0; b < nb; ++b) mean[size_t(b)] += f.beta[size_t(b)] / n;
  return mean;
}

// A regressor-like start: the truth with per-joint rotation noise (sigma 0.15 rad per
// axis-angle component, 0.1 rad on the root).
void noisy_truth(const TruthFrame& t, uint64_t seed, double out[smpl::kPoseDims]) {
  nn::Rng rng(seed);
  const smpl::Mat3 R = smpl::axis_angle_to_matrix(smpl::Vec3(t.pose[0], t.pose[1], t.pose[2]));
  const smpl::Mat3 N = smpl::axis_angle_to_matrix(smpl::Vec3(0.1 * rng.normal(), 0.1 * rng.normal(), 0.1 * rng.normal()));
  const smpl::Vec3 a = smpl::matrix_to_axis_angle(N * R);
  for (int c = 0; c < 3; ++c) out[c] = a[c];
  for (int k = 3; k < smpl::kPoseDims; ++k) out[k] = t.pose[k] + 0.15 * rng.normal();
}

}  // namespace

void structured_truth(const double truth[smpl::kPoseDims], uint64_t seed, double out[smpl::kPoseDims]) {
  nn::Rng rng(seed);
  std::copy(truth, truth + smpl::kPoseDims, out);
  constexpr double kDeg = M_PI / 180;
  // A left/right swap of one limb pair (mirrored rotations: (a, b, c) -> (a, -b, -c)).
  if (rng.uniform() < 0.1) {
    static const int arms[][2] = {{13, 14}, {16, 17}, {18, 19}, {20, 21}}, legs[][2] = {{1, 2}, {4, 5}, {7, 8}, {10, 11}};
    const auto& pairs = rng.uniform() < 0.5 ? arms : legs;
    for (const auto& lr : pairs)
      for (int c = 0; c < 3; ++c) {
        const double sgn = c == 0 ? 1 : -1;
        out[lr[0] * 3 + c] = sgn * truth[lr[1] * 3 + c];
        out[lr[1] * 3 + c] = sgn * truth[lr[0] * 3 + c];
      }
  }
  // Each part turned 10-20 degrees about a random axis, in its joint's frame.
  for (int j : {1, 2, 4, 5, 3, 12, 16, 17, 18, 19}) {
    smpl::Vec3 axis(rng.normal(), rng.normal(), rng.normal());
    axis /= std::max(axis.norm(), 1e-12);
    const double angle = (10 + 10 * rng.uniform()) * kDeg;
    const smpl::Mat3 R = smpl::axis_angle_to_matrix(smpl::Vec3(out[j * 3], out[j * 3 + 1], out[j * 3 + 2]));
    const smpl::Vec3 a = smpl::matrix_to_axis_angle(R * smpl::axis_angle_to_matrix(angle * axis));
    for (int c = 0; c < 3; ++c) out[j * 3 + c] = a[c];
  }
  // The yaw: about the camera's vertical (y).
  const smpl::Mat3 R = smpl::axis_angle_to_matrix(smpl::Vec3(truth[0], truth[1], truth[2]));
  const smpl::Vec3 a = smpl::matrix_to_axis_angle(smpl::axis_angle_to_matrix(smpl::Vec3(0, 10 * kDeg * rng.normal(), 0)) * R);
  for (int c = 0; c < 3; ++c) out[c] = a[c];
}

namespace {

// Each subject's shapes (the zero, mean, SHAPify and true ones), and into `results` the
// shape errors against the truth, averaged over the subjects (the mean shape's only with a prior).
std::vector<Shapes> subject_shapes(const Benchmark& bench, const smpl::BodyModel& model, const phd::PointPrior* prior, bool need_mean,
                                   const EvalOptions& opt, std::vector<ShapeResult>& results) {
  const int nb = std::min(opt.shape_dims, model.B);
  phd::ShapifyOptions so;
  so.shape_dims = nb;
  const phd::Shapifier shapifier(model, so);
  std::vector<Shapes> shapes(bench.subjects.size());
  ShapeResult zero_r{"zero shape"}, mean_r{"mean shape (per-frame estimates)"}, nom_r{"SHAPify w/o measurements"}, with_r{"SHAPify"};
  for (size_t s = 0; s < bench.subjects.size(); ++s) {
    const BenchSubject& sub = bench.subjects[s];
    Shapes& sh = shapes[s];
    sh.zero.assign(size_t(nb), 0.0);
    sh.truth = sub.beta;
    phd::ShapifyInput in;
    std::copy(sub.calibration, sub.calibration + smpl::kCocoKeypoints * 3, in.coco);
    in.K = sub.K;
    in.rest = sub.rest;
    sh.shapify_nom = shapifier.run(in).beta;
    in.height = sub.measured.height;
    in.weight = sub.measured.weight;
    sh.shapify = shapifier.run(in).beta;
    if (need_mean || prior) sh.mean = prior ? mean_shape(model, *prior, sub, nb, opt.seed + s) : sh.zero;
    auto acc = [&](ShapeResult& r, const std::vector<double>& b, bool have) {
      if (!have) return;
      const ShapeResult e = shape_error(model, b, sub.beta);
      const double n = double(bench.subjects.size());
      r.joint_mean += e.joint_mean / n;
      r.joint_max += e.joint_max / n;
      r.vertex_mean += e.vertex_mean / n;
      r.vertex_max += e.vertex_max / n;
    };
    acc(zero_r, sh.zero, true);
    acc(mean_r, sh.mean, !sh.mean.empty());
    acc(nom_r, sh.shapify_nom, true);
    acc(with_r, sh.shapify, true);
  }
  results = {zero_r};
  if (prior) results.push_back(mean_r);
  results.push_back(nom_r);
  results.push_back(with_r);
  return shapes;
}

// The per-frame fits made so far in one evaluation, by (subject, per_frame_key): the
// sequence methods refine the same fits as phd (same options, same seed), made once.
struct PerFrame {
  std::vector<phd::FrameFit> fits;
  phd::FitTiming timing;
};
using PerFrameMemo = std::map<std::pair<size_t, std::string>, PerFrame>;

// The benchmark subject's frames as the fitters' inputs, with the method's start when it has one.
std::vector<phd::FrameInput> frame_inputs(const Method& m, const BenchSubject& sub, size_t s, const EvalOptions& opt) {
  std::vector<phd::FrameInput> in;
  for (size_t f = 0; f < sub.frames.size(); ++f) {
    phd::FrameInput fi;
    std::copy(sub.frames[f].coco, sub.frames[f].coco + smpl::kCocoKeypoints * 3, fi.coco);
    fi.K = sub.K;
    if (m.noisy_truth_init) {
      fi.has_init = true;
      noisy_truth(sub.truth[f], mix(opt.seed, s * 100003 + f), fi.init_pose);
    }
    if (m.structured_init) {
      fi.has_init = true;
      structured_truth(sub.truth[f].pose, mix(opt.seed, s * 100003 + f), fi.init_pose);
    }
    in.push_back(fi);
  }
  return in;
}

// What decides a prior-guided method's per-frame fits (beside the shared options): methods
// with the same key fit the same frames to the same results.
std::string per_frame_key(const Method& m) {
  char k[96];
  std::snprintf(k, sizeof k, "%s/%d%d%d%d%d%d", shape_source_name(m.shape), int(m.optimise), int(m.prior), int(m.angle_term), int(m.init),
                int(m.noisy_truth_init), int(m.structured_init));
  return k;
}

// Method m's fits of subject s's frames with the shape fit_beta (per-frame fits through memo).
std::vector<phd::FrameFit> fit_subject(const smpl::BodyModel& model, const phd::PointPrior* prior, const phd::Gmm* gmm, const Method& m,
                                       const BenchSubject& sub, size_t s, const std::vector<double>& fit_beta, const EvalOptions& opt,
                                       PerFrameMemo& memo, phd::FitTiming& timing) {
  const std::vector<phd::FrameInput> in = frame_inputs(m, sub, s, opt);
  if (m.fitting == Fitting::SmplifyBaseline) {
    phd::SmplifyOptions sm;  // SMPLify's schedule: the camera stage, then the body, opt.iterations each
    sm.camera_iterations = sm.body_iterations = opt.iterations;
    sm.batch = opt.batch;
    return phd::SmplifyFitter(model, *gmm, fit_beta, sm).fit(in, &timing);
  }
  phd::FitOptions fo = opt.fit;
  fo.iterations = m.optimise ? opt.iterations : 0;
  fo.prior = m.optimise && m.prior;
  fo.angle_term = m.angle_term && opt.fit.angle_term;
  if (m.sequence) fo = phd::under_stage(fo, opt.sequence);  // as phd_fit's
  if (!m.optimise) fo.hypotheses = 1;                       // one prior sample
  fo.init = m.init;
  fo.batch = opt.batch;
  fo.seed = opt.seed;
  fo.refresh_every = opt.refresh_every;
  fo.guidance = opt.guidance;
  const std::pair<size_t, std::string> key(s, per_frame_key(m) + "/" + std::to_string(fo.hypotheses));
  auto it = memo.find(key);
  if (it == memo.end()) {
    PerFrame pf;
    pf.fits = phd::Fitter(model, prior, fit_beta, fo).fit(in, &pf.timing);
    it = memo.emplace(key, std::move(pf)).first;
  }
  timing = it->second.timing;  // a reused fit counts its own time again: s/frame stays the method's own cost
  if (!m.sequence) return it->second.fits;
  phd::SequenceOptions so = opt.sequence;
  so.smooth = m.sequence_smooth;
  so.depth = m.sequence_depth;
  const phd::SequenceFit r = phd::SequenceFitter(model, prior, fit_beta, fo, so).refine(in, it->second.fits);
  timing.total += r.seconds;
  return r.frames;
}

// Adds subject sub's errors (sums over its fitted frames) into mr, and the truth's own mean
// accelerations (aligned, camera; times the fitted frames) into truth_accel[2]; the truth's
// own aligned acceleration of this subject onto subject_truth.
void score_subject(const smpl::BodyModel& model, const smpl::BodyLayer<double>& layer, const BenchSubject& sub,
                   const std::vector<double>& fit_beta, const std::vector<phd::FrameFit>& fits, MethodResult& mr, double truth_accel[2],
                   std::vector<double>& subject_truth) {
  constexpr int kJ = smpl::kJoints;
  const int F = int(fits.size());
  std::vector<float> fj(size_t(F) * kJ * 3), tj(size_t(F) * kJ * 3);
  double sub_e = 0, sub_ec = 0;
  int sub_n = 0;
  for (int f = 0; f < F; ++f) {
    const phd::FrameFit& r = fits[size_t(f)];
    if (!r.ok) continue;
    const TruthFrame& t = sub.truth[size_t(f)];
    nn::Tape<double> tp;
    nn::NoGrad<double> ng(tp);
    auto mesh = [&](const std::vector<double>& b, const double* pose, const double* tr) {
      const nn::Tensor<double> bt = tp.constant(nn::Shape{1, int(b.size())}, b.data());
      const nn::Tensor<double> pt = tp.constant(nn::Shape{1, kJ, 3}, pose);
      const nn::Tensor<double> tt = tp.constant(nn::Shape{1, 3}, tr);
      return std::make_pair(layer.vertices(tp, bt, pt, &tt), layer.joints24(tp, bt, pt, &tt));
    };
    const auto a = mesh(fit_beta, r.pose, r.transl);
    const auto b = mesh(sub.beta, t.pose, t.transl);
    std::vector<float> va(a.first.data, a.first.data + a.first.numel()), vb(b.first.data, b.first.data + b.first.numel());
    float* ja = &fj[size_t(f) * kJ * 3];
    float* jb = &tj[size_t(f) * kJ * 3];
    for (int k = 0; k < kJ * 3; ++k) {
      ja[k] = float(a.second.data[k]);
      jb[k] = float(b.second.data[k]);
    }
    const double e = 1e3 * mpjpe(ja, jb, kJ), ec = 1e3 * c_mpjpe(ja, jb, kJ);
    mr.mpjpe += e;
    mr.pa_mpjpe += 1e3 * pa_mpjpe(ja, jb, kJ);
    mr.c_mpjpe += ec;
    sub_e += e;
    sub_ec += ec;
    ++sub_n;
    mr.pelvis += 1e3 * point_error(ja, jb);
    mr.depth += 1e3 * (double(ja[2]) - double(jb[2]));
    mr.depth_abs += 1e3 * std::fabs(double(ja[2]) - double(jb[2]));
    double plane = 0, view = 0;
    mpjpe_axes(ja, jb, kJ, &plane, &view);
    mr.rel_plane += 1e3 * plane;
    mr.rel_view += 1e3 * view;
    mr.mve += 1e3 * aligned_error(va.data(), vb.data(), model.V, ja, jb);
    mr.pa_mve += 1e3 * pa_mpjpe(va.data(), vb.data(), model.V);
    mr.reprojection_px += r.reprojection_px;
    ++mr.frames;
  }
  mr.subject_mpjpe.push_back(sub_n > 0 ? sub_e / sub_n : 0);
  mr.subject_c_mpjpe.push_back(sub_n > 0 ? sub_ec / sub_n : 0);
  // Accelerations over the frames whose neighbours were fitted too (a skipped frame's zeros never count).
  std::vector<uint8_t> valid(static_cast<size_t>(F));
  for (int f = 0; f < F; ++f) valid[size_t(f)] = fits[size_t(f)].ok;
  int counted = 0;
  const double aligned = accel_error_aligned(fj.data(), tj.data(), F, kJ, valid.data(), &counted);
  mr.accel += 1e3 * aligned * counted;
  mr.subject_accel.push_back(1e3 * aligned);
  mr.accel_cam += 1e3 * accel_error(fj.data(), tj.data(), F, kJ, valid.data()) * counted;
  const double truth_aligned = 1e3 * mean_accel(tj.data(), F, kJ, true, valid.data());
  truth_accel[0] += truth_aligned * counted;
  subject_truth.push_back(truth_aligned);
  truth_accel[1] += 1e3 * mean_accel(tj.data(), F, kJ, false, valid.data()) * counted;
  mr.accel_frames += counted;
}

// The sums over frames -> means over the fitted frames.
void average(MethodResult& mr, double seconds, double network) {
  const double n = std::max(1, mr.frames);
  mr.mpjpe /= n;
  mr.pa_mpjpe /= n;
  mr.c_mpjpe /= n;
  mr.pelvis /= n;
  mr.depth /= n;
  mr.depth_abs /= n;
  mr.rel_plane /= n;
  mr.rel_view /= n;
  mr.mve /= n;
  mr.pa_mve /= n;
  mr.reprojection_px /= n;
  mr.accel /= std::max(1, mr.accel_frames);
  mr.accel_cam /= std::max(1, mr.accel_frames);
  mr.seconds_per_frame = seconds / n;
  mr.network_share = seconds > 0 ? network / seconds : 0;
}

}  // namespace

Report evaluate(const Benchmark& bench, const smpl::BodyModel& model, const phd::PointPrior* prior, const std::vector<Method>& methods,
                const EvalOptions& opt, const std::function<void(int, int)>& progress) {
  Report rep;
  rep.bench_dir = bench.dir;
  rep.split = bench.split;
  rep.bench_seed = bench.seed;
  rep.subjects = int(bench.subjects.size());
  rep.frames_per_subject = bench.subjects.empty() ? 0 : int(bench.subjects[0].frames.size());
  rep.options = opt;
  // Checked before any fit: the truth's shape is scored through this body model.
  for (const BenchSubject& sub : bench.subjects)
    if (sub.beta.size() > size_t(model.B))
      throw nn::IoError(sub.dir + "/truth.json: the true shape has " + std::to_string(sub.beta.size()) + " components, more than the " +
                        std::to_string(model.B) + " of the body model " + model.source +
                        " (the benchmark was made with another body model?)");
  const int nb = std::min(opt.shape_dims, model.B);
  bool need_mean = false;
  for (const Method& m : methods) {
    need_mean |= m.shape == ShapeSource::Mean;
    const bool prior_fit = m.fitting == Fitting::PriorGuided && (m.prior || m.init == InitSource::PriorSample);
    if ((prior_fit || m.shape == ShapeSource::Mean) && !prior)
      throw std::invalid_argument("method " + m.name + " needs the PointDiT weights");
  }
  std::unique_ptr<phd::Gmm> gmm;
  for (const Method& m : methods)
    if (m.fitting == Fitting::SmplifyBaseline && !gmm) gmm = std::make_unique<phd::Gmm>(phd::Gmm::load(opt.gmm));
  const std::vector<Shapes> shapes = subject_shapes(bench, model, prior, need_mean, opt, rep.shapes);

  const smpl::BodyLayer<double> layer(model);
  PerFrameMemo memo;
  int done = 0;
  const int total = int(methods.size() * bench.subjects.size());
  for (const Method& m : methods) {
    MethodResult mr;
    mr.name = m.name;
    mr.description = m.description;
    double seconds = 0, network = 0, truth_accel[2] = {0, 0};
    std::vector<double> subject_truth;
    for (size_t s = 0; s < bench.subjects.size(); ++s) {
      const BenchSubject& sub = bench.subjects[s];
      // The prior sees at most its own shape dimensions; the truth's extra ones still shape the body.
      std::vector<double> fit_beta = shapes[s].get(m.shape);
      fit_beta.resize(size_t(m.shape == ShapeSource::Truth ? model.B : nb), 0.0);
      phd::FitTiming timing;
      const std::vector<phd::FrameFit> fits = fit_subject(model, prior, gmm.get(), m, sub, s, fit_beta, opt, memo, timing);
      seconds += timing.total;
      network += timing.network;
      score_subject(model, layer, sub, fit_beta, fits, mr, truth_accel, subject_truth);
      if (progress) progress(++done, total);
    }
    average(mr, seconds, network);
    if (rep.methods.empty()) {  // the same for every method whose fits cover every frame
      rep.truth_accel = truth_accel[0] / std::max(1, mr.accel_frames);
      rep.truth_accel_cam = truth_accel[1] / std::max(1, mr.accel_frames);
      for (const BenchSubject& sub : bench.subjects) rep.subject_clips.push_back(sub.clip);
      rep.subject_truth_accel = subject_truth;
    }
    rep.methods.push_back(mr);
  }
  return rep;
}

json::Value to_json(const Report& r) {
  json::Value v = json::Value::object();
  v.set("benchmark", r.bench_dir);
  v.set("split", r.split);
  v.set("benchmark_seed", (unsigned long long)r.bench_seed);
  v.set("subjects", r.subjects);
  v.set("frames_per_subject", r.frames_per_subject);
  v.set("weights", r.weights);
  json::Value o = json::Value::object();
  o.set("iterations", r.options.iterations);
  o.set("refresh_every", r.options.refresh_every);
  o.set("guidance", r.options.guidance);
  o.set("sampler_steps", r.options.fit.sampler_steps);
  o.set("batch", r.options.batch);
  o.set("seed", double(r.options.seed));
  o.set("shape_dims", r.options.shape_dims);
  o.set("hypotheses", r.options.fit.hypotheses);
  o.set("hypothesis_mean", r.options.fit.hypothesis_mean);
  o.set("sequence_per_frame_hypotheses", r.options.sequence.per_frame_hypotheses);
  o.set("fit_changes", fit_option_changes(r.options.fit));
  o.set("sequence_changes", sequence_option_changes(r.options.sequence));
  v.set("options", o);
  json::Value shapes = json::Value::array();
  for (const ShapeResult& s : r.shapes) {
    json::Value x = json::Value::object();
    x.set("name", s.name);
    x.set("joint_mean_mm", s.joint_mean);
    x.set("joint_max_mm", s.joint_max);
    x.set("vertex_mean_mm", s.vertex_mean);
    x.set("vertex_max_mm", s.vertex_max);
    shapes.push_back(x);
  }
  v.set("shape", shapes);
  json::Value ms = json::Value::array();
  for (const MethodResult& m : r.methods) {
    json::Value x = json::Value::object();
    x.set("name", m.name);
    x.set("description", m.description);
    x.set("frames", m.frames);
    x.set("mpjpe_mm", m.mpjpe);
    x.set("pa_mpjpe_mm", m.pa_mpjpe);
    x.set("mve_mm", m.mve);
    x.set("pa_mve_mm", m.pa_mve);
    x.set("c_mpjpe_mm", m.c_mpjpe);
    x.set("pelvis_mm", m.pelvis);
    x.set("pelvis_depth_mm", m.depth);
    x.set("pelvis_depth_abs_mm", m.depth_abs);
    x.set("aligned_plane_mm", m.rel_plane);
    x.set("aligned_view_mm", m.rel_view);
    x.set("reprojection_px", m.reprojection_px);
    x.set("accel_mm_per_frame2", m.accel);
    x.set("accel_cam_mm_per_frame2", m.accel_cam);
    json::Value by_subject = json::Value::array();
    for (double a : m.subject_accel) by_subject.push_back(a);
    x.set("subject_accel_mm_per_frame2", by_subject);
    json::Value by_subject_e = json::Value::array(), by_subject_c = json::Value::array();
    for (double e : m.subject_mpjpe) by_subject_e.push_back(e);
    for (double e : m.subject_c_mpjpe) by_subject_c.push_back(e);
    x.set("subject_mpjpe_mm", by_subject_e);
    x.set("subject_c_mpjpe_mm", by_subject_c);
    x.set("seconds_per_frame", m.seconds_per_frame);
    x.set("network_share", m.network_share);
    ms.push_back(x);
  }
  v.set("methods", ms);
  v.set("truth_accel_mm_per_frame2", r.truth_accel);
  v.set("truth_accel_cam_mm_per_frame2", r.truth_accel_cam);
  json::Value clips = json::Value::array(), truth_by_subject = json::Value::array();
  for (const std::string& c : r.subject_clips) clips.push_back(c);
  for (double a : r.subject_truth_accel) truth_by_subject.push_back(a);
  v.set("subject_clips", clips);
  v.set("subject_truth_accel_mm_per_frame2", truth_by_subject);
  return v;
}

namespace {

// accel by subject: where the mean comes from (a fast clip's own acceleration bounds how
// low a smoothed result's error can go).
std::string subject_accel_table(const Report& r, const std::vector<const char*>& names) {
  if (r.subject_clips.empty()) return "";
  std::string s = "\naccel by subject (clip; mm/frame²):\n\n| method |";
  for (size_t i = 0; i < r.subject_clips.size(); ++i) s += " " + std::to_string(i) + " (" + r.subject_clips[i] + ") |";
  s += "\n|---|";
  for (size_t i = 0; i < r.subject_clips.size(); ++i) s += "---|";
  s += "\n";
  char v[32];
  for (const char* name : names)
    for (const MethodResult& m : r.methods) {
      if (m.name != name || m.subject_accel.size() != r.subject_clips.size()) continue;
      s += "| " + m.name + " |";
      for (double a : m.subject_accel) std::snprintf(v, sizeof v, " %.1f |", a), s += v;
      s += "\n";
    }
  s += "| truth (its own acceleration) |";
  for (double a : r.subject_truth_accel) std::snprintf(v, sizeof v, " %.1f |", a), s += v;
  return s + "\n";
}

// Table 7: per-frame fitting, previous-frame init and the sequence stage (where at least two were run).
std::string temporal_table(const Report& r) {
  static const std::vector<const char*> names = {
      "phd", "phd-previous-init", "phd-seq", "phd-seq-no-smooth", "phd-seq-no-depth", "phd-seq-previous-init"};
  std::string rows;
  int n = 0;
  char line[256];
  for (const char* name : names)
    for (const MethodResult& m : r.methods)
      if (m.name == name) {
        ++n;
        std::snprintf(line, sizeof line, "| %s | %.1f | %.1f | %.1f | %.1f | %.1f | %.3f |\n", m.name.c_str(), m.mpjpe, m.pa_mpjpe,
                      m.c_mpjpe, m.accel, m.accel_cam, m.seconds_per_frame);
        rows += line;
      }
  if (n < 2) return "";
  std::snprintf(line, sizeof line, "| truth (its own acceleration) | | | | %.1f | %.1f | |\n", r.truth_accel, r.truth_accel_cam);
  return "\n## Table 7: temporal (mm; accelerations in mm/frame²)\n\n| method | MPJPE | PA-MPJPE | C-MPJPE | accel | accel_cam | s/frame "
         "|\n"
         "|---|---|---|---|---|---|---|\n" +
         rows + line + subject_accel_table(r, names);
}

}  // namespace

std::string markdown(const Report& r, const std::string& command) {
  std::string s;
  char line[512];
  s += "# Evaluation report\n\n";
  s += "Made by:\n\n```sh\n" + command + "\n```\n\n";
  std::snprintf(line, sizeof line,
                "Benchmark `%s` (split %s, seed %llu): %d subjects x %d frames. Fitting: %d iterations, a distillation round every %d, "
                "guidance %g, sampler steps %d, batch %d, seed %llu, %d %s per frame (%s; under the sequence stage %d). Weights: "
                "`%s`.\n\n",
                r.bench_dir.c_str(), r.split.c_str(), (unsigned long long)r.bench_seed, r.subjects, r.frames_per_subject,
                r.options.iterations, r.options.refresh_every, r.options.guidance, r.options.fit.sampler_steps, r.options.batch,
                (unsigned long long)r.options.seed, r.options.fit.hypotheses, r.options.fit.hypotheses == 1 ? "hypothesis" : "hypotheses",
                r.options.fit.hypothesis_mean ? "their fits averaged" : "the best kept",
                phd::under_stage(r.options.fit, r.options.sequence).hypotheses, r.weights.c_str());
  s += line;
  const std::string changes = fit_option_changes(r.options.fit);
  if (!changes.empty()) s += "Other fitting settings changed from the defaults: " + changes + ".\n\n";
  const std::string seq_changes = sequence_option_changes(r.options.sequence);
  if (!seq_changes.empty()) s += "Sequence-stage settings changed from the defaults: " + seq_changes + ".\n\n";
  s += "All errors in millimetres on the 24 skeleton joints (MVE/PA-MVE: all mesh vertices).\n\n";
  s += "## Table 1: pelvis-aligned\n\nAccelerations in mm/frame²: accel on the pelvis-aligned joints (the definition of VIBE, TCMR and "
       "WHAM), accel_cam on the camera-space joints; the last row is the truth's own mean acceleration.\n\n| method | MPJPE | "
       "PA-MPJPE | MVE | PA-MVE | 2D error (px) | accel | accel_cam | s/frame | PointDiT share "
       "|\n|---|---|---|---|---|---|---|---|---|---|\n";
  for (const MethodResult& m : r.methods) {
    std::snprintf(line, sizeof line, "| %s | %.1f | %.1f | %.1f | %.1f | %.1f | %.1f | %.1f | %.3f | %.0f %% |\n", m.name.c_str(), m.mpjpe,
                  m.pa_mpjpe, m.mve, m.pa_mve, m.reprojection_px, m.accel, m.accel_cam, m.seconds_per_frame, 100 * m.network_share);
    s += line;
  }
  std::snprintf(line, sizeof line, "| truth (its own acceleration) | | | | | | %.1f | %.1f | | |\n", r.truth_accel, r.truth_accel_cam);
  s += line;
  s += "\n## Table 2: camera coordinates\n\nThe pelvis's depth error: its camera z minus the truth's (positive: too far), the mean and the "
       "mean of its absolute value. The pelvis-aligned joints' error split along the camera's axes: the mean of its "
       "image-plane part and of its part along the view.\n\n| method | C-MPJPE | pelvis error | depth error, mean | depth error, "
       "mean abs | aligned, in the plane | aligned, along the view |\n|---|---|---|---|---|---|---|\n";
  for (const MethodResult& m : r.methods) {
    std::snprintf(line, sizeof line, "| %s | %.1f | %.1f | %+.1f | %.1f | %.1f | %.1f |\n", m.name.c_str(), m.c_mpjpe, m.pelvis, m.depth,
                  m.depth_abs, m.rel_plane, m.rel_view);
    s += line;
  }
  s += "\n## Table 3: shape (zero-pose mesh against the true shape)\n\n| shape | joint mean | joint max | vertex mean | vertex max "
       "|\n|---|---|---|---|---|\n";
  for (const ShapeResult& x : r.shapes) {
    std::snprintf(line, sizeof line, "| %s | %.1f | %.1f | %.1f | %.1f |\n", x.name.c_str(), x.joint_mean, x.joint_max, x.vertex_mean,
                  x.vertex_max);
    s += line;
  }
  // Table 6: the ablations, each group against the full method (where both were run).
  const MethodResult* full = nullptr;
  for (const MethodResult& m : r.methods)
    if (m.name == "phd") full = &m;
  struct Group {
    const char* title;
    std::vector<const char*> names;
  };
  const Group groups[] = {
      {"shape", {"phd-zero-shape", "phd-mean-shape", "phd-shapify-nom", "phd", "phd-true-shape"}},
      {"point distillation", {"data", "phd-no-angle", "phd"}},
      {"initialisation", {"phd", "phd-regressor-init", "phd-previous-init"}},
      {"against the baselines", {"data-zero-shape", "smplify-zero-shape", "smplify", "phd"}},
  };
  std::string t6;
  for (const Group& g : groups) {
    std::string rows_md;
    int n = 0;
    for (const char* name : g.names)
      for (const MethodResult& m : r.methods)
        if (m.name == name) {
          ++n;
          std::snprintf(line, sizeof line, "| %s | %s | %.1f | %.1f | %.1f | %.1f | %.1f |", g.title, m.name.c_str(), m.mpjpe, m.pa_mpjpe,
                        m.mve, m.c_mpjpe, m.pelvis);
          rows_md += line;
          if (full && &m != full) {
            std::snprintf(line, sizeof line, " %+.1f / %+.1f |\n", m.mpjpe - full->mpjpe, m.c_mpjpe - full->c_mpjpe);
            rows_md += line;
          } else {
            rows_md += " |\n";
          }
        }
    if (n >= 2) t6 += rows_md;
  }
  if (!t6.empty())
    s += "\n## Table 6: ablations\n\n| varied | method | MPJPE | PA-MPJPE | MVE | C-MPJPE | pelvis | vs phd: MPJPE / C-MPJPE |\n"
         "|---|---|---|---|---|---|---|---|\n" +
         t6;
  s += temporal_table(r);
  s += "\n## Methods\n\n";
  for (const MethodResult& m : r.methods) s += "- `" + m.name + "`: " + m.description + "\n";
  return s;
}

namespace {

// A setting phd_eval --fit-set / --seq-set may change, by name: exactly one of d, i, b.
template <class Options>
struct Field {
  const char* name;
  double Options::*d;
  int Options::*i;
  bool Options::*b;
  double lo = 0, hi = 1e300;  // the accepted range of a number; whole numbers for i
  bool open = false;          // the range without its ends (a level in (0, 1), a width > 0)
};

const std::vector<Field<phd::FitOptions>>& fit_fields() {
  using F = phd::FitOptions;
  static const std::vector<Field<F>> f = {
      {"lambda_data", &F::lambda_data, nullptr, nullptr},
      {"lambda_prior", &F::lambda_prior, nullptr, nullptr},
      {"lambda_p", &F::lambda_p, nullptr, nullptr},
      {"lambda_phi", &F::lambda_phi, nullptr, nullptr},
      {"lambda_theta", &F::lambda_theta, nullptr, nullptr},
      {"lr_theta", &F::lr_theta, nullptr, nullptr},
      {"lr_phi", &F::lr_phi, nullptr, nullptr},
      {"lr_p", &F::lr_p, nullptr, nullptr},
      {"lr_final", &F::lr_final, nullptr, nullptr, 0, 1},
      {"renoise_level", &F::renoise_level, nullptr, nullptr, 0, 1, true},
      {"robust_sigma", &F::robust_sigma, nullptr, nullptr},
      {"sampler_steps", nullptr, &F::sampler_steps, nullptr, 1, 1000},
      {"hypotheses", nullptr, &F::hypotheses, nullptr, 1, 64},
      {"hypothesis_warmup", nullptr, &F::hypothesis_warmup, nullptr, 0, 1e6},
      {"min_chain", nullptr, &F::min_chain, nullptr, 1, 1e6},
      {"resolve_rounds", nullptr, &F::resolve_rounds, nullptr, -1, 1e6},
      {"hypothesis_average", nullptr, nullptr, &F::hypothesis_average},
      {"hypothesis_mean", nullptr, nullptr, &F::hypothesis_mean},
      {"angle_term", nullptr, nullptr, &F::angle_term},
      {"keypoint_schedule", nullptr, nullptr, &F::keypoint_schedule},
      {"resolve_pelvis", nullptr, nullptr, &F::resolve_pelvis},
  };
  return f;
}

const std::vector<Field<phd::SequenceOptions>>& sequence_fields() {
  using S = phd::SequenceOptions;
  static const std::vector<Field<S>> f = {
      {"window", nullptr, &S::window, nullptr, 4, 4096},
      {"per_frame_hypotheses", nullptr, &S::per_frame_hypotheses, nullptr, 0, 64},
      {"overlap", nullptr, &S::overlap, nullptr, 0, 4093},
      {"iterations", nullptr, &S::iterations, nullptr, 0, 1e6},
      {"lr_theta", &S::lr_theta, nullptr, nullptr},
      {"lr_phi", &S::lr_phi, nullptr, nullptr},
      {"lr_p", &S::lr_p, nullptr, nullptr},
      {"lr_final", &S::lr_final, nullptr, nullptr, 0, 1},
      {"lambda_data", &S::lambda_data, nullptr, nullptr},
      {"robust_sigma", &S::robust_sigma, nullptr, nullptr},
      {"lambda_joints", &S::lambda_joints, nullptr, nullptr},
      {"lambda_theta", &S::lambda_theta, nullptr, nullptr},
      {"lambda_pelvis", &S::lambda_pelvis, nullptr, nullptr},
      {"lambda_smooth", &S::lambda_smooth, nullptr, nullptr},
      {"smooth_limbs", &S::smooth_limbs, nullptr, nullptr},
      {"lambda_smooth_rel", &S::lambda_smooth_rel, nullptr, nullptr},
      {"still_boost", &S::still_boost, nullptr, nullptr, 1, 1e300},
      {"still_speed", &S::still_speed, nullptr, nullptr, 0, 1e300, true},
      {"eps_smooth", &S::eps_smooth, nullptr, nullptr, 0, 1e300, true},
      {"lambda_depth", &S::lambda_depth, nullptr, nullptr},
      {"eps_depth", &S::eps_depth, nullptr, nullptr, 0, 1e300, true},
      {"cut_fraction", &S::cut_fraction, nullptr, nullptr, 0, 1e300, true},
      {"reject_flagged", nullptr, nullptr, &S::reject_flagged},
  };
  return f;
}

template <class Options>
void set_option(const std::vector<Field<Options>>& fields, const char* what, Options& o, const std::string& assignment) {
  const size_t eq = assignment.find('=');
  const std::string name = assignment.substr(0, eq);
  for (const Field<Options>& f : fields) {
    if (name != f.name) continue;
    if (eq == std::string::npos) throw std::invalid_argument("'" + assignment + "': expected name=value");
    const std::string text = assignment.substr(eq + 1);
    char* end = nullptr;
    const double v = std::strtod(text.c_str(), &end);
    if (text.empty() || *end != 0 || !std::isfinite(v)) throw std::invalid_argument("'" + assignment + "': the value is not a number");
    char range[96];
    if (f.b) {
      if (v != 0 && v != 1) throw std::invalid_argument("'" + assignment + "': the value must be 0 or 1");
      o.*f.b = v != 0;
      return;
    }
    if (v < f.lo || v > f.hi || (f.open && (v == f.lo || v == f.hi)) || (f.i && v != std::floor(v))) {
      const char* kind = f.i ? "a whole number" : "a number";
      if (f.hi < 1e300)
        std::snprintf(range, sizeof range, "%s in %c%g, %g%c", kind, f.open ? '(' : '[', f.lo, f.hi, f.open ? ')' : ']');
      else
        std::snprintf(range, sizeof range, "%s %s %g", kind, f.open ? ">" : ">=", f.lo);
      throw std::invalid_argument("'" + assignment + "': the value must be " + range);
    }
    if (f.d)
      o.*f.d = v;
    else
      o.*f.i = int(v);
    return;
  }
  std::string names;
  for (const Field<Options>& f : fields) names += (names.empty() ? "" : ", ") + std::string(f.name);
  throw std::invalid_argument("unknown " + std::string(what) + " setting '" + name + "' (known: " + names + ")");
}

template <class Options>
std::string option_changes(const std::vector<Field<Options>>& fields, const Options& o, const int Options::*skip = nullptr) {
  const Options d{};
  std::string out;
  char buf[64];
  for (const Field<Options>& f : fields) {
    if (f.d && o.*f.d != d.*f.d)
      std::snprintf(buf, sizeof buf, "%s=%g", f.name, o.*f.d);
    else if (f.i && f.i != skip && o.*f.i != d.*f.i)
      std::snprintf(buf, sizeof buf, "%s=%d", f.name, o.*f.i);
    else if (f.b && o.*f.b != d.*f.b)
      std::snprintf(buf, sizeof buf, "%s=%d", f.name, int(o.*f.b));
    else
      continue;
    out += (out.empty() ? "" : ", ") + std::string(buf);
  }
  return out;
}

}  // namespace

void set_fit_option(phd::FitOptions& fo, const std::string& assignment) { set_option(fit_fields(), "fitting", fo, assignment); }

// hypotheses has its own line in the reports.
std::string fit_option_changes(const phd::FitOptions& fo) { return option_changes(fit_fields(), fo, &phd::FitOptions::hypotheses); }

void set_sequence_option(phd::SequenceOptions& so, const std::string& assignment) {
  set_option(sequence_fields(), "sequence-stage", so, assignment);
}

std::string sequence_option_changes(const phd::SequenceOptions& so) { return option_changes(sequence_fields(), so); }

}  // namespace eval
