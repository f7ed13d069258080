// eval/real.h — scoring a fit of a real recording against 3D pseudo-truth in the camera's
// frame (truth_markers_camera.json, as in Pose2Sim's multi-view triangulation: named
// points in metres, x right, y down, z forward, one object per frame).
//
// The body model's joints matched to the named points (smpl::BodyModel's 45 joints):
//   RHip 2, LHip 1, RKnee 5, LKnee 4, RAnkle 8, LAnkle 7, RShoulder 17, LShoulder 16,
//   RElbow 19, LElbow 18, RWrist 21, LWrist 20, Nose 24 (the nose vertex keypoint).
// The hips are the body model's hip joints, which sit where a detector's hip keypoints
// (from which the pseudo-truth is triangulated) sit to within a few centimetres.
//
// Figures (frames where the fit and all matched points exist):
//   PA-MPJPE      after the best similarity transform, over the matched points (and by point)
//   root-aligned  mean point error after moving the fit's mid-hip onto the truth's
//   depth         mid-hip z of the fit minus the truth's: mean (signed), median |.|, frames > 0.5 m off
//   facing        angle between the fit's and the truth's left-right axis (hips + shoulders), degrees
//   depth jump    |z(t) - z(t-1)| of the fit's mid-hip over consecutive fitted frames: median, max
//                 (and the truth's own median as a reference)
#pragma once

#include <string>
#include <vector>

namespace eval {

constexpr int kRealPoints = 13;
extern const char* const kRealPointNames[kRealPoints];
extern const int kRealPointJoint[kRealPoints];  // index among the body model's 45 joints

struct RealTruth {
  std::string source;
  // Per frame the kRealPoints points [13, 3] in metres (NaN where the file has none).
  std::vector<std::vector<double>> frames;
};
// Throws nn::IoError naming the file and the problem.
RealTruth load_real_truth(const std::string& path);

// One fitted frame: ok and its 45 joints [45, 3] in camera coordinates (metres).
struct RealFit {
  bool ok = false;
  std::vector<float> joints45;
};

struct RealScores {
  // frames: of the recording, the larger of the truth's and the fit's counts (a truth file
  // shorter than the video leaves the rest unscored, and says so); the figures below are
  // means over the scored frames, meaningless (0) when none is.
  int frames = 0, scored = 0, truth_frames = 0, fitted_frames = 0;
  double pa_mpjpe_mm = 0, root_aligned_mm = 0;
  double depth_mean_mm = 0, depth_median_abs_mm = 0;
  int depth_over_500mm = 0;
  double facing_mean_deg = 0, facing_median_deg = 0;
  double jump_median_mm = 0, jump_max_mm = 0, truth_jump_median_mm = 0;
  double point_pa_mm[kRealPoints] = {};  // each point's mean error after the frame's similarity alignment (PA-MPJPE by point)
};
// fits[i] is truth frame i (either may be shorter: the rest count as not scored).
RealScores score_real(const std::vector<RealFit>& fits, const RealTruth& truth);

}  // namespace eval
