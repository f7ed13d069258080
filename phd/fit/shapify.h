// phd/fit/shapify.h — SHAPify (docs/method.md §6): a person's shape from one rest-pose frame.
//
// Unknowns: the root rotation as small angles (pitch, yaw, roll) about the camera axes
// applied to "upright, facing the camera"; the 23 joint rotations theta (starting at the
// rest pose); beta; the pelvis position p. Objective
//   L_rep = sum_k c_k (|du_k| + |dv_k|) / sum_k c_k       (pixels, the COCO-17 keypoints)
//         + lambda_beta |beta|^2 + lambda_h |H(beta) - h| + lambda_w |W(beta) - w|
// with (0.1, 100, 10) when the height h (m) and weight w (kg) are given, and (1, 1, 1)
// with the model's population means otherwise. Adam with per-parameter learning rates
// that favour beta and pitch (released configuration: 500 iterations; beta 1e-2, pitch
// and depth 1e-3, roll, yaw, theta and x/y 1e-4). Initialisation: depth
// Z = f * SW(mean shape) / SW(2D shoulders), x/y from the 2D pelvis (mid-hips).
#pragma once

#include <string>
#include <vector>

#include "phd/data/synth.h"
#include "smpl/body_model.h"

namespace phd {

enum class RestPose { TPose, IPose };

struct ShapifyOptions {
  int iterations = 500;
  int shape_dims = 10;  // leading shape components fitted
  // The released configuration's rates are beta 1e-2, pitch and depth 1e-3, the rest 1e-4,
  // constant. Ours start 10x higher for beta and depth and decay (cosine to 1 %): measured on
  // noise-free frames of random shapes (tests/phd/test_shapify.cpp), 500 constant-rate iterations
  // leave beta far from converged (24.6 mm mean vertex error; 3000 iterations: 7.4 mm), the
  // decayed schedule gets 7.7 mm in 500.
  double lr_beta = 1e-1, lr_pitch = 1e-3, lr_depth = 1e-2;
  double lr_roll_yaw = 1e-4, lr_pose = 1e-4, lr_xy = 1e-4;
  // Every rate follows a cosine from 1x down to lr_final x over the iterations (1 = constant).
  double lr_final = 0.01;
  // lambda_beta, lambda_h, lambda_w with and without measurements.
  double with_measurements[3] = {0.1, 100, 10};
  double without_measurements[3] = {1, 1, 1};
};

struct ShapifyInput {
  float coco[51];  // the rest-pose frame's keypoints (pixels, confidence)
  smpl::Camera K;
  RestPose rest = RestPose::TPose;
  double height = 0;  // metres; 0 = unknown
  double weight = 0;  // kg; 0 = unknown
};

struct ShapifyResult {
  std::vector<double> beta;       // [shape_dims]
  double pose[72];                // the calibration frame: phi (camera axes), theta
  double transl[3];               // the body layer's translation (pelvis = J0(beta) + transl)
  double height = 0, weight = 0;  // H(beta), W(beta)
  // Final loss terms: reprojection (px), lambda_beta |beta|^2, lambda_h |H - h|, lambda_w |W - w|.
  double loss_rep = 0, loss_beta = 0, loss_height = 0, loss_weight = 0;
  double seconds = 0;
};

// Holds what is computed once per body model (the volume polynomial).
class Shapifier {
 public:
  explicit Shapifier(const smpl::BodyModel& model, const ShapifyOptions& opt = {});
  const ShapifyOptions& options() const { return opt_; }
  // Throws std::invalid_argument when the frame cannot be calibrated from (no shoulders
  // or hips with confidence, a bad focal, a negative height or weight).
  ShapifyResult run(const ShapifyInput& in) const;

 private:
  const smpl::BodyModel* m_;
  ShapifyOptions opt_;
  smpl::VolumePolynomial vol_;
};

inline ShapifyResult shapify(const smpl::BodyModel& model, const ShapifyInput& in, const ShapifyOptions& opt = {}) {
  return Shapifier(model, opt).run(in);
}

}  // namespace phd
