// phd/data/synth.h — synthetic observations of a posed body: phone-like cameras and 2D
// keypoints with a detector-like noise model (docs/method.md §10). Used by training, evaluation
// and the demo. Seeded and deterministic: every sample draws from its own stream.
//
// Frames. World: Y up, the ground at y = 0, metres. Camera: OpenCV (x right, y down,
// z forward), pixels with (0, 0) the centre of the top-left pixel. A body's pose in
// camera coordinates is (phi, theta, p): phi the pelvis orientation, theta the 23
// relative rotations, p the pelvis position (docs/method.md §1).
#pragma once

#include <cstdint>
#include <utility>
#include <vector>

#include "nn/rng.h"
#include "smpl/body_layer.h"
#include "smpl/body_model.h"
#include "smpl/camera.h"

namespace phd {

// The body in the world: 24 axis-angle rotations (pose[0..2] the root orientation in
// world axes) and the pelvis position in the world.
struct WorldPose {
  double pose[smpl::kPoseDims];
  double transl[3];
};

struct CameraSampling {
  double focal_min = 1400, focal_max = 1600;  // pixels
  double portrait_prob = 0.5;                 // 1440 x 1920, else 1920 x 1080
  double distance_min = 2, distance_max = 8;  // camera to pelvis, horizontal, metres
  double height_min = 1, height_max = 2;      // camera above the ground, metres
  double roll_sigma_deg = 3;                  // small roll
  double aim_jitter = 0.25;                   // aim point offset, as a share of the body's size
  double image_scale = 1.0;                   // resolution and focal scaled (a smaller video)
};

// Per COCO keypoint, detection noise in pixels: sigma = pixel_sigma * (0.5 + 0.25 Z / 1 m)
// * kappa_k / 0.05, with kappa the COCO keypoint constants (hips are loosest), Z the
// pelvis depth. Confidence = 0.65 + 0.35 exp(-(e / 2 sigma)^2) - U(0, 0.1) for inliers
// (e = the pixel error), U(0.05, 0.4) for outliers, 0 for missing points.
struct DetectorNoise {
  double pixel_sigma = 2.0;
  double outlier_prob = 0.03, outlier_sigma = 40;  // pixels
  double swap_prob = 0.01;                         // left/right swap of one limb pair
  double missing_prob = 0.02;
  bool enabled = true;  // false: exact projections with confidence 1
  // Self-occlusion (off by default; phd_train --self-occlusion): a point with a surface
  // point of the body more than occluder_depth nearer the camera within occluder_radius of
  // its ray (metres, at the point's depth) is hidden, as a real detector sees it: missing
  // with hidden_missing_prob, else a guess hidden_sigma_scale times as noisy as an inlier
  // at a confidence in [hidden_conf_lo, hidden_conf_hi].
  bool self_occlusion = false;
  double occluder_depth = 0.15, occluder_radius = 0.06;
  double hidden_missing_prob = 0.3, hidden_sigma_scale = 4, hidden_conf_lo = 0.1, hidden_conf_hi = 0.45;
};

// Which COCO-17 points of a body are hidden by the body itself (DetectorNoise's rule):
// points [283 * 3] in camera coordinates (the 238 surface points, then the 45 joints),
// surface_part [238] each surface point's body part (BodyModel::vertex_part), hidden[17]
// out. A limb's joint (elbow, wrist, knee, ankle) is never hidden by its own limb beyond it
// (the foot in front of its ankle is how an ankle is seen); the face is, by the head.
void self_occluded(const float* points, const int* surface_part, const DetectorNoise& noise, bool hidden[smpl::kCocoKeypoints]);
// The body part (BodyModel::vertex_part) of each of the model's 238 surface points.
std::vector<int> surface_parts(const smpl::BodyModel& model);

struct Observation {
  // Truth.
  std::vector<double> beta;      // [B]
  double pose[smpl::kPoseDims];  // phi (camera axes) then theta
  double transl[3];              // pelvis position, camera coordinates
  std::vector<float> joints45;   // [45, 3] camera coordinates
  std::vector<float> points;     // [283, 3] camera coordinates
  // Camera and detections.
  smpl::Camera K;
  float coco[smpl::kCocoKeypoints * 3];  // x, y, confidence in image pixels, COCO-17 order
  float bbox[4];                         // x, y, w, h of the person (from the detections, 1.2x, square)
};

class Synthesizer {
 public:
  Synthesizer(const smpl::BodyModel& model, CameraSampling cams = {}, DetectorNoise noise = {});

