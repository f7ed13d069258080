// The fitting loop (docs/method.md §7): the data term falls from a bad start; a frame's
// result does not depend on its batch or the thread count; frames without keypoints
// are skipped; previous-frame starts chain as documented; one keypoint 500 px off moves the pelvis metres with the plain data term
// and centimetres with the robust one; with the shipped prior, point distillation ends
// nearer the truth than the data term alone on a small fixed synthetic set.
#include <catch2/catch.hpp>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <utility>
#include <vector>

#include "eval/metrics.h"
#include "nn/io/io.h"
#include "nn/parallel.h"
#include "nn/rng.h"
#include "phd/data/synth.h"
#include "phd/fit/fit.h"
#include "phd/model/flow.h"
#include "phd/train/motion_data.h"
#include "smpl/body_layer.h"
#include "smpl/rotation.h"
#include "tests/test_fit_util.h"

using namespace phd;

namespace {

const smpl::BodyModel& model() {
  static const smpl::BodyModel m = smpl::BodyModel::load("weights/body/phd_neutral.npz");
  return m;
}

std::vector<Observation> observations(int n, uint64_t seed, const std::vector<double>& beta) {
  return testutil::fitting_observations(model(), n, seed, beta);
}

std::vector<FrameInput> inputs(const std::vector<Observation>& obs) { return testutil::frame_inputs(obs); }
// The same, each frame starting from its true pose (a given init).
std::vector<FrameInput> truth_started(const std::vector<Observation>& obs) {
  std::vector<FrameInput> in = inputs(obs);
  for (size_t i = 0; i < in.size(); ++i) {
    in[i].has_init = true;
    std::copy(obs[i].pose, obs[i].pose + 72, in[i].init_pose);
  }
  return in;
}

// Mean MPJPE (mm, pelvis-aligned) of fits against the truth.
double mpjpe_mm(const std::vector<Observation>& obs, const std::vector<FrameFit>& fits, const std::vector<double>& beta) {
  const PointFitter pf(model(), int(beta.size()));
  double e = 0;
  for (size_t i = 0; i < obs.size(); ++i) {
    const std::vector<double> pts = pf.points(fits[i].pose, fits[i].transl, beta);
    float j[72];
    for (int k = 0; k < 72; ++k) j[k] = float(pts[size_t(smpl::kSurface * 3 + k)]);
    e += 1e3 * eval::mpjpe(j, obs[i].joints45.data(), 24) / double(obs.size());
  }
  return e;
}

// The mean over the frames and over points k < count of point k's pelvis-aligned error (mm)
// of fits against the truth. point(J, k, c): coordinate c of point k of joints45 J [45 * 3]
// minus the pelvis's (J the fit's, in double, or the truth's, in float).
template <typename Point>
double point_error_mm(const std::vector<Observation>& obs, const std::vector<FrameFit>& fits, const std::vector<double>& beta, int count,
                      Point point) {
  const PointFitter pf(model(), int(beta.size()));
  double e = 0;
  for (size_t i = 0; i < obs.size(); ++i) {
    const std::vector<double> pts = pf.points(fits[i].pose, fits[i].transl, beta);
    const double* J = &pts[size_t(smpl::kSurface) * 3];
    for (int k = 0; k < count; ++k) {
      double d2 = 0;
      for (int c = 0; c < 3; ++c) d2 += std::pow(point(J, k, c) - point(obs[i].joints45.data(), k, c), 2);
      e += 1e3 * std::sqrt(d2) / double(obs.size() * size_t(count));
    }
  }
  return e;
}

// Start: upright, facing the camera, arms and legs at rest (a poor guess for most frames).
void rest_init(std::vector<FrameInput>& in) {
  const smpl::Mat3 R = smpl::axis_angle_to_matrix(smpl::Vec3(M_PI, 0, 0));
  const smpl::Vec3 a = smpl::matrix_to_axis_angle(R);
  for (FrameInput& f : in) {
    f.has_init = true;
    std::fill(f.init_pose, f.init_pose + 72, 0.0);
    for (int c = 0; c < 3; ++c) f.init_pose[c] = a[c];
  }
}

// The fits of `in` with 1 and with 2 threads (the thread count put back after).
std::pair<std::vector<FrameFit>, std::vector<FrameFit>> fit_with_1_and_2_threads(const PointPrior* prior, const std::vector<double>& beta,
                                                                                 const FitOptions& opt, const std::vector<FrameInput>& in) {
  const int saved = nn::max_threads();
  nn::set_threads(1);
  std::vector<FrameFit> one = Fitter(model(), prior, beta, opt).fit(in);
  nn::set_threads(2);
  std::vector<FrameFit> two = Fitter(model(), prior, beta, opt).fit(in);
  nn::set_threads(saved);
  return {std::move(one), std::move(two)};
}

// The single-start fits of `in` that hypotheses 0 .. K - 1 of opt draw (seeds hypothesis_seed).
std::vector<std::vector<FrameFit>> single_start_fits(const PointPrior* prior, const std::vector<double>& beta, const FitOptions& opt,
                                                     const std::vector<FrameInput>& in, int K) {
  std::vector<std::vector<FrameFit>> single;
  for (int h = 0; h < K; ++h) {
    FitOptions o = opt;
    o.hypotheses = 1;
    o.hypothesis_warmup = 0;
    o.seed = hypothesis_seed(opt.seed, h);
    single.push_back(Fitter(model(), prior, beta, o).fit(in));
  }
  return single;
}

}  // namespace

