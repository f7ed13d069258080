#include "eval/real.h"

#include <algorithm>
#include <cmath>

#include <Eigen/Dense>

#include "eval/metrics.h"
#include "nn/io/io.h"
#include "nn/io/json.h"

namespace eval {

const char* const kRealPointNames[kRealPoints] = {"RHip",      "LHip",   "RKnee",  "LKnee",  "RAnkle", "LAnkle", "RShoulder",
                                                  "LShoulder", "RElbow", "LElbow", "RWrist", "LWrist", "Nose"};
const int kRealPointJoint[kRealPoints] = {2, 1, 5, 4, 8, 7, 17, 16, 19, 18, 21, 20, 24};

namespace {

constexpr int kRHip = 0, kLHip = 1, kRShoulder = 6, kLShoulder = 7;

double median(std::vector<double> v) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}
double mean(const std::vector<double>& v) {
  double s = 0;
  for (double x : v) s += x;
  return v.empty() ? 0 : s / double(v.size());
}

Eigen::Vector3d point(const double* p, int i) { return Eigen::Vector3d(p[3 * i], p[3 * i + 1], p[3 * i + 2]); }

// The left-right axis of 13 points [13, 3]: from the right hip and shoulder to the left ones.
Eigen::Vector3d left_right(const double* p) {
  return (point(p, kLHip) - point(p, kRHip) + point(p, kLShoulder) - point(p, kRShoulder)).normalized();
}

}  // namespace

RealTruth load_real_truth(const std::string& path) {
  json::Value js;
  try {
    js = json::Value::parse(nn::read_file(path), path);
  } catch (const json::Error& e) {
    throw nn::IoError(std::string(e.what()) + " (malformed JSON)");
  }
  const json::Value* frames = js.is_object() ? js.find("frames") : nullptr;
  if (!frames || !frames->is_array()) throw nn::IoError(path + ": needs \"frames\": a list of {name: [x, y, z]} objects");
  RealTruth t;
  t.source = path;
  for (size_t f = 0; f < frames->size(); ++f) {
    const json::Value& fr = (*frames)[f];
    if (!fr.is_object()) throw nn::IoError(path + ": frame " + std::to_string(f) + " is not an object");
    std::vector<double> pts(size_t(kRealPoints) * 3, std::nan(""));
    for (int k = 0; k < kRealPoints; ++k) {
      const json::Value* p = fr.find(kRealPointNames[k]);
      if (!p || p->is_null()) continue;
      if (!p->is_array() || p->size() != 3)
        throw nn::IoError(path + ": frame " + std::to_string(f) + " \"" + kRealPointNames[k] + "\" is not [x, y, z]");
      for (int d = 0; d < 3; ++d) {
        const json::Value& v = (*p)[size_t(d)];
        if (!v.is_number() || !std::isfinite(v.as_number()))
          throw nn::IoError(path + ": frame " + std::to_string(f) + " \"" + kRealPointNames[k] + "\" has a non-number");
        pts[size_t(3 * k + d)] = v.as_number();
      }
    }
    t.frames.push_back(std::move(pts));
  }
  if (t.frames.empty()) throw nn::IoError(path + ": no frames");
  return t;
}

RealScores score_real(const std::vector<RealFit>& fits, const RealTruth& truth) {
  RealScores s;
  s.truth_frames = int(truth.frames.size());
  s.fitted_frames = int(fits.size());
  s.frames = std::max(s.truth_frames, s.fitted_frames);
  std::vector<double> pa, root, depth, facing, jump, truth_jump;
  double prev_z = std::nan(""), prev_truth_z = std::nan("");
  for (size_t f = 0; f < truth.frames.size(); ++f) {
    const std::vector<double>& t = truth.frames[f];
    bool complete = true;
    for (double v : t) complete = complete && std::isfinite(v);
    const double tz = 0.5 * (t[3 * kRHip + 2] + t[3 * kLHip + 2]);
    const bool fitted = f < fits.size() && fits[f].ok && fits[f].joints45.size() == 45 * 3;
    if (!fitted || !complete) {
      prev_z = prev_truth_z = std::nan("");
      continue;
    }
    double p[kRealPoints * 3];
    float pf[kRealPoints * 3], tf[kRealPoints * 3];
    for (int k = 0; k < kRealPoints; ++k)
      for (int d = 0; d < 3; ++d) {
        p[3 * k + d] = fits[f].joints45[size_t(3 * kRealPointJoint[k] + d)];
        pf[3 * k + d] = float(p[3 * k + d]);
        tf[3 * k + d] = float(t[size_t(3 * k + d)]);
      }
    ++s.scored;
    double by_point[kRealPoints];
    pa.push_back(1e3 * pa_mpjpe(pf, tf, kRealPoints, by_point));
    for (int k = 0; k < kRealPoints; ++k) s.point_pa_mm[k] += 1e3 * by_point[k];
    const float rp[3] = {0.5f * (pf[0] + pf[3]), 0.5f * (pf[1] + pf[4]), 0.5f * (pf[2] + pf[5])};
    const float rt[3] = {0.5f * (tf[0] + tf[3]), 0.5f * (tf[1] + tf[4]), 0.5f * (tf[2] + tf[5])};
    root.push_back(1e3 * aligned_error(pf, tf, kRealPoints, rp, rt));
    const double z = 0.5 * (p[3 * kRHip + 2] + p[3 * kLHip + 2]);
    depth.push_back(1e3 * (z - tz));
    const double c = std::max(-1.0, std::min(1.0, left_right(p).dot(left_right(t.data()))));
    facing.push_back(std::acos(c) * 180 / M_PI);
    if (std::isfinite(prev_z)) jump.push_back(1e3 * std::fabs(z - prev_z));
    if (std::isfinite(prev_truth_z)) truth_jump.push_back(1e3 * std::fabs(tz - prev_truth_z));
    prev_z = z;
    prev_truth_z = tz;
  }
  s.pa_mpjpe_mm = mean(pa);
  for (double& e : s.point_pa_mm) e /= std::max(s.scored, 1);
  s.root_aligned_mm = mean(root);
  s.depth_mean_mm = mean(depth);
  std::vector<double> abs_depth;
  for (double d : depth) abs_depth.push_back(std::fabs(d)), s.depth_over_500mm += std::fabs(d) > 500;
  s.depth_median_abs_mm = median(abs_depth);
  s.facing_mean_deg = mean(facing);
  s.facing_median_deg = median(facing);
  s.jump_median_mm = median(jump);
  s.jump_max_mm = jump.empty() ? 0 : *std::max_element(jump.begin(), jump.end());
  s.truth_jump_median_mm = median(truth_jump);
  return s;
}

}  // namespace eval