  // Observations of the given world poses and shapes (shapes[i] or shapes[0] for all),
  // each seen by a freshly sampled camera. Deterministic in (seed, index): sample i uses
  // stream seed + i, whatever the thread count.
  std::vector<Observation> observe(const std::vector<WorldPose>& poses, const std::vector<std::vector<double>>& shapes,
                                   uint64_t seed) const;
  // The same with the camera given (one smpl::Camera and world-to-camera rigid transform).
  Observation observe_with_camera(const WorldPose& pose, const std::vector<double>& beta, const smpl::Camera& K,
                                  const double R_world_to_cam[9], const double cam_center[3], nn::Rng& rng) const;

  // Detector-like 2D keypoints from exact projections (COCO order) into out[17 * 3].
  // Points outside the image (when K is given) are missing: confidence 0.
  // hidden[17] (optional): the points the body hides (self_occluded), detected as such.
  void detect(const float* exact_xy, double depth, nn::Rng& rng, float* out, const smpl::Camera* K = nullptr,
              const bool* hidden = nullptr) const;
  // A phone-like camera that sees the given world joints ([F * 45, 3]: one or more frames).
  void sample_camera(const std::vector<float>& world_joints, nn::Rng& rng, smpl::Camera* K, double R[9], double C[3]) const;

  const DetectorNoise& noise() const { return noise_; }

 private:
  const smpl::BodyModel* model_;
  smpl::BodyLayer<double> layer_;
  CameraSampling cams_;
  DetectorNoise noise_;
  std::vector<int> surface_part_;  // [238] the body part of each surface point
  // Fills o (whose beta is set) from the pose's world points [283, 3] and the camera.
  void finish(Observation& o, const WorldPose& wp, const double* world_points, const smpl::Camera& K, const double R[9], const double C[3],
              nn::Rng& rng) const;
};

// Rest poses for shape calibration (theta only; the root is set by the caller):
// the T-pose (all zero: the template's pose) and the I-pose (arms down at the sides).
void t_pose(double theta69[smpl::kThetaDims]);
void i_pose(double theta69[smpl::kThetaDims]);

// Shapes drawn from the model's prior: beta ~ N(0, scale^2 I).
std::vector<double> sample_shape(const smpl::BodyModel& model, nn::Rng& rng, double scale = 1.0);

// COCO-17's skeleton, for drawing.
extern const std::vector<std::pair<int, int>> kCocoEdges;

// The person's box from keypoints above min_conf: their extent, enlarged 1.2x and made
// square about its centre (x, y, w, h in pixels). Returns false if fewer than 2 points.
bool keypoint_box(const float* kp, int count, float min_conf, float box[4]);
// The confidence from which a COCO-17 point counts as confidently seen: 0.3 (training's
// detector model puts its inliers at 0.55-1 and its outliers at 0.05-0.4), or half the
// median confidence of the person's detected points when that is lower: a detector whose
// confidences run low (a weak model, a blurred video: 0.1-0.45) would otherwise have the
// person's box, and the judge's extent, drawn round a random part of the body.
float confident_min(const float coco[smpl::kCocoKeypoints * 3]);
// The person's box as training saw it: from the COCO-17 keypoints of confidence >=
// confident_min (0.3 on training's detections), else from any with confidence > 0. False
// if fewer than 2 such points.
bool person_box(const float coco[smpl::kCocoKeypoints * 3], float box[4]);

}  // namespace phd
