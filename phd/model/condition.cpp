#include "phd/model/condition.h"

#include <algorithm>
#include <cmath>

#include "smpl/body_model.h"

namespace phd {

void encode_condition(const float coco[smpl::kCocoKeypoints * 3], const float bbox[4], const smpl::Camera& K,
                      float kp[smpl::kCocoKeypoints * 3], float crop[3]) {
  const double side = std::max(1e-3, double(bbox[2]));
  const double cx = bbox[0] + 0.5 * bbox[2], cy = bbox[1] + 0.5 * bbox[3];
  for (int k = 0; k < smpl::kCocoKeypoints; ++k) {
    const bool seen = coco[3 * k + 2] > 0;
    kp[3 * k] = seen ? float((coco[3 * k] - cx) / side) : 0.f;
    kp[3 * k + 1] = seen ? float((coco[3 * k + 1] - cy) / side) : 0.f;
    kp[3 * k + 2] = coco[3 * k + 2];
  }
  crop[0] = float((cx - 0.5 * K.width) / K.fx);
  crop[1] = float((cy - 0.5 * K.height) / K.fy);
  crop[2] = float(side / K.fx);
}

PointNormalizer PointNormalizer::fit(const std::vector<std::vector<float>>& clouds) {
  const size_t n = size_t(smpl::kPoints) * 3;
  PointNormalizer z;
  z.mean.assign(n, 0.f);
  z.stddev.assign(n, 1.f);
  if (clouds.empty()) return z;
  std::vector<double> s(n, 0.0), s2(n, 0.0);
  for (const auto& c : clouds)
    for (int p = 0; p < smpl::kPoints; ++p)
      for (int a = 0; a < 3; ++a) {
        const double v = double(c[size_t(p) * 3 + size_t(a)]) - c[size_t(kPelvisPoint) * 3 + size_t(a)];
        s[size_t(p) * 3 + size_t(a)] += v;
        s2[size_t(p) * 3 + size_t(a)] += v * v;
      }
  const double N = double(clouds.size());
  for (size_t i = 0; i < n; ++i) {
    const double m = s[i] / N;
    z.mean[i] = float(m);
    // The pelvis itself is always 0: a unit scale keeps it well defined.
    z.stddev[i] = float(std::max(std::sqrt(std::max(s2[i] / N - m * m, 0.0)), 1e-3));
  }
  return z;
}

void PointNormalizer::normalize(const float* pts, float* out) const {
  for (int p = 0; p < smpl::kPoints; ++p)
    for (int a = 0; a < 3; ++a) {
      const size_t i = size_t(p) * 3 + size_t(a);
      out[i] = (pts[i] - pts[size_t(kPelvisPoint) * 3 + size_t(a)] - mean[i]) / stddev[i];
    }
}

void PointNormalizer::denormalize(const float* x, float* out) const {
  for (size_t i = 0; i < size_t(smpl::kPoints) * 3; ++i) out[i] = x[i] * stddev[i] + mean[i];
}

}  // namespace phd
