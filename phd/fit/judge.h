// phd/fit/judge.h — every fitted frame judged, so that a result is never reported good when
// it is not. Flags (a frame may carry several; none means all is well):
//
//   skipped            not fitted: no person, or fewer than 2 usable keypoints
//   subject_lost       people in the frame, none of them the tracked subject (phd/data/track.h)
//   non_finite         a parameter or joint of the fit is NaN or infinite
//   high_reprojection  the mean confidence-weighted keypoint error, without the one keypoint
//                      of the largest error when 8 or more are seen (FrameFit::
//                      reprojection_trimmed_px: one wrong detection does not flag a body that
//                      fits the rest), exceeds
//                      max(reprojection_min_px, reprojection_share x the keypoints' extent)
//   implausible_depth  the pelvis depth z lies outside [depth_low, depth_high] x f H / e
//                      (f the focal length, H the subject's height, e the keypoints' extent
//                      in pixels: a body of height H spans between 0.25 H (folded up) and
//                      1.3 H (arms raised) of itself in any view), or below min_depth_m,
//                      or the keypoints span less than min_extent_px (no detector sees a
//                      whole body that small: the keypoints are not pixels, and the depth
//                      that fits them, f H / e, is hundreds of metres),
//                      or it jumps against the neighbouring frames: |z - median of the
//                      fitted z within +-2 frames, itself included| > max(jump_m, jump_share x z),
//                      or it lies in a run of frames whose depth level stepped away and back:
//                      the median z of the level_window (5) fitted frames from frame p against
//                      that of the 5 before differs by more than max(jump_m, jump_share x the
//                      smaller), at least half of it between frames p - 1 and p, at most one
//                      skipped frame apart (a step: no walking person changes depth so; one
//                      out of view for a while may come back anywhere); a run between two steps whose level
//                      is so apart from the runs either side, which are not apart from each
//                      other, and no longer than either, is flagged. It is another person of
//                      another size followed in the subject's place (fitted with the subject's
//                      shape, at the depth that size implies: on the Pose2Sim recording with a
//                      stand-in 0.85x the subject's size in frames 40-59, 0.5-0.7 m too far and
//                      no other flag), or a block of failed fits. A run of 3 or more frames;
//                      shorter ones the +-2 rule sees.
//   outside_view       the pelvis projects outside the image by more than a tenth of its size,
//                      or lies behind the camera
//   interpolated       filled in from neighbouring frames, not fitted (set by the sequence stage)
//   facing_flip        the body's left-right axis (the root rotation phi applied to the model's
//                      +X) lies more than facing_flip_deg (90) from its direction in most of
//                      the fitted frames within +-facing_window (5) frames (more than half of
//                      those, and at least 2): the body turned round against its neighbours.
//                      It is the fit following a left/right swap of the keypoints (a
//                      detector's, or a mirrored frame), which fits the 2D about as well as
//                      the truth does (the swapped labels are the body turned about its
//                      vertical), so that no other flag sees it. No body turns that fast:
//                      beyond 90 degrees against most of +-5 frames takes 90 degrees in 3
//                      frames, 900 degrees/s at 30 frames/s; the fastest turn in the 58 CMU BVH
//                      clips (7028 frames at 30 frames/s) is 77 degrees in 5 frames, and the
//                      rule flags none of their true root rotations. A run of up to 5 swapped
//                      frames is caught (in a sequence's first or last 5 frames a good frame
//                      next to such a run may be flagged with it); a fit that turned only part
//                      way (the sequence stage's blend) is not. Measured: clean tune-s2 and
//                      bench/cmu-val fits, 1440 frames per frame and with the sequence stage,
//                      1 flagged (per frame, and itself 214 mm MPJPE off), the Pose2Sim
//                      recording (200) none; 5 mirrored frames in each of the 8 tune-s2
//                      subjects: 25 of 40 flagged per frame (none before), 13 of 40 with the
//                      sequence stage; 5 in each Pose2Sim camera: 10 of 10 per frame (none
//                      before; with the sequence stage their keypoint error flags them already)
//   partial_body       no shoulder, no hip, or no knee and no ankle, confidently seen
//                      (confidence >= confident_min, phd/data/synth.h): the legs out of the
//                      image (a desk or webcam video) or hidden, or the person half out of
//                      it (walking in or out), so the unseen part's pose, and with the legs
//                      the pelvis and its depth, are the prior's guess, not fitted. On the Pose2Sim recording with the hips and legs
//                      dropped the fits were 160-200 mm PA-MPJPE and 0.3-0.6 m off in depth, most frames under no other flag (the unchanged
//                      recording: none flagged). Ankles alone out of view (the feet cut by the image's lower edge, a common phone framing)
//                      are not flagged: the knees still place the legs. No reason for the sequence stage to refuse the fit (sequence.h):
//                      the part seen is fitted as well as ever.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "phd/fit/fit.h"
#include "smpl/camera.h"

namespace phd {

enum FrameFlag : uint32_t {
  kSkipped = 1u << 0,
  kSubjectLost = 1u << 1,
  kNonFinite = 1u << 2,
  kHighReprojection = 1u << 3,
  kImplausibleDepth = 1u << 4,
  kOutsideView = 1u << 5,
  kInterpolated = 1u << 6,
  kFacingFlip = 1u << 7,
  kPartialBody = 1u << 8,
};
constexpr int kFrameFlagCount = 9;
const char* flag_name(int bit);  // "skipped", ... for bit 0 .. kFrameFlagCount - 1
std::vector<std::string> flag_names(uint32_t flags);

struct JudgeOptions {
  double reprojection_min_px = 15, reprojection_share = 0.06;
  double depth_low = 0.25, depth_high = 1.3, min_depth_m = 0.3, min_extent_px = 8;
  double jump_m = 0.3, jump_share = 0.1;
  int level_window = 5;  // frames either side of a depth step
  double facing_flip_deg = 90;
  int facing_window = 5;
};

// What judging a frame needs besides its fit: the keypoints it was fitted to (COCO-17
// pixels and confidence), whether the subject was lost there and whether the frame was
// interpolated rather than fitted.
struct FrameEvidence {
  const float* coco = nullptr;
  bool subject_lost = false;
  bool interpolated = false;  // filled in by the sequence stage: flagged, its own keypoints not judged
};

// Flags for every frame; height_m is the subject's height (the fitted body's).
std::vector<uint32_t> judge_frames(const std::vector<FrameFit>& fits, const std::vector<FrameEvidence>& evidence, const smpl::Camera& K,
                                   double height_m, const JudgeOptions& opt = {});

// True when every parameter of the fit is finite.
bool fit_is_finite(const FrameFit& f);

}  // namespace phd
