// eval/metrics.h on cases whose answer is known: a similarity-transformed copy has
// PA error 0, a translated copy has C-MPJPE equal to the shift and MPJPE 0, a motion
// offset by a constant velocity has acceleration error 0, a known bump gives its value.
#include <catch2/catch.hpp>

#include <cmath>
#include <vector>

#include "eval/metrics.h"
#include "nn/rng.h"
#include "smpl/rotation.h"

namespace {

std::vector<float> random_joints(int n, uint64_t seed) {
  nn::Rng rng(seed);
  std::vector<float> j(size_t(n) * 3);
  for (float& x : j) x = float(0.3 * rng.normal());
  return j;
}

}  // namespace

TEST_CASE("metrics are zero or the known offset on transformed copies", "[eval]") {
  const int n = 24;
  const std::vector<float> a = random_joints(n, 1);
  const smpl::Mat3 R = smpl::axis_angle_to_matrix(smpl::Vec3(0.3, -1.1, 0.7));
  const double s = 1.3, t[3] = {0.2, -0.5, 3.0};
  std::vector<float> sim(a.size()), shifted(a.size());
  for (int j = 0; j < n; ++j) {
    const smpl::Vec3 p(a[size_t(j * 3)], a[size_t(j * 3 + 1)], a[size_t(j * 3 + 2)]);
    const smpl::Vec3 q = s * (R * p);
    for (int c = 0; c < 3; ++c) {
      sim[size_t(j * 3 + c)] = float(q[c] + t[c]);
      shifted[size_t(j * 3 + c)] = float(a[size_t(j * 3 + c)] + t[c]);
    }
  }
  CHECK(eval::pa_mpjpe(sim.data(), a.data(), n) == Approx(0).margin(1e-6));
  CHECK(eval::pa_mpjpe(a.data(), sim.data(), n) == Approx(0).margin(1e-6));
  CHECK(eval::mpjpe(sim.data(), a.data(), n) > 0.1);  // rotation and scale are not aligned away
  CHECK(eval::mpjpe(shifted.data(), a.data(), n) == Approx(0).margin(1e-6));
  const double shift = std::sqrt(t[0] * t[0] + t[1] * t[1] + t[2] * t[2]);
  CHECK(eval::c_mpjpe(shifted.data(), a.data(), n) == Approx(shift).epsilon(1e-6));
  CHECK(eval::point_error(shifted.data(), a.data()) == Approx(shift).epsilon(1e-6));
  // Vertices against references: the same shift on both cancels.
  const float ra[3] = {shifted[0], shifted[1], shifted[2]}, rb[3] = {a[0], a[1], a[2]};
  CHECK(eval::aligned_error(shifted.data(), a.data(), n, ra, rb) == Approx(0).margin(1e-6));
  const float zero[3] = {0, 0, 0};
  CHECK(eval::aligned_error(shifted.data(), a.data(), n, zero, zero) == Approx(shift).epsilon(1e-6));
}

TEST_CASE("MPJPE split along the camera's axes: a shift is aligned away, a joint moved in z or x lands in its part", "[eval]") {
  const int n = 24;
  const std::vector<float> a = random_joints(n, 2);
  std::vector<float> b = a;
  for (int j = 0; j < n; ++j) b[size_t(j * 3 + 2)] += 5.f;  // the whole body farther: aligned away
  double plane = -1, view = -1;
  eval::mpjpe_axes(b.data(), a.data(), n, &plane, &view);
  CHECK(plane == Approx(0).margin(1e-6));
  CHECK(view == Approx(0).margin(1e-6));
  b[size_t(3 * 3 + 2)] += 0.24f;  // joint 3 along the view
  b[size_t(7 * 3 + 0)] -= 0.48f;  // joint 7 sideways, and 0.36 up
  b[size_t(7 * 3 + 1)] += 0.36f;
  eval::mpjpe_axes(b.data(), a.data(), n, &plane, &view);
  CHECK(view == Approx(0.24 / n).epsilon(1e-4));  // float coordinates 5 m out
  CHECK(plane == Approx(0.6 / n).epsilon(1e-4));
  // The parts bound MPJPE: max(plane, view) <= MPJPE <= plane + view.
  const double e = eval::mpjpe(b.data(), a.data(), n);
  CHECK(e <= plane + view + 1e-9);
  CHECK(e >= std::max(plane, view) - 1e-9);
}

