// The sequence stage (phd/fit/sequence.h, docs/method.md §14): on a synthetic sequence of a
// known smooth motion seen with noisy keypoints, its output is smoother (both accelerations)
// and nearer the truth than the per-frame fits; the motion-adaptive weight smooths a still
// body more and leaves a fast joint's weight; a skipped frame is interpolated and marked;
// a cut starts a new segment; the result is bit-identical with 1 and 2 threads; bad
// settings are refused by SequenceOptions::check.
#include <catch2/catch.hpp>

#include <Eigen/Geometry>
#include <cmath>
#include <cstring>

#include "eval/metrics.h"
#include "nn/parallel.h"
#include "nn/rng.h"
#include "phd/data/synth.h"
#include "phd/fit/judge.h"
#include "phd/fit/sequence.h"
#include "phd/train/motion_data.h"
#include "smpl/body_layer.h"
#include "smpl/rotation.h"

using namespace phd;

namespace {

const smpl::BodyModel& model() {
  static const smpl::BodyModel m = smpl::BodyModel::load("weights/body/phd_neutral.npz");
  return m;
}

constexpr int kFrames = 24;

// A smooth motion: every joint rotation eased (cosine) from one validation pose to another,
// the body turning by 0.3 rad and walking 0.6 m sideways, 4 m in front of a fixed camera;
// still: the first pose held in place all along (only the keypoints' noise changes).
std::vector<Observation> smooth_sequence(const std::vector<double>& beta, bool still = false) {
  static const PoseDataset ds = PoseDataset::load("weights/data/cmu_poses.npz");
  const std::vector<int> val = ds.split_frames(1);
  const float* a = &ds.poses[size_t(val[10]) * 72];
  const float* b = &ds.poses[size_t(val[200]) * 72];
  const Synthesizer synth(model());
  smpl::Camera K;
  const double R[9] = {1, 0, 0, 0, -1, 0, 0, 0, -1}, C[3] = {0, 1.2, 4};
  nn::Rng rng(7);
  std::vector<Observation> out;
  for (int t = 0; t < kFrames; ++t) {
    const double u = still ? 0.0 : double(t) / (kFrames - 1), s = 0.5 - 0.5 * std::cos(M_PI * u);
    WorldPose w;
    for (int j = 1; j < smpl::kJoints; ++j) {
      auto q = [&](const float* p) {
        return Eigen::Quaterniond(smpl::axis_angle_to_matrix(smpl::Vec3(p[j * 3], p[j * 3 + 1], p[j * 3 + 2])));
      };
      const smpl::Vec3 r = smpl::matrix_to_axis_angle(q(a).slerp(s, q(b)).toRotationMatrix());
      for (int c = 0; c < 3; ++c) w.pose[j * 3 + c] = r[c];
    }
    w.pose[0] = w.pose[2] = 0;
    w.pose[1] = 0.3 * s;
    w.transl[0] = -0.3 + 0.6 * u;
    w.transl[1] = 0.9;
    w.transl[2] = 0;
    out.push_back(synth.observe_with_camera(w, beta, K, R, C, rng));
  }
  return out;
}

// The inputs, each with a regressor-like start: the truth with 0.1 rad noise on every component.
std::vector<FrameInput> inputs(const std::vector<Observation>& obs) {
  nn::Rng rng(11);
  std::vector<FrameInput> in;
  for (const Observation& o : obs) {
    FrameInput f;
    std::copy(o.coco, o.coco + 51, f.coco);
    f.K = o.K;
    f.has_init = true;
    for (int k = 0; k < 72; ++k) f.init_pose[k] = o.pose[k] + 0.1 * rng.normal();
    in.push_back(f);
  }
  return in;
}

FitOptions per_frame_options() {
  FitOptions o;
  o.prior = false;
  o.init = InitSource::Given;
  o.iterations = 60;
  return o;
}

// The per-frame fits on one thread (their thread independence is tests/phd/test_fit.cpp's; on
// a busy machine two threads' waits made these 24 frames take 15 s instead of 1).
std::vector<FrameFit> fit_one_thread(const SequenceFitter& sf, const std::vector<FrameInput>& in) {
  nn::ThreadLimit one(1);
  return sf.per_frame().fit(in);
}

// Camera-space joints [F, 24, 3] of fits (metres).
std::vector<float> joints(const std::vector<FrameFit>& fits, const std::vector<double>& beta) {
  const smpl::BodyLayer<double> layer(model());
  std::vector<float> out;
  for (const FrameFit& f : fits) {
    nn::Tape<double> tp;
    nn::NoGrad<double> ng(tp);
    const nn::Tensor<double> tr = tp.constant(nn::Shape{1, 3}, f.transl);
    const nn::Tensor<double> J =
        layer.joints24(tp, tp.constant(nn::Shape{1, int(beta.size())}, beta.data()), tp.constant(nn::Shape{1, 24, 3}, f.pose), &tr);
    out.insert(out.end(), J.data, J.data + 72);
  }
  return out;
}

std::vector<float> truth_joints(const std::vector<Observation>& obs) {
  std::vector<float> out;
  for (const Observation& o : obs) out.insert(out.end(), o.joints45.begin(), o.joints45.begin() + 72);
  return out;
}

// The smooth sequence with its per-frame fits, refined under given sequence options (the
// tests that compare one option's settings).
struct Refinable {
  explicit Refinable(bool still = false) : obs(smooth_sequence(beta, still)) {}
  const std::vector<double> beta = std::vector<double>(10, 0.0);
  const std::vector<Observation> obs;
  const std::vector<FrameInput> in = inputs(obs);
  const std::vector<FrameFit> per_frame = fit_one_thread(SequenceFitter(model(), nullptr, beta, per_frame_options()), in);
  const std::vector<float> truth = truth_joints(obs);
  // Camera-space joints [F, 24, 3] of refine() with these options.
  std::vector<float> refined(const SequenceOptions& so) const {
    return joints(SequenceFitter(model(), nullptr, beta, per_frame_options(), so).refine(in, per_frame).frames, beta);
  }
};

// The smooth sequence, a sequence stage of `iterations` (otherwise the default options) and
// its per-frame fits on one thread: the start of the tests that spoil some per-frame fits.
struct Staged {
  const std::vector<double> beta = std::vector<double>(10, 0.0);
  const std::vector<FrameInput> in = inputs(smooth_sequence(beta));
  SequenceOptions so;
  const SequenceFitter sf;
  std::vector<FrameFit> per_frame;
  explicit Staged(int iterations)
      : so(with_iterations(iterations)), sf(model(), nullptr, beta, per_frame_options(), so), per_frame(fit_one_thread(sf, in)) {}
  static SequenceOptions with_iterations(int iterations) {
    SequenceOptions o;
    o.iterations = iterations;
    return o;
  }
};

double mean_mpjpe(const std::vector<float>& a, const std::vector<float>& b) {
  double e = 0;
  for (int f = 0; f < kFrames; ++f) e += eval::mpjpe(&a[size_t(f) * 72], &b[size_t(f) * 72], 24) / kFrames;
  return e;
}

}  // namespace