TEST_CASE("fitting lowers the data term from a bad start", "[fit]") {
  const std::vector<double> beta(10, 0.0);
  const std::vector<Observation> obs = observations(6, 31, beta);
  std::vector<FrameInput> in = inputs(obs);
  rest_init(in);
  FitOptions opt;
  opt.prior = false;
  opt.init = InitSource::Given;
  opt.iterations = 0;
  const std::vector<FrameFit> start = Fitter(model(), nullptr, beta, opt).fit(in);
  opt.iterations = 150;
  const std::vector<FrameFit> end = Fitter(model(), nullptr, beta, opt).fit(in);
  for (size_t i = 0; i < in.size(); ++i) {
    INFO("frame " << i << ": " << start[i].reprojection_px << " px -> " << end[i].reprojection_px << " px");
    CHECK(end[i].reprojection_px < 0.6 * start[i].reprojection_px);
    CHECK(end[i].data < start[i].data);
  }
  CHECK(mpjpe_mm(obs, end, beta) < mpjpe_mm(obs, start, beta));
}

TEST_CASE("the pelvis is re-solved at the first resolve_rounds refreshes, then left to the optimiser", "[fit]") {
  const std::vector<double> beta(10, 0.0);
  const std::vector<Observation> obs = observations(6, 35, beta);
  std::vector<FrameInput> in = inputs(obs);
  rest_init(in);
  FitOptions opt;
  opt.prior = false;
  opt.init = InitSource::Given;
  opt.keypoint_schedule = false;  // the rotations at an iteration then do not depend on the total
  opt.lr_p = 0;                   // p moves by the re-solves alone
  auto fit = [&](int iterations, bool resolve, int rounds) {
    FitOptions o = opt;
    o.iterations = iterations;
    o.resolve_pelvis = resolve;
    o.resolve_rounds = rounds;
    return Fitter(model(), nullptr, beta, o).fit(in);
  };
  const std::vector<FrameFit> start = fit(0, true, 1);
  const std::vector<FrameFit> first = fit(26, true, 1);   // the refresh at 25 re-solves
  const std::vector<FrameFit> later = fit(51, true, 1);   // the one at 50 does not
  const std::vector<FrameFit> every = fit(51, true, -1);  // it does with rounds -1
  const std::vector<FrameFit> two = fit(51, true, 2);
  const std::vector<FrameFit> never = fit(51, false, -1);
  auto same_pelvis = [](const FrameFit& a, const FrameFit& b) { return std::memcmp(a.pelvis, b.pelvis, sizeof a.pelvis) == 0; };
  for (size_t i = 0; i < in.size(); ++i) {
    INFO("frame " << i << ": depth " << start[i].pelvis[2] << " m at the start, " << first[i].pelvis[2] << " after 25 iterations");
    CHECK_FALSE(same_pelvis(first[i], start[i]));
    CHECK(same_pelvis(later[i], first[i]));
    CHECK_FALSE(same_pelvis(every[i], first[i]));
    CHECK(same_pelvis(two[i], every[i]));
    CHECK(same_pelvis(never[i], start[i]));
  }
  // The default: the first 3 refreshes (25, 50, 75), not the one at 100.
  const FitOptions defaults;
  REQUIRE(defaults.resolve_pelvis);
  REQUIRE(defaults.resolve_rounds == 3);
  const std::vector<FrameFit> third = fit(76, true, 3), fourth = fit(101, true, 3), every4 = fit(101, true, -1);
  for (size_t i = 0; i < in.size(); ++i) {
    CHECK(same_pelvis(fourth[i], third[i]));
    CHECK_FALSE(same_pelvis(every4[i], fourth[i]));
  }
}

