#include "phd/fit/judge.h"

#include <algorithm>
#include <cmath>

#include "phd/data/keypoints_io.h"
#include "phd/data/synth.h"
#include "smpl/rotation.h"

namespace phd {

namespace {

const char* const kNames[kFrameFlagCount] = {"skipped",      "subject_lost", "non_finite",  "high_reprojection", "implausible_depth",
                                             "outside_view", "interpolated", "facing_flip", "partial_body"};

// The keypoints' extent in pixels (the larger side of the box of points with confidence
// >= confident_min, phd/data/synth.h: 0.3, or less for a detector whose confidences run
// low); 0 when fewer than 4 such points.
double keypoint_extent(const float* coco) {
  double lo[2] = {INFINITY, INFINITY}, hi[2] = {-INFINITY, -INFINITY};
  int n = 0;
  const float min_conf = confident_min(coco);
  for (int k = 0; k < smpl::kCocoKeypoints; ++k) {
    if (!(coco[3 * k + 2] >= min_conf)) continue;
    ++n;
    for (int d = 0; d < 2; ++d) lo[d] = std::min(lo[d], double(coco[3 * k + d])), hi[d] = std::max(hi[d], double(coco[3 * k + d]));
  }
  return n >= 4 ? std::max(hi[0] - lo[0], hi[1] - lo[1]) : 0;
}

// No shoulder, no hip, or no knee and no ankle, confidently seen (judge.h, partial_body).
bool partial_body(const float* coco) {
  const float min_conf = confident_min(coco);
  auto seen = [&](int k) { return coco[3 * k + 2] > 0 && coco[3 * k + 2] >= min_conf; };
  return !(seen(5) || seen(6)) || !(seen(11) || seen(12)) || !(seen(13) || seen(14) || seen(15) || seen(16));
}

// Facing flips (judge.h): a usable frame whose left-right axis (phi applied to the model's
// +X) lies more than facing_flip_deg from that of more than half of the usable frames
// within +-facing_window, at least 2 of them.
void flag_facing_flips(const std::vector<FrameFit>& fits, const std::vector<bool>& usable, const JudgeOptions& opt,
                       std::vector<uint32_t>& flags) {
  const size_t n = fits.size();
  const size_t w = size_t(std::max(0, opt.facing_window));
  std::vector<smpl::Vec3> side(n, smpl::Vec3::Zero());
  for (size_t i = 0; i < n; ++i)
    if (usable[i]) side[i] = smpl::axis_angle_to_matrix(smpl::Vec3(fits[i].pose[0], fits[i].pose[1], fits[i].pose[2])).col(0);
  const double cos_max = std::cos(opt.facing_flip_deg * M_PI / 180);
  for (size_t i = 0; i < n; ++i) {
    if (!usable[i]) continue;
    int seen = 0, away = 0;
    for (size_t j = i >= w ? i - w : 0; j <= std::min(n - 1, i + w); ++j) {
      if (j == i || !usable[j]) continue;
      ++seen;
      if (side[i].dot(side[j]) < cos_max) ++away;
    }
    if (seen >= 2 && 2 * away > seen) flags[i] |= kFacingFlip;
  }
}

double median_of(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

// Depth islands (judge.h, implausible_depth): the usable frames split where the depth level
// steps, and the runs between a step and a step back flagged.
void flag_depth_islands(const std::vector<FrameFit>& fits, const std::vector<bool>& usable, const JudgeOptions& opt,
                        std::vector<uint32_t>& flags) {
  std::vector<size_t> u;  // the usable frames, in order
  for (size_t i = 0; i < fits.size(); ++i)
    if (usable[i]) u.push_back(i);
  const size_t m = u.size(), k = size_t(std::max(1, opt.level_window));
  if (m < 2 * k) return;
  auto z = [&](size_t q) { return fits[u[q]].pelvis[2]; };
  auto level = [&](size_t a, size_t b) {  // the median depth of usable frames [a, b)
    std::vector<double> zs;
    for (size_t q = a; q < b; ++q) zs.push_back(z(q));
    return median_of(zs);
  };
  auto apart = [&](double a, double b) { return std::fabs(a - b) > std::max(opt.jump_m, opt.jump_share * std::min(a, b)); };
  // A step at p: the level of the k frames from p against the k before differs by more than
  // the jump rule's margin, and at least half of that between frames p - 1 and p, which are
  // at most one skipped frame apart (a person walking toward the camera changes the level
  // too, but gradually; one out of view for a while may come back anywhere).
  std::vector<size_t> cut = {0};
  double last = 0;  // the last step's change
  for (size_t p = k; p + k <= m; ++p) {
    const double before = level(p - k, p), after = level(p, p + k), d = after - before;
    if (u[p] - u[p - 1] > 2 || !apart(before, after) || std::fabs(z(p) - z(p - 1)) < 0.5 * std::fabs(d)) continue;
    if (cut.size() > 1 && p - cut.back() < k && d * last > 0) {  // one step per change: the larger frame-to-frame one
      if (std::fabs(z(p) - z(p - 1)) > std::fabs(z(cut.back()) - z(cut.back() - 1))) cut.back() = p;
      continue;
    }
    cut.push_back(p);
    last = d;
  }
  cut.push_back(m);
  // An island: a run whose level is apart from the runs either side of it, which are not apart
  // from each other, and no longer than either of them (the subject is the one seen longer).
  for (size_t r = 1; r + 2 < cut.size(); ++r) {
    const size_t a = cut[r], b = cut[r + 1];
    const double mid = level(a, b), prev = level(cut[r - 1], a), next = level(b, cut[r + 2]);
    if (!apart(mid, prev) || !apart(mid, next) || apart(prev, next)) continue;
    if (b - a > a - cut[r - 1] || b - a > cut[r + 2] - b) continue;
    for (size_t q = a; q < b; ++q) flags[u[q]] |= kImplausibleDepth;
  }
}

}  // namespace

const char* flag_name(int bit) { return bit >= 0 && bit < kFrameFlagCount ? kNames[bit] : "unknown"; }

std::vector<std::string> flag_names(uint32_t flags) {
  std::vector<std::string> out;
  for (int b = 0; b < kFrameFlagCount; ++b)
    if (flags & (1u << b)) out.push_back(kNames[b]);
  return out;
}

bool fit_is_finite(const FrameFit& f) {
  for (double v : f.pose)
    if (!std::isfinite(v)) return false;
  for (int d = 0; d < 3; ++d)
    if (!std::isfinite(f.transl[d]) || !std::isfinite(f.pelvis[d])) return false;
  return std::isfinite(f.reprojection_px);
}

std::vector<uint32_t> judge_frames(const std::vector<FrameFit>& fits, const std::vector<FrameEvidence>& evidence, const smpl::Camera& K,
                                   double height_m, const JudgeOptions& opt) {
  const size_t n = fits.size();
  std::vector<uint32_t> flags(n, 0);
  std::vector<bool> usable(n, false);  // fitted and finite: its depth counts for the neighbours
  for (size_t i = 0; i < n; ++i) {
    const FrameFit& f = fits[i];
    if (i < evidence.size() && evidence[i].subject_lost) flags[i] |= kSubjectLost;
    if (!f.ok) {
      flags[i] |= kSkipped;
      continue;
    }
    if (!fit_is_finite(f)) {
      flags[i] |= kNonFinite;
      continue;
    }
    const double z = f.pelvis[2];
    if (i < evidence.size() && evidence[i].interpolated) {  // no keypoints of its own: only where it lies
      flags[i] |= kInterpolated;
      if (!(z > 0)) flags[i] |= kOutsideView;
      continue;
    }
    usable[i] = true;
    const double extent = i < evidence.size() && evidence[i].coco ? keypoint_extent(evidence[i].coco) : 0;
    if (i < evidence.size() && evidence[i].coco && partial_body(evidence[i].coco)) flags[i] |= kPartialBody;
    if (f.reprojection_trimmed_px > std::max(opt.reprojection_min_px, opt.reprojection_share * extent)) flags[i] |= kHighReprojection;
    if (z < opt.min_depth_m) flags[i] |= kImplausibleDepth;
    if (extent > 0 && extent < opt.min_extent_px) flags[i] |= kImplausibleDepth;
    if (extent > 0 && height_m > 0) {
      const double base = K.fy * height_m / extent;
      if (z < opt.depth_low * base || z > opt.depth_high * base) flags[i] |= kImplausibleDepth;
    }
    if (!(z > 0)) {
      flags[i] |= kOutsideView;
    } else {
      const double u = K.fx * f.pelvis[0] / z + K.cx, v = K.fy * f.pelvis[1] / z + K.cy;
      const double mx = 0.1 * K.width, my = 0.1 * K.height;
      if (u < -mx || u > K.width + mx || v < -my || v > K.height + my) flags[i] |= kOutsideView;
    }
  }
  // Depth jumps: against the median of the usable frames within +-2 (itself included, so
  // that one wrong frame does not make its neighbours look wrong).
  for (size_t i = 0; i < n; ++i) {
    if (!usable[i]) continue;
    std::vector<double> zs;
    for (size_t j = i >= 2 ? i - 2 : 0; j <= std::min(n - 1, i + 2); ++j)
      if (usable[j]) zs.push_back(fits[j].pelvis[2]);
    if (zs.size() < 3) continue;
    const double med = median_of(zs);
    const double z = fits[i].pelvis[2];
    if (std::fabs(z - med) > std::max(opt.jump_m, opt.jump_share * z)) flags[i] |= kImplausibleDepth;
  }
  flag_depth_islands(fits, usable, opt, flags);
  flag_facing_flips(fits, usable, opt, flags);
  return flags;
}

}  // namespace phd