TEST_CASE("the sequence stage is smoother and nearer the truth than per-frame fits", "[sequence]") {
  const std::vector<double> beta(10, 0.0);
  const std::vector<Observation> obs = smooth_sequence(beta);
  const std::vector<FrameInput> in = inputs(obs);
  const SequenceFitter sf(model(), nullptr, beta, per_frame_options());
  const std::vector<FrameFit> per_frame = fit_one_thread(sf, in);
  const SequenceFit seq = sf.refine(in, per_frame);
  const std::vector<float> truth = truth_joints(obs), a = joints(per_frame, beta), b = joints(seq.frames, beta);
  const double acc_a = eval::accel_error_aligned(a.data(), truth.data(), kFrames, 24);
  const double acc_b = eval::accel_error_aligned(b.data(), truth.data(), kFrames, 24);
  const double cam_a = eval::accel_error(a.data(), truth.data(), kFrames, 24),
               cam_b = eval::accel_error(b.data(), truth.data(), kFrames, 24);
  INFO("accel " << 1e3 * acc_a << " -> " << 1e3 * acc_b << ", accel_cam " << 1e3 * cam_a << " -> " << 1e3 * cam_b << " mm/frame^2; MPJPE "
                << 1e3 * mean_mpjpe(a, truth) << " -> " << 1e3 * mean_mpjpe(b, truth) << " mm");
  CHECK(acc_b < 0.5 * acc_a);
  CHECK(cam_b < 0.5 * cam_a);
  CHECK(mean_mpjpe(b, truth) < mean_mpjpe(a, truth));
  for (int f = 0; f < kFrames; ++f) {
    CHECK(seq.frames[size_t(f)].ok);
    CHECK(seq.interpolated[size_t(f)] == 0);
    CHECK(seq.segment[size_t(f)] == 0);
  }
}

