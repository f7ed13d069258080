// phd/fit/shapify.h — SHAPify (docs/method.md §6): a person's shape from one rest-pose frame,
// the pick of that frame from a video, and the fall-back shape when the fit is poor.
//
// Unknowns: the root rotation as small angles (pitch, yaw, roll) about the camera axes
// applied to a start "upright, turned by yaw0 about the camera's vertical from facing it";
// the 23 joint rotations theta (starting at the rest pose); beta; the pelvis position p.
// Objective
//   L_rep = sum_k c_k rho(|du_k| + |dv_k|) / sum_k c_k    (pixels, the COCO-17 keypoints)
//         + lambda_beta |beta|^2 + lambda_h |H(beta) - h| + lambda_w |W(beta) - w|
// with rho the saturating L1 of losses.h keypoint_robust (or the plain L1), (0.1, 100, 10)
// when the height h (m) and weight w (kg) are given, and (1, 1, 1) with the model's
// population means otherwise. Adam with per-parameter learning rates that favour beta and
// pitch. The fit runs from every start yaw0 (yaw_hypotheses of them, evenly spaced) and, for
// RestPose::Auto, from both rest poses; the lowest final objective wins. Each start's p is
// the (robust) least-squares pelvis of the mean shape's rest pose turned by yaw0.
#pragma once

#include <string>
#include <vector>

#include "phd/data/keypoints_io.h"
#include "phd/data/synth.h"
#include "smpl/body_model.h"

namespace phd {

// Auto: unknown, or any near-rest pose: the fit starts from both and keeps the better.
enum class RestPose { TPose, IPose, Auto };

struct ShapifyOptions {
  int iterations = 500;
  int shape_dims = 10;  // leading shape components fitted
  // The released configuration's rates are beta 1e-2, pitch and depth 1e-3, the rest 1e-4,
  // constant. Ours start 10x higher for beta and depth and decay (cosine to 1 %): measured on
  // noise-free frames of random shapes (tests/phd/test_shapify.cpp), 500 constant-rate iterations
  // leave beta far from converged (24.6 mm mean vertex error; 3000 iterations: 7.4 mm), the
  // decayed schedule gets 7.7 mm in 500.
  double lr_beta = 1e-1, lr_pitch = 1e-3, lr_depth = 1e-2;
  // theta's rate is 1e-2 (released: 1e-4) because a real rest pose is not the template's:
  // on the real Pose2Sim rest frames (docs/method.md §6) 1e-4 left 90 and 29 px, 1e-2 10.6
  // and 5.5 px; the noise-free shape test moves from 6.3 to 7.6 mm.
  double lr_roll = 1e-4, lr_pose = 1e-2, lr_xy = 1e-4;
  // The root's yaw is free: the fit starts from yaw_hypotheses yaws 360 / n degrees apart
  // (1: facing the camera only, the released method's assumption), and the yaw's own rate
  // must cover half the spacing: 15 degrees = 0.26 rad in 500 decayed steps.
  int yaw_hypotheses = 12;
  double lr_yaw = 2e-3;
  // The robust keypoint term and pelvis start (as FitOptions::robust_sigma): sigma =
  // robust_sigma x the person box's side, pixels. 0: the plain L1 and least squares.
  double robust_sigma = 0.1;
  // The quality verdict: the fit is poor when its keypoint error (loss_rep, pixels) is above
  // poor_share x the person box's side.
  double poor_share = 0.02;
  // ... and when the person's box is under min_box_px on a side: a person 20 px tall fits to
  // a tenth of a pixel, yet its keypoints, a few pixels off each, cannot tell one build from
  // another (at 100 px a pixel is 1 % of the height).
  double min_box_px = 100;
  // Every rate follows a cosine from 1x down to lr_final x over the iterations (1 = constant).
  double lr_final = 0.01;
  // lambda_beta, lambda_h, lambda_w with and without measurements (h in metres, w in kg).
  // The paper's lambda_h is 100: against lambda_w 10, one kilogram then costs as much as
  // 10 cm, and both terms are L1, so where the keypoints favour another build the fit keeps
  // the weight and gives up the height (on the real Pose2Sim rest frame: 1.72 m and 120 kg
  // given, 1.81 m fitted; 1.50 m and 100 kg, 1.74 m). At 1000 (1 cm as much as 1 kg) every
  // such pair is met to the centimetre and the kilogram, with the same keypoint error
  // (10.9 px against 10.6 for the subject's own 1.72 m and 70 kg).
  double with_measurements[3] = {0.1, 1000, 10};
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
  std::vector<double> beta;       // [shape_dims] (the fitted shape, also when poor)
  double pose[72];                // the calibration frame: phi (camera axes), theta
  double transl[3];               // the body layer's translation (pelvis = J0(beta) + transl)
  double height = 0, weight = 0;  // H(beta), W(beta)
  // Final loss terms: the keypoint error (px: sum_k c_k (|du_k| + |dv_k|) / sum_k c_k, plain
  // L1 also when the fit was robust), lambda_beta |beta|^2, lambda_h |H - h|, lambda_w |W - w|.
  double loss_rep = 0, loss_beta = 0, loss_height = 0, loss_weight = 0;
  double seconds = 0;
  double start_yaw = 0;             // the winning start's yaw0 (radians)
  RestPose rest = RestPose::TPose;  // and rest pose
  // The verdict: poor when loss_rep > poor_threshold_px (ShapifyOptions::poor_share) or the
  // person is too small (min_box_px); then
  // use fallback_beta (height_shape of the given height, the zero shape without one).
  bool poor = false;
  bool too_small = false;  // poor because the person's box is under ShapifyOptions::min_box_px
  double box_px = 0;       // the person's box side, pixels
  double poor_threshold_px = 0;
  std::vector<double> fallback_beta;  // [shape_dims]
  // The shape to use: beta, or fallback_beta when poor.
  const std::vector<double>& shape() const { return poor ? fallback_beta : beta; }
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

// The mean shape scaled to a height (docs/method.md §6): beta = t g / |g| along the
// gradient g of H(beta) at the mean shape (the direction that changes height most), t by
// Newton's method so that H(beta) = height. [dims]; height <= 0: the zero shape.
std::vector<double> height_shape(const smpl::BodyModel& model, double height, int dims);

// How far the 2D keypoints coco [51] are from a rest pose (docs/method.md §6), degrees: the
// mean over the torso (mid-shoulders to mid-hips), the 4 leg segments and the 4 arm segments
// of each segment's angle to the image's vertical (the arms: to the vertical or the
// horizontal, whichever is nearer, for the I- and T-pose). Infinity when a shoulder, elbow,
// wrist, hip, knee or ankle has confidence below 0.3.
double rest_pose_score(const float coco[smpl::kCocoKeypoints * 3]);

// The frame of a video closest to a rest pose (lowest rest_pose_score; the earliest of
// equals), for --calibration auto; -1 when no frame has all 12 limb keypoints.
int pick_rest_frame(const std::vector<Keypoints2D>& frames);

inline ShapifyResult shapify(const smpl::BodyModel& model, const ShapifyInput& in, const ShapifyOptions& opt = {}) {
  return Shapifier(model, opt).run(in);
}

}  // namespace phd