TEST_CASE("a frame's fit does not depend on its batch or the thread count", "[fit][determinism]") {
  const std::vector<double> beta(10, 0.0);
  const std::vector<Observation> obs = observations(4, 32, beta);
  std::vector<FrameInput> in = inputs(obs);
  rest_init(in);
  in[2].coco[2] = in[2].coco[5] = 0;  // a few keypoints missing
  FitOptions opt;
  opt.prior = false;
  opt.init = InitSource::Given;
  opt.iterations = 20;
  const auto [a, b] = fit_with_1_and_2_threads(nullptr, beta, opt, in);
  for (size_t i = 0; i < in.size(); ++i) CHECK(std::memcmp(a[i].pose, b[i].pose, sizeof a[i].pose) == 0);
}

TEST_CASE("previous-frame starts: chains side by side, each frame from the one before it in its chain", "[fit][previous]") {
  const std::vector<double> beta(10, 0.0);
  const std::vector<Observation> obs = observations(9, 34, beta);
  std::vector<FrameInput> in = inputs(obs);
  for (int k = 0; k < 17; ++k) in[5].coco[k * 3 + 2] = 0;  // skipped: its chain goes on from frame 4
  FitOptions opt;
  opt.prior = false;  // no prior: a chain starts upright, facing the camera
  opt.init = InitSource::Previous;
  opt.iterations = 4;
  opt.min_chain = 4;  // 8 usable frames: the chains {0, 1, 2, 3} and {4, 6, 7, 8}
  auto same = [](const double* a, const double* b) { return std::memcmp(a, b, 72 * sizeof(double)) == 0; };
  const auto [a, b] = fit_with_1_and_2_threads(nullptr, beta, opt, in);
  CHECK_FALSE(a[5].ok);
  for (int f : {0, 1, 2, 3, 4, 6, 7, 8}) {
    REQUIRE(a[size_t(f)].ok);
    CHECK(same(a[size_t(f)].pose, b[size_t(f)].pose));  // bit-identical with 1 and 2 threads
  }
  for (int f : {1, 2, 3, 7, 8}) CHECK(same(a[size_t(f)].init_pose, a[size_t(f - 1)].pose));
  CHECK(same(a[6].init_pose, a[4].pose));
  CHECK(same(a[4].init_pose, a[0].init_pose));  // the second chain's own start
  CHECK_FALSE(same(a[4].init_pose, a[3].pose));
  // Batch 1: one chain, frame after frame.
  opt.batch = 1;
  const std::vector<FrameFit> c = Fitter(model(), nullptr, beta, opt).fit(in);
  CHECK(same(c[4].init_pose, c[3].pose));
  for (int f : {0, 1, 2, 3}) CHECK(same(c[size_t(f)].pose, a[size_t(f)].pose));  // the first chain is the same either way
}

TEST_CASE("frames without keypoints are skipped, the rest fitted", "[fit]") {
  const std::vector<double> beta(10, 0.0);
  const std::vector<Observation> obs = observations(3, 33, beta);
  std::vector<FrameInput> in = inputs(obs);
  rest_init(in);
  for (int k = 0; k < 17; ++k) in[1].coco[k * 3 + 2] = 0;
  in[2].coco[0] = std::nanf("");
  FitOptions opt;
  opt.prior = false;
  opt.init = InitSource::Given;
  opt.iterations = 5;
  const std::vector<FrameFit> r = Fitter(model(), nullptr, beta, opt).fit(in);
  CHECK(r[0].ok);
  CHECK_FALSE(r[1].ok);
  CHECK(r[2].ok);  // one bad coordinate: that keypoint is ignored
  CHECK(std::isfinite(r[2].pose[0]));
}