TEST_CASE("smooth_limbs scales the limbs' acceleration term alone", "[sequence]") {
  const Refinable r;
  // The camera-space acceleration error of joints js of a refine() with this smooth_limbs.
  auto accel = [&](double limbs, const std::vector<int>& js) {
    SequenceOptions so;
    so.smooth_limbs = limbs;
    so.lambda_smooth = 50;  // the camera-space term alone, at a weight where its share shows
    so.lambda_smooth_rel = 0;
    const std::vector<float> b = r.refined(so);
    std::vector<float> pb, pt;
    for (int f = 0; f < kFrames; ++f)
      for (int j : js)
        for (int c = 0; c < 3; ++c) {
          pb.push_back(b[size_t((f * 24 + j) * 3 + c)]);
          pt.push_back(r.truth[size_t((f * 24 + j) * 3 + c)]);
        }
    return eval::accel_error(pb.data(), pt.data(), kFrames, int(js.size()));
  };
  const std::vector<int> limbs = {7, 8, 20, 21}, torso = {0, 3, 6, 9, 12};
  const double l1 = accel(1, limbs), l0 = accel(0, limbs), t1 = accel(1, torso), t0 = accel(0, torso);
  INFO("limbs " << 1e3 * l1 << " -> " << 1e3 * l0 << ", torso " << 1e3 * t1 << " -> " << 1e3 * t0 << " mm/frame^2 (smooth_limbs 1 -> 0)");
  CHECK(l0 > 1.5 * l1);
  CHECK(t0 < 1.5 * t1);
  SequenceOptions bad;
  bad.smooth_limbs = -1;
  CHECK_THROWS_WITH(bad.check(), Catch::Contains("smooth_limbs"));
}

TEST_CASE("lambda_smooth_rel lowers the pelvis-relative acceleration error", "[sequence]") {
  const Refinable r;
  auto accel = [&](double rel) {  // accel (pelvis-aligned, the literature's) of a refine() at this weight
    SequenceOptions so;
    so.lambda_smooth_rel = rel;
    const std::vector<float> b = r.refined(so);
    return eval::accel_error_aligned(b.data(), r.truth.data(), kFrames, 24);
  };
  const double a0 = accel(0), a25 = accel(25), a100 = accel(100);
  INFO("accel " << 1e3 * a0 << " -> " << 1e3 * a25 << " -> " << 1e3 * a100 << " mm/frame^2 (lambda_smooth_rel 0, 25, 100)");
  CHECK(a25 < a0);
  CHECK(a100 < a25);
}

TEST_CASE("still_boost smooths a still body's wander; a joint faster than still_speed keeps the one-pass weight", "[sequence]") {
  SequenceOptions one, boosted;
  one.still_boost = 1;
  boosted.still_boost = 3;
  auto errors = [&](const Refinable& r, const SequenceOptions& so, double* accel, double* mpjpe) {
    const std::vector<float> b = r.refined(so);
    *accel = eval::accel_error_aligned(b.data(), r.truth.data(), kFrames, 24);
    *mpjpe = mean_mpjpe(b, r.truth);
    return b;
  };
  double a1, a3, m1, m3;
  const Refinable still(true);  // one pose held, only the keypoints' noise moving
  errors(still, one, &a1, &m1);
  errors(still, boosted, &a3, &m3);
  INFO("still body: accel " << 1e3 * a1 << " -> " << 1e3 * a3 << " mm/frame^2, MPJPE " << 1e3 * m1 << " -> " << 1e3 * m3 << " mm");
  CHECK(a3 < 0.7 * a1);
  CHECK(m3 < m1 + 0.5e-3);
  const Refinable moving;  // joints eased between two poses, at most about 20 mm/frame
  const std::vector<float> b1 = errors(moving, one, &a1, &m1);
  errors(moving, boosted, &a3, &m3);
  INFO("moving body: accel " << 1e3 * a1 << " -> " << 1e3 * a3 << " mm/frame^2, MPJPE " << 1e3 * m1 << " -> " << 1e3 * m3 << " mm");
  CHECK(a3 <= a1);
  CHECK(m3 < m1 + 0.5e-3);
  // Nothing is still below a speed of 1 micrometre per frame: the second pass, from the same
  // start with the same weights, is the first bit for bit.
  SequenceOptions none = boosted;
  none.still_speed = 1e-6;
  CHECK(moving.refined(none) == b1);
  SequenceOptions bad;
  bad.still_boost = 0.5;
  CHECK_THROWS_WITH(bad.check(), Catch::Contains("still_boost must be at least 1"));
  bad = {};
  bad.still_speed = 0;
  CHECK_THROWS_WITH(bad.check(), Catch::Contains("still_speed must be positive"));
}