TEST_CASE("acceleration error: zero for a constant-velocity offset, the bump otherwise", "[eval]") {
  const int frames = 10, n = 3;
  const std::vector<float> base = random_joints(frames * n, 2);
  std::vector<float> moved(base.size()), bumped(base);
  for (int f = 0; f < frames; ++f)
    for (int k = 0; k < n * 3; ++k) moved[size_t(f * n * 3 + k)] = base[size_t(f * n * 3 + k)] + 0.01f * float(f) + 0.5f;
  CHECK(eval::accel_error(moved.data(), base.data(), frames, n) == Approx(0).margin(1e-5));
  // One joint of one frame moved by d along x: the second differences at f-1, f, f+1 change
  // by d, -2d, d for that joint: mean over (frames - 2) * n terms of |.|.
  const float d = 0.05f;
  bumped[size_t((4 * n + 1) * 3)] += d;
  const double expect = (d + 2 * d + d) / double((frames - 2) * n);
  CHECK(eval::accel_error(bumped.data(), base.data(), frames, n) == Approx(expect).epsilon(1e-4));
  CHECK(eval::accel_error(base.data(), base.data(), 2, n) == 0);
}

TEST_CASE("acceleration error with a validity mask: a skipped frame's zeros never count", "[eval]") {
  const int frames = 10, n = 3;
  const std::vector<float> base = random_joints(frames * n, 4);
  std::vector<float> fit(base);
  const float d = 0.05f;
  fit[size_t((2 * n + 1) * 3)] += d;                               // a bump at frame 2 (counted)
  for (int k = 0; k < n * 3; ++k) fit[size_t(6 * n * 3 + k)] = 0;  // frame 6 skipped: zeros
  std::vector<uint8_t> valid(size_t(frames), 1);
  valid[6] = 0;
  int counted = -1;
  // Frames 5, 6, 7 need frame 6: 8 inner frames less 3 = 5 counted; the bump adds d, 2d, d at frames 1, 2, 3.
  const double masked = eval::accel_error(fit.data(), base.data(), frames, n, valid.data(), &counted);
  CHECK(counted == 5);
  CHECK(masked == Approx(4 * d / double(5 * n)).epsilon(1e-4));
  CHECK(eval::accel_error(fit.data(), base.data(), frames, n) > 10 * masked);  // unmasked, the zeros dominate
  std::vector<uint8_t> none(size_t(frames), 0);
  CHECK(eval::accel_error(fit.data(), base.data(), frames, n, none.data(), &counted) == 0);
  CHECK(counted == 0);
}

TEST_CASE("acceleration, pelvis-aligned: a moving pelvis cancels; the mean acceleration of a parabola", "[eval]") {
  const int frames = 8, n = 4;
  const std::vector<float> base = random_joints(frames * n, 3);
  std::vector<float> carried(base), parabola(base.size(), 0.f);
  for (int f = 0; f < frames; ++f)
    for (int j = 0; j < n; ++j) {
      carried[size_t((f * n + j) * 3)] += 0.02f * float(f * f);             // every joint carried along x, accelerating
      parabola[size_t((f * n + j) * 3 + 1)] = 0.5f * 0.04f * float(f * f);  // second difference 0.04 along y
    }
  CHECK(eval::accel_error(carried.data(), base.data(), frames, n) == Approx(0.04).epsilon(1e-4));
  CHECK(eval::accel_error_aligned(carried.data(), base.data(), frames, n) == Approx(0).margin(1e-5));
  CHECK(eval::mean_accel(parabola.data(), frames, n, false) == Approx(0.04).epsilon(1e-4));
  CHECK(eval::mean_accel(parabola.data(), frames, n, true) == Approx(0).margin(1e-6));
  CHECK(eval::mean_accel(parabola.data(), 2, n, false) == 0);
}