TEST_CASE("point distillation ends nearer the truth than the data term alone", "[fit][prior][slow]") {
  const std::string weights = "weights/pointdit.safetensors";
  if (!nn::file_exists(weights)) {
    WARN("SKIPPED: " << weights << " is not there (train it: ./phd_train)");
    return;
  }
  const PointPrior prior = PointPrior::load(weights);
  const std::vector<double> beta(10, 0.0);
  const std::vector<Observation> obs = observations(16, 34, beta);
  const std::vector<FrameInput> in = inputs(obs);
  FitOptions opt;  // the default 100 iterations, where the data term alone has started to over-fit the keypoints
  opt.prior = false;
  const double data_only = mpjpe_mm(obs, Fitter(model(), &prior, beta, opt).fit(in), beta);
  opt.prior = true;
  const double full = mpjpe_mm(obs, Fitter(model(), &prior, beta, opt).fit(in), beta);
  std::printf("fitting, 16 synthetic frames, prior-sample init: MPJPE data term only %.1f mm, with point distillation %.1f mm\n", data_only,
              full);
  CHECK(full < data_only);
}

TEST_CASE("one keypoint 500 px off moves the pelvis far with the plain term, not with the robust one", "[fit][robust]") {
  const std::vector<double> beta(10, 0.0);
  const std::vector<Observation> obs = observations(4, 34, beta);
  const std::vector<FrameInput> clean = truth_started(obs);
  std::vector<FrameInput> bad = clean;
  for (FrameInput& f : bad) {  // the nose, as the Pose2Sim detection of a bystander's (issue 15)
    f.coco[0] += 500;
    f.coco[2] = 0.65f;
  }
  FitOptions opt;
  opt.prior = false;
  opt.init = InitSource::Given;
  const std::vector<FrameFit> ref = Fitter(model(), nullptr, beta, opt).fit(clean);
  const std::vector<FrameFit> on = Fitter(model(), nullptr, beta, opt).fit(bad);
  opt.robust_sigma = 0;
  const std::vector<FrameFit> off = Fitter(model(), nullptr, beta, opt).fit(bad);
  auto moved = [&](const FrameFit& a, const FrameFit& b) {
    return std::hypot(a.pelvis[0] - b.pelvis[0], a.pelvis[1] - b.pelvis[1], a.pelvis[2] - b.pelvis[2]);
  };
  double mean_off = 0;
  for (size_t i = 0; i < clean.size(); ++i) {
    std::printf("outlier frame %zu: pelvis moved %.3f m robust, %.3f m plain (clean fit %.1f px)\n", i, moved(on[i], ref[i]),
                moved(off[i], ref[i]), ref[i].reprojection_px);
    CHECK(moved(on[i], ref[i]) < 0.1);
    mean_off += moved(off[i], ref[i]) / double(clean.size());
    // The robust fit lets the nose go: its mean keypoint error carries the 500 px, the
    // trimmed mean (what high_reprojection judges) is the clean fit's, within a few pixels.
    INFO("frame " << i << ": " << on[i].reprojection_px << " px, trimmed " << on[i].reprojection_trimmed_px << " px, clean "
                  << ref[i].reprojection_trimmed_px << " px");
    CHECK(on[i].reprojection_px > 15);
    CHECK(on[i].reprojection_trimmed_px < ref[i].reprojection_trimmed_px + 3);
    CHECK(ref[i].reprojection_trimmed_px <= ref[i].reprojection_px);
  }
  CHECK(mean_off > 0.3);
}