TEST_CASE("a skipped frame is interpolated and marked; the stage is bit-identical with 1 and 2 threads", "[sequence][determinism]") {
  const std::vector<double> beta(10, 0.0);
  const std::vector<Observation> obs = smooth_sequence(beta);
  std::vector<FrameInput> in = inputs(obs);
  for (int k = 0; k < 17; ++k) in[9].coco[k * 3 + 2] = 0;  // no usable keypoint
  const SequenceFitter sf(model(), nullptr, beta, per_frame_options());
  const std::vector<FrameFit> per_frame = fit_one_thread(sf, in);
  REQUIRE_FALSE(per_frame[9].ok);
  const int saved = nn::max_threads();
  nn::set_threads(1);
  const SequenceFit one = sf.refine(in, per_frame);
  nn::set_threads(2);
  const SequenceFit two = sf.refine(in, per_frame);
  nn::set_threads(saved);
  CHECK(one.frames[9].ok);
  for (int f = 0; f < kFrames; ++f) CHECK(int(one.interpolated[size_t(f)]) == (f == 9 ? 1 : 0));
  // Filled between its neighbours: as near the truth as they are.
  const std::vector<float> truth = truth_joints(obs), b = joints(one.frames, beta);
  const double e9 = eval::c_mpjpe(&b[9 * 72], &truth[9 * 72], 24), e8 = eval::c_mpjpe(&b[8 * 72], &truth[8 * 72], 24);
  INFO("C-MPJPE frame 9 " << 1e3 * e9 << " mm, frame 8 " << 1e3 * e8 << " mm");
  CHECK(e9 < 2 * e8 + 0.02);
  for (int f = 0; f < kFrames; ++f) {
    CHECK(std::memcmp(one.frames[size_t(f)].pose, two.frames[size_t(f)].pose, sizeof one.frames[0].pose) == 0);
    CHECK(std::memcmp(one.frames[size_t(f)].pelvis, two.frames[size_t(f)].pelvis, sizeof one.frames[0].pelvis) == 0);
  }
}

TEST_CASE("a per-frame fit that is not finite is filled like a skipped frame, the others stay finite", "[sequence]") {
  Staged t(5);
  // A keypoint at 3e38 px (finite in the file) overflows its frame's fit: ok, but NaN.
  t.per_frame[9].pose[5] = std::nan("");
  t.per_frame[9].pelvis[2] = std::nan("");
  REQUIRE(t.per_frame[9].ok);
  nn::ThreadLimit one(1);
  const SequenceFit r = t.sf.refine(t.in, t.per_frame);
  for (int f = 0; f < kFrames; ++f) {
    INFO("frame " << f);
    CHECK(r.frames[size_t(f)].ok);
    CHECK(fit_is_finite(r.frames[size_t(f)]));
    CHECK(int(r.interpolated[size_t(f)]) == (f == 9 ? 1 : 0));
  }
}

TEST_CASE("the stage reports its progress from 0 before the first window, window by window, ending at every frame", "[sequence]") {
  const std::vector<double> beta(10, 0.0);
  const std::vector<FrameInput> in = inputs(smooth_sequence(beta));
  SequenceOptions so;
  so.iterations = 2;
  so.window = 10;
  so.overlap = 2;
  const SequenceFitter sf(model(), nullptr, beta, per_frame_options(), so);
  const std::vector<FrameFit> per_frame = fit_one_thread(sf, in);
  nn::ThreadLimit one(1);
  std::vector<std::pair<int, int>> calls;
  sf.refine(in, per_frame, [&](int done, int total) { calls.push_back({done, total}); });
  REQUIRE(calls.size() >= 4);       // 24 frames in windows of 10: the start, three windows, then the end
  CHECK(calls.front().first == 0);  // before any work: a bar times the stage from its start
  for (size_t i = 0; i < calls.size(); ++i) {
    INFO("call " << i << ": " << calls[i].first << " / " << calls[i].second);
    CHECK(calls[i].second == kFrames);
    if (i > 0) CHECK(calls[i].first > 0);
    if (i > 0) CHECK(calls[i].first >= calls[i - 1].first);
  }
  CHECK(calls[1].first < kFrames);
  CHECK(calls.back().first == kFrames);
}

