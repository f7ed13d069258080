// phd/model/condition.h — what PointDiT sees of a frame and how its points are expressed.
//
// Condition (docs/method.md §2-3, deviation): per COCO keypoint (x, y, confidence) in crop
// coordinates — (u - box centre) / box side, so the box spans [-0.5, 0.5] — and one
// crop token ((box centre x - W/2) / f, (box centre y - H/2) / f, box side / f) that
// tells where the crop sits relative to the focal length.
// Points: the 283 camera-space points minus the pelvis (camera-rotated body frame, no
// translation), normalised per point and axis by a mean and standard deviation computed
// once over training samples and stored with the weights.
#pragma once

#include <string>
#include <vector>

#include "phd/data/synth.h"
#include "smpl/body_model.h"

namespace phd {

void encode_condition(const float coco[smpl::kCocoKeypoints * 3], const float bbox[4], const smpl::Camera& K,
                      float kp_out[smpl::kCocoKeypoints * 3], float crop_out[3]);

struct PointNormalizer {
  std::vector<float> mean, stddev;  // [283 * 3]
  // From camera-space point clouds [n][283 * 3] (pelvis-relative after subtraction).
  static PointNormalizer fit(const std::vector<std::vector<float>>& clouds);
  // Camera-space points [283 * 3] -> normalised, pelvis-relative [283 * 3].
  void normalize(const float* points, float* out) const;
  // The inverse, up to the pelvis position (added by the caller): pelvis-relative points.
  void denormalize(const float* x, float* out) const;
  bool empty() const { return mean.empty(); }
};

constexpr int kPelvisPoint = smpl::kSurface;  // the pelvis joint's index among the 283 points (the joints follow the surface)

}  // namespace phd