namespace {

const PointPrior* shipped_prior() {
  if (!nn::file_exists("weights/pointdit.safetensors")) return nullptr;
  static const PointPrior p = PointPrior::load("weights/pointdit.safetensors");
  return &p;
}

bool same_fit(const FrameFit& a, const FrameFit& b) {
  return std::memcmp(a.pose, b.pose, sizeof a.pose) == 0 && std::memcmp(a.pelvis, b.pelvis, sizeof a.pelvis) == 0 && a.data == b.data &&
         a.point_loss == b.point_loss && a.angle_loss == b.angle_loss;
}

}  // namespace

TEST_CASE("one hypothesis is the single-start fit bit for bit, with or without a warm-up", "[fit][hypotheses]") {
  const PointPrior* prior = shipped_prior();
  if (!prior) {
    WARN("SKIPPED: weights/pointdit.safetensors is not there (train it: ./phd_train)");
    return;
  }
  const std::vector<double> beta(10, 0.0);
  const std::vector<FrameInput> in = inputs(observations(3, 35, beta));
  FitOptions opt;
  opt.hypotheses = 1;
  opt.iterations = 30;
  opt.refresh_every = 10;
  const std::vector<FrameFit> plain = Fitter(model(), prior, beta, opt).fit(in);
  opt.hypothesis_warmup = 12;  // the state carried over mid-way, between two rounds
  const std::vector<FrameFit> warm = Fitter(model(), prior, beta, opt).fit(in);
  for (size_t i = 0; i < in.size(); ++i) {
    CHECK(same_fit(plain[i], warm[i]));
    CHECK(warm[i].hypothesis == 0);
  }
}

TEST_CASE("from prior-sample starts the rates decay to lr_final of themselves; other starts and the data term alone keep them", "[fit]") {
  const PointPrior* prior = shipped_prior();
  if (!prior) {
    WARN("SKIPPED: weights/pointdit.safetensors is not there (train it: ./phd_train)");
    return;
  }
  const std::vector<double> beta(10, 0.0);
  const std::vector<Observation> obs = observations(3, 37, beta);
  const std::vector<FrameInput> in = inputs(obs);
  FitOptions opt;
  opt.hypotheses = 1;
  opt.iterations = 40;
  opt.refresh_every = 10;
  REQUIRE(FitOptions{}.lr_final == 0.1);
  const std::vector<FrameInput> given = truth_started(obs);
  auto fit = [&](bool prior_on, double lr_final, InitSource init = InitSource::PriorSample) {
    FitOptions o = opt;
    o.prior = prior_on;
    o.lr_final = lr_final;
    o.init = init;
    return Fitter(model(), prior, beta, o).fit(init == InitSource::Given ? given : in);
  };
  const std::vector<FrameFit> decayed = fit(true, 0.1), constant = fit(true, 1), frozen = fit(true, 0);
  const std::vector<FrameFit> data_decayed = fit(false, 0.1), data_constant = fit(false, 1);
  const std::vector<FrameFit> given_decayed = fit(true, 0.1, InitSource::Given), given_constant = fit(true, 1, InitSource::Given);
  const std::vector<FrameFit> chain_decayed = fit(true, 0.1, InitSource::Previous), chain_constant = fit(true, 1, InitSource::Previous);
  for (size_t i = 0; i < in.size(); ++i) {
    INFO("frame " << i);
    CHECK(!same_fit(decayed[i], constant[i]));
    CHECK(!same_fit(frozen[i], decayed[i]));
    CHECK(same_fit(data_decayed[i], data_constant[i]));
    CHECK(same_fit(given_decayed[i], given_constant[i]));
    CHECK(same_fit(chain_decayed[i], chain_constant[i]));
    CHECK(decayed[i].ok);
    std::printf("lr_final, frame %zu: reprojection %.2f px decayed (0.1), %.2f constant, %.2f frozen (0)\n", i, decayed[i].reprojection_px,
                constant[i].reprojection_px, frozen[i].reprojection_px);
    CHECK(decayed[i].reprojection_px < 1.5 * constant[i].reprojection_px + 1);  // as near the keypoints
  }
  for (double bad : {-0.1, 1.5, std::nan("")}) {
    opt.lr_final = bad;
    CHECK_THROWS_AS(Fitter(model(), prior, beta, opt), std::invalid_argument);
  }
}