TEST_CASE("a cut starts a new segment; frames outside any fitted frame hold the nearest", "[sequence]") {
  const std::vector<double> beta(10, 0.0);
  const std::vector<Observation> obs = smooth_sequence(beta);
  std::vector<FrameInput> in = inputs(obs);
  std::vector<FrameInput> two(in.begin(), in.begin() + 8);
  for (int f = 8; f < 16; ++f) {  // a different shot: every keypoint 600 px to the left
    FrameInput x = in[size_t(f)];
    for (int k = 0; k < 17; ++k) x.coco[k * 3] -= 600;
    two.push_back(x);
  }
  CHECK_FALSE(is_cut(two[6], two[7], 0.5));
  CHECK(is_cut(two[7], two[8], 0.5));
  for (int k = 0; k < 17; ++k) two[0].coco[k * 3 + 2] = 0;  // the first frame skipped
  SequenceOptions so;
  so.iterations = 5;
  const SequenceFitter sf(model(), nullptr, beta, per_frame_options(), so);
  nn::ThreadLimit one(1);
  const SequenceFit r = sf.fit(two);
  for (int f = 0; f < 16; ++f) CHECK(r.segment[size_t(f)] == (f < 8 ? 0 : 1));
  CHECK(r.interpolated[0] == 1);
  CHECK(std::memcmp(r.frames[0].pose, r.frames[1].pose, sizeof r.frames[0].pose) == 0);  // held, not smoothed
}

TEST_CASE("a gap in the frame numbers starts a new segment, also when the frame after it is skipped", "[sequence]") {
  const std::vector<double> beta(10, 0.0);
  std::vector<FrameInput> in = inputs(smooth_sequence(beta));
  in.resize(16);
  in[6].gap_before = true;                                  // frames missing between 5 and 6
  in[11].gap_before = true;                                 // and between 10 and 11, where 11 is skipped
  for (int k = 0; k < 17; ++k) in[11].coco[k * 3 + 2] = 0;  // so the segment starts at 12
  SequenceOptions so;
  so.iterations = 5;
  const SequenceFitter sf(model(), nullptr, beta, per_frame_options(), so);
  nn::ThreadLimit one(1);
  const SequenceFit r = sf.fit(in);
  for (int f = 0; f < 16; ++f) {
    INFO("frame " << f);
    CHECK(r.segment[size_t(f)] == (f < 6 ? 0 : f < 12 ? 1 : 2));
  }
  // Without the gaps: one segment.
  for (FrameInput& x : in) x.gap_before = false;
  for (int s : sf.fit(in).segment) CHECK(s == 0);
}

TEST_CASE("a per-frame fit the judge rejects is filled from its neighbours, not followed by them", "[sequence][judge]") {
  Staged t(40);
  // Frame 12's fit as a scrambled frame's: 3 m too far, its keypoints not met.
  t.per_frame[12].pelvis[2] += 3;
  t.per_frame[12].transl[2] += 3;
  t.per_frame[12].reprojection_px = t.per_frame[12].reprojection_trimmed_px = 300;
  nn::ThreadLimit one(1);
  const SequenceFit r = t.sf.refine(t.in, t.per_frame);
  t.so.reject_flagged = false;
  const SequenceFit kept = SequenceFitter(model(), nullptr, t.beta, per_frame_options(), t.so).refine(t.in, t.per_frame);
  CHECK(r.interpolated[12] == 1);
  CHECK((r.rejected[12] & kHighReprojection) != 0);
  CHECK(kept.rejected[12] == 0);
  CHECK(kept.interpolated[12] == 0);
  // Rejected, frame 12 is what a skipped frame is: the stage's result to the bit that of the
  // same fits with frame 12 not fitted at all. Kept, it pulls its neighbours along in depth.
  std::vector<FrameFit> skipped = t.per_frame;
  skipped[12].ok = false;
  t.so.reject_flagged = true;
  const SequenceFit s = SequenceFitter(model(), nullptr, t.beta, per_frame_options(), t.so).refine(t.in, skipped);
  double worst_kept = 0;
  for (int f = 0; f < kFrames; ++f) {
    INFO("frame " << f);
    CHECK(std::memcmp(r.frames[size_t(f)].pose, s.frames[size_t(f)].pose, sizeof r.frames[0].pose) == 0);
    CHECK(std::memcmp(r.frames[size_t(f)].pelvis, s.frames[size_t(f)].pelvis, sizeof r.frames[0].pelvis) == 0);
    if (f != 12) CHECK(r.rejected[size_t(f)] == 0);
    if (f != 12) worst_kept = std::max(worst_kept, std::abs(kept.frames[size_t(f)].pelvis[2] - r.frames[size_t(f)].pelvis[2]));
  }
  INFO("kept, the bad fit moved a neighbour's depth by " << worst_kept << " m");
  CHECK(worst_kept > 0.3);
}

