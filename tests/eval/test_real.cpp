// The real-recording scores on known answers: a perfect fit scores 0, a depth offset shows in
// the depth figures and not in PA-MPJPE, a turned body in the facing error, a jump in the
// depth-jump figures; and the truth file's reader rejects what it cannot use.
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <string>

#include "eval/real.h"
#include "nn/io/io.h"

using namespace eval;

namespace {
// A standing body's 13 points (metres, camera frame), z = depth.
std::vector<double> body(double z, double yaw_deg = 0) {
  const double xyz[kRealPoints][3] = {{-0.1, 0, 0},     {0.1, 0, 0},     {-0.1, 0.45, 0}, {0.1, 0.45, 0},   {-0.1, 0.9, 0},
                                      {0.1, 0.9, 0},    {-0.2, -0.5, 0}, {0.2, -0.5, 0},  {-0.25, -0.2, 0}, {0.25, -0.2, 0},
                                      {-0.27, 0.05, 0}, {0.27, 0.05, 0}, {0, -0.7, -0.1}};
  const double c = std::cos(yaw_deg * M_PI / 180), s = std::sin(yaw_deg * M_PI / 180);
  std::vector<double> p;
  for (const auto& q : xyz) p.insert(p.end(), {c * q[0] + s * q[2], q[1], -s * q[0] + c * q[2] + z});
  return p;
}
RealFit fit_of(const std::vector<double>& p) {
  RealFit f;
  f.ok = true;
  f.joints45.assign(45 * 3, 0.f);
  for (int k = 0; k < kRealPoints; ++k)
    for (int d = 0; d < 3; ++d) f.joints45[size_t(3 * kRealPointJoint[k] + d)] = float(p[size_t(3 * k + d)]);
  return f;
}
}  // namespace

TEST_CASE("real-recording scores on known answers", "[eval][real]") {
  RealTruth t;
  for (int f = 0; f < 5; ++f) t.frames.push_back(body(3.0 + 0.01 * f));
  std::vector<RealFit> perfect;
  for (const auto& p : t.frames) perfect.push_back(fit_of(p));
  const RealScores a = score_real(perfect, t);
  CHECK(a.scored == 5);
  CHECK(a.pa_mpjpe_mm == Approx(0).margin(1e-3));
  CHECK(a.root_aligned_mm == Approx(0).margin(1e-3));
  CHECK(a.depth_median_abs_mm == Approx(0).margin(1e-3));
  CHECK(a.facing_mean_deg == Approx(0).margin(0.1));
  CHECK(a.jump_median_mm == Approx(10).margin(1e-3));
  CHECK(a.truth_jump_median_mm == Approx(10).margin(1e-3));
  // 0.6 m too far in frames 1 and 3, turned by 40 degrees in frame 2, frame 4 not fitted.
  std::vector<RealFit> off = perfect;
  off[1] = fit_of(body(3.61));
  off[3] = fit_of(body(3.63));
  off[2] = fit_of(body(3.02, 40));
  off[4].ok = false;
  const RealScores b = score_real(off, t);
  CHECK(b.scored == 4);
  CHECK(b.depth_over_500mm == 2);
  CHECK(b.depth_mean_mm == Approx(300).margin(1e-2));
  CHECK(b.pa_mpjpe_mm == Approx(0).margin(0.1));       // similarity-aligned: depth and yaw undone
  CHECK(b.facing_mean_deg == Approx(10).margin(0.1));  // 0, 0, 40, 0
  CHECK(b.facing_median_deg == Approx(0).margin(0.1));
  CHECK(b.jump_max_mm == Approx(610).margin(0.1));
  // One point (the left wrist) 0.13 m off in every frame: the by-point figures find it.
  std::vector<RealFit> wrist = perfect;
  for (RealFit& r : wrist) r.joints45[size_t(3 * eval::kRealPointJoint[11])] += 0.13f;
  const RealScores c = score_real(wrist, t);
  double others = 0;
  for (int k = 0; k < eval::kRealPoints; ++k)
    if (k != 11) others = std::max(others, c.point_pa_mm[k]);
  CHECK(std::string(eval::kRealPointNames[11]) == "LWrist");
  CHECK(c.point_pa_mm[11] > 5 * others);  // the alignment spreads a little of it over the rest
  CHECK(c.pa_mpjpe_mm > 0);
  double mean = 0;
  for (double e : c.point_pa_mm) mean += e / eval::kRealPoints;
  CHECK(mean == Approx(c.pa_mpjpe_mm).epsilon(1e-9));
}

TEST_CASE("the real-recording truth reader names the file and the problem", "[eval][real][io]") {
  nn::make_dirs("build/test_real");
  nn::write_file_atomic("build/test_real/none.json", "{\"units\": \"m\"}");
  CHECK_THROWS_WITH(load_real_truth("build/test_real/none.json"), Catch::Contains("none.json") && Catch::Contains("\"frames\""));
  nn::write_file_atomic("build/test_real/bad.json", "{\"frames\": [{\"RHip\": [1, 2]}]}");
  CHECK_THROWS_WITH(load_real_truth("build/test_real/bad.json"), Catch::Contains("bad.json: frame 0 \"RHip\" is not [x, y, z]"));
  nn::write_file_atomic("build/test_real/ok.json", "{\"frames\": [{\"RHip\": [1, 2, 3]}]}");
  const RealTruth t = load_real_truth("build/test_real/ok.json");
  CHECK(t.frames[0][0] == 1);
  CHECK(std::isnan(t.frames[0][3]));
}

TEST_CASE("real-recording scores count the frames of the longer of the truth and the fit", "[eval][real]") {
  RealTruth t;
  for (int f = 0; f < 3; ++f) t.frames.push_back(body(3.0));
  std::vector<RealFit> fits(5, fit_of(body(3.0)));
  const RealScores a = score_real(fits, t);  // a truth file missing the last two frames
  CHECK(a.frames == 5);
  CHECK(a.truth_frames == 3);
  CHECK(a.fitted_frames == 5);
  CHECK(a.scored == 3);
  fits.resize(2);
  const RealScores b = score_real(fits, t);
  CHECK(b.frames == 3);
  CHECK(b.scored == 2);
}