TEST_CASE("several hypotheses: the lowest objective after the warm-up is kept, for any thread count", "[fit][hypotheses]") {
  const PointPrior* prior = shipped_prior();
  if (!prior) {
    WARN("SKIPPED: weights/pointdit.safetensors is not there (train it: ./phd_train)");
    return;
  }
  const std::vector<double> beta(10, 0.0);
  const std::vector<FrameInput> in = inputs(observations(4, 36, beta));
  // Warm-up = all the iterations: the kept row's end is the single-start fit of its seed.
  FitOptions opt;
  opt.hypothesis_mean = false;
  opt.iterations = opt.hypothesis_warmup = 12;
  opt.refresh_every = 6;
  opt.seed = 5;
  const int K = 3;
  const std::vector<std::vector<FrameFit>> single = single_start_fits(prior, beta, opt, in, K);
  opt.hypotheses = K;
  const auto [one, two] = fit_with_1_and_2_threads(prior, beta, opt, in);
  int differ = 0;
  for (size_t i = 0; i < in.size(); ++i) {
    int best = 0;
    double lowest = 1e300;
    for (int h = 0; h < K; ++h) {
      const FrameFit& f = single[size_t(h)][i];
      const double o = f.data + f.point_loss + f.angle_loss;
      if (o < lowest) lowest = o, best = h;
    }
    INFO("frame " << i << ": kept " << one[i].hypothesis << ", lowest objective " << best);
    CHECK(one[i].hypothesis == best);
    CHECK(same_fit(one[i], single[size_t(best)][i]));
    CHECK(same_fit(one[i], two[i]));
    differ += best != 0;
  }
  // and the hypotheses do differ: not every frame keeps the first
  std::printf("hypotheses: %d of %zu frames kept another than the first\n", differ, in.size());
  CHECK(!same_fit(single[0][0], single[1][0]));
}

TEST_CASE("the mean of K fits: each hypothesis fitted to the end, the rotations' chordal mean and the pelvis's mean", "[fit][hypotheses]") {
  const PointPrior* prior = shipped_prior();
  if (!prior) {
    WARN("SKIPPED: weights/pointdit.safetensors is not there (train it: ./phd_train)");
    return;
  }
  const std::vector<double> beta(10, 0.0);
  const std::vector<FrameInput> in = inputs(observations(3, 37, beta));
  FitOptions opt;
  opt.iterations = 12;
  opt.refresh_every = 6;
  opt.seed = 7;
  const int K = 3;
  const std::vector<std::vector<FrameFit>> single = single_start_fits(prior, beta, opt, in, K);
  opt.hypotheses = K;
  opt.hypothesis_mean = true;
  const auto [one, two] = fit_with_1_and_2_threads(prior, beta, opt, in);
  for (size_t i = 0; i < in.size(); ++i) {
    INFO("frame " << i);
    REQUIRE(one[i].ok);
    CHECK(same_fit(one[i], two[i]));
    for (int c = 0; c < 3; ++c) {
      double mean = 0;
      for (int h = 0; h < K; ++h) mean += single[size_t(h)][i].pelvis[c] / K;
      CHECK(one[i].pelvis[c] == Approx(mean).margin(1e-5));
    }
    // Each rotation (the root's, in camera axes, and every joint's) against the chordal mean
    // of the K single-start fits' computed here.
    double worst = 0;
    for (int j = 0; j < 24; ++j) {
      smpl::Mat3 sum = smpl::Mat3::Zero();
      for (int h = 0; h < K; ++h) {
        const double* a = &single[size_t(h)][i].pose[j * 3];
        sum += smpl::axis_angle_to_matrix(smpl::Vec3(a[0], a[1], a[2]));
      }
      const double* a = &one[i].pose[j * 3];
      const smpl::Mat3 d = smpl::project_to_so3(sum).transpose() * smpl::axis_angle_to_matrix(smpl::Vec3(a[0], a[1], a[2]));
      worst = std::max(worst, smpl::matrix_to_axis_angle(d).norm());
    }
    CHECK(worst < 1e-5);
    // The K fits differ (so the mean is not one of them).
    CHECK(!same_fit(single[0][i], single[1][i]));
  }
}