// Another person of 0.8x the subject's size followed in frames 8-13 (its fits with the
// subject's shape a quarter farther, their keypoints met as well as ever): the judge sees the
// depth level step away and back, and the stage fills those frames from the subject's.
TEST_CASE("a run of fits at another depth level (a stand-in) is filled from the subject's frames", "[sequence][judge]") {
  Staged t(40);
  std::vector<FrameFit> islanded = t.per_frame;
  for (int f = 8; f < 14; ++f) {
    const double dz = 0.25 * islanded[size_t(f)].pelvis[2];
    islanded[size_t(f)].pelvis[2] += dz;
    islanded[size_t(f)].transl[2] += dz;
  }
  nn::ThreadLimit one(1);
  const SequenceFit r = t.sf.refine(t.in, islanded);
  for (int f = 0; f < kFrames; ++f) {
    INFO("frame " << f);
    CHECK(r.interpolated[size_t(f)] == (f >= 8 && f < 14 ? 1 : 0));
    CHECK((r.rejected[size_t(f)] & kImplausibleDepth) == (f >= 8 && f < 14 ? kImplausibleDepth : 0u));
    // Filled between the subject's frames 7 and 14: within 0.2 m of the clean fit's depth (1 m off as followed).
    if (f >= 8 && f < 14) CHECK(std::abs(r.frames[size_t(f)].pelvis[2] - t.per_frame[size_t(f)].pelvis[2]) < 0.2);
  }
}

TEST_CASE("the sequence options are checked in one place, naming the setting", "[sequence]") {
  auto message = [](SequenceOptions so) -> std::string {
    try {
      so.check();
    } catch (const std::invalid_argument& e) {
      return e.what();
    }
    return "";
  };
  CHECK(message({}).empty());
  SequenceOptions so;
  so.window = 3;
  CHECK_THAT(message(so), Catch::Contains("window must be at least 4"));
  so = {};
  so.overlap = -1;
  CHECK_THAT(message(so), Catch::Contains("overlap must not be negative"));
  so = {};
  so.window = 10;
  so.overlap = 8;
  CHECK_THAT(message(so), Catch::Contains("window - overlap must be at least 3 (window 10, overlap 8)"));
  so.overlap = 7;
  CHECK(message(so).empty());
  so.iterations = -1;
  CHECK_THAT(message(so), Catch::Contains("iterations"));
  CHECK_THROWS_AS(SequenceFitter(model(), nullptr, std::vector<double>(10, 0.0), per_frame_options(), so), std::invalid_argument);
}

TEST_CASE("a keypoint far off for a run of frames moves the stage's body little (the robust term), the plain L1 follows it", "[sequence]") {
  // The per-frame fits from the clean keypoints; the stage's keypoints with the left wrist
  // 300 px to the side in frames 8-15 (a bystander's wrist taken for the subject's, a run too
  // long and too plausible frame by frame for the judge to reject).
  const Refinable r;
  std::vector<FrameInput> bad = r.in;
  for (int f = 8; f < 16; ++f) bad[size_t(f)].coco[9 * 3] += 300;
  auto moved = [&](double sigma) {  // the largest joint displacement (m) the bad wrist causes
    SequenceOptions so;
    so.robust_sigma = sigma;
    const SequenceFitter sf(model(), nullptr, r.beta, per_frame_options(), so);
    const std::vector<float> a = joints(sf.refine(r.in, r.per_frame).frames, r.beta),
                             b = joints(sf.refine(bad, r.per_frame).frames, r.beta);
    double m = 0;
    for (size_t k = 0; k < a.size(); k += 3)
      m = std::max(m, std::sqrt(std::pow(a[k] - b[k], 2) + std::pow(a[k + 1] - b[k + 1], 2) + std::pow(a[k + 2] - b[k + 2], 2)));
    return m;
  };
  const double robust = moved(SequenceOptions{}.robust_sigma), plain = moved(0);
  INFO("largest joint displacement: " << 1e3 * robust << " mm robust, " << 1e3 * plain << " mm plain L1");
  CHECK(robust < 0.5 * plain);  // 17 against 99 mm when written
  CHECK(robust < 0.05);
}