TEST_CASE("the sampler's steps: one network pass for the start and one per round by default, the grid's share of T otherwise",
          "[fit][sampler]") {
  const PointPrior* prior = shipped_prior();
  if (!prior) {
    WARN("SKIPPED: weights/pointdit.safetensors is not there (train it: ./phd_train)");
    return;
  }
  const std::vector<double> beta(10, 0.0);
  const std::vector<FrameInput> in = inputs(observations(3, 37, beta));
  FitOptions opt;
  opt.iterations = 20;
  opt.refresh_every = 5;  // rounds at 0, 5, 10, 15
  FitTiming t1;
  const std::vector<FrameFit> one = Fitter(model(), prior, beta, opt).fit(in, &t1);
  CHECK(opt.sampler_steps == 1);
  CHECK(t1.network_calls == 1 + 4);  // one batch: the start, then one pass per round
  opt.sampler_steps = 5;
  FitTiming t5;
  const std::vector<FrameFit> five = Fitter(model(), prior, beta, opt).fit(in, &t5);
  const int per_round = FlowSchedule{5, 3.0}.renoise_steps(opt.renoise_level);
  CHECK(per_round == 3);
  CHECK(t5.network_calls == 5 + 4 * per_round);
  CHECK(!same_fit(one[0], five[0]));
  opt.sampler_steps = 0;
  CHECK_THROWS_AS(Fitter(model(), prior, beta, opt), std::invalid_argument);
}

TEST_CASE("the foot points, where the layout has them, enter the data term and bring the feet nearer the truth", "[fit]") {
  const std::vector<double> beta(10, 0.0);
  const std::vector<Observation> obs = observations(4, 41, beta);
  // The start: the truth with both ankles (SMPL joints 7, 8) turned 0.6 rad about x, which
  // moves the toes and heels but no COCO-17 keypoint: only the foot points can undo it.
  std::vector<FrameInput> plain = truth_started(obs);
  for (FrameInput& f : plain)
    for (int j : {7, 8}) f.init_pose[j * 3] += 0.6;
  std::vector<FrameInput> feet = plain;
  for (size_t i = 0; i < obs.size(); ++i)
    for (int k = 0; k < kFeet; ++k) {  // the true toes and heels (joints45 29-34), projected
      const float* X = &obs[i].joints45[size_t(smpl::kJoints + 5 + k) * 3];
      feet[i].feet[k * 3] = float(obs[i].K.fx * X[0] / X[2] + obs[i].K.cx);
      feet[i].feet[k * 3 + 1] = float(obs[i].K.fy * X[1] / X[2] + obs[i].K.cy);
      feet[i].feet[k * 3 + 2] = 0.9f;
    }
  FitOptions opt;
  opt.prior = false;
  opt.init = InitSource::Given;
  const std::vector<FrameFit> a = Fitter(model(), nullptr, beta, opt).fit(plain);
  const std::vector<FrameFit> b = Fitter(model(), nullptr, beta, opt).fit(feet);
  // The six foot points' error, pelvis-aligned (mm), over the frames.
  auto foot = [](const auto* J, int k, int c) {
    const int j = smpl::kJoints + kFirstFootExtra + k;
    return double(J[j * 3 + c]) - double(J[c]);
  };
  const double without = point_error_mm(obs, a, beta, kFeet, foot), with = point_error_mm(obs, b, beta, kFeet, foot);
  std::printf("foot points, 4 synthetic frames, ankles turned at the start, data term: %.1f mm without them in the data, %.1f mm with\n",
              without, with);
  CHECK(with < 0.8 * without);  // 68 against 99 mm when written
  for (size_t i = 0; i < obs.size(); ++i) {
    INFO("frame " << i);
    CHECK(b[i].reprojection_px < 2 * a[i].reprojection_px + 2);  // the feet are fitted as well as the rest
  }
}

TEST_CASE("the top of the head, a fixed combination of the head's points, is the mesh's crown in every pose and shape", "[fit]") {
  const smpl::BodyModel& m = model();
  const smpl::BodyLayer<double> layer(m);
  const int crown = m.height_vertex_ids[0];
  for (uint64_t seed : {3u, 4u}) {
    nn::Rng rng(seed);
    const int N = 4;
    std::vector<double> beta(10), pose(size_t(N) * 72);
    for (double& b : beta) b = 1.5 * rng.normal();
    for (double& a : pose) a = 0.5 * rng.normal();  // the neck and head turned far as well
    const HeadTopRows head = head_top_rows(m, beta.data(), int(beta.size()));
    double sum = 0;
    for (float w : head.w) sum += w;
    CHECK(sum == Approx(1.0).margin(1e-5));  // affine: a shift of the body shifts the crown alike
    nn::Tape<double> tp;
    const nn::Tensor<double> b = tp.constant(nn::Shape{1, 10}, beta.data()), p = tp.constant(nn::Shape{N, 24, 3}, pose.data());
    const nn::Tensor<double> V = layer.vertices(tp, b, p), rows = fit_rows(tp, layer.joints45(tp, b, p), head);
    REQUIRE(rows.dim(1) == kFitKeypoints);
    for (int i = 0; i < N; ++i)
      for (int c = 0; c < 3; ++c) {
        INFO("seed " << seed << " frame " << i << " axis " << c);
        // The weights are stored as float: about 1e-7 of the head's 0.2 m span.
        CHECK(rows.data[size_t((i * kFitKeypoints + kHeadTopRow) * 3 + c)] ==
              Approx(V.data[(size_t(i) * size_t(m.V) + size_t(crown)) * 3 + size_t(c)]).margin(1e-5));
      }
  }
}

TEST_CASE("the top of the head, where the layout has it, enters the data term and turns a bowed head back", "[fit]") {
  const std::vector<double> beta(10, 0.0);
  const std::vector<Observation> obs = observations(4, 43, beta);
  // Seen from behind: no nose, eyes or ears. The start: the truth with the head (joint 15)
  // bowed 0.6 rad about x, which moves no other COCO-17 keypoint: only the top of the head
  // can undo it.
  std::vector<FrameInput> plain = truth_started(obs);
  for (FrameInput& f : plain) {
    f.init_pose[15 * 3] += 0.6;
    for (int k = 0; k < 5; ++k) f.coco[k * 3 + 2] = 0;
  }
  const HeadTopRows head = head_top_rows(model(), beta.data(), int(beta.size()));
  // The crown of joints45 J [45 * 3] (pelvis-relative when J0 is the pelvis).
  auto crown = [&](const auto* J, int c) {
    double x = 0;
    for (int i = 0; i < kHeadPoints; ++i) x += double(head.w[i]) * (double(J[kHeadFrom45[i] * 3 + c]) - double(J[c]));
    return x;
  };
  std::vector<FrameInput> top = plain;
  for (size_t i = 0; i < obs.size(); ++i) {  // the true crown, projected
    const float* J = obs[i].joints45.data();
    double X[3];
    for (int c = 0; c < 3; ++c) X[c] = crown(J, c) + double(J[c]);
    top[i].head_top[0] = float(obs[i].K.fx * X[0] / X[2] + obs[i].K.cx);
    top[i].head_top[1] = float(obs[i].K.fy * X[1] / X[2] + obs[i].K.cy);
    top[i].head_top[2] = 0.9f;
  }
  FitOptions opt;
  opt.prior = false;
  opt.init = InitSource::Given;
  const std::vector<FrameFit> a = Fitter(model(), nullptr, beta, opt).fit(plain);
  const std::vector<FrameFit> b = Fitter(model(), nullptr, beta, opt).fit(top);
  // The crown's error, pelvis-aligned (mm), over the frames.
  auto crown_point = [&](const auto* J, int, int c) { return crown(J, c); };
  const double without = point_error_mm(obs, a, beta, 1, crown_point), with = point_error_mm(obs, b, beta, 1, crown_point);
  std::printf("top of the head, 4 synthetic frames seen without a face, the head bowed at the start: %.1f mm without it, %.1f mm with\n",
              without, with);
  CHECK(with < 0.7 * without);  // 50 against 84 mm when written
  for (size_t i = 0; i < obs.size(); ++i) {
    INFO("frame " << i);
    CHECK(b[i].reprojection_px < 2 * a[i].reprojection_px + 2);
  }
}
