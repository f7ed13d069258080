// phd/fit/sequence.h — the sequence stage for video (docs/method.md §14): after the
// per-frame fits (phd/fit/fit.h, parallel and batched), a joint optimisation over a
// sliding window of frames that removes their jitter and depth jumps.
//
// Per window of frames t (the per-frame fits' poses as the start and as the prior):
//   L = sum_t data_t                                  (the fitter's keypoint term, robust as its own)
//     + lambda_joints sum_t mean_j |rel_tj - rel*_tj|                  (pull toward the per-frame fit:
//     + lambda_theta sum_t |theta_t - theta*_t| + lambda_pelvis sum_t |p_t - p*_t|   pelvis-relative joints, pose, pelvis)
//     + lambda_smooth sum_t mean_j rho(J_{t+1,j} - 2 J_tj + J_{t-1,j}; eps_smooth)   (camera-space joints)
//     + lambda_smooth_rel sum_t mean_j w_tj rho(rel_{t+1,j} - 2 rel_tj + rel_{t-1,j}; eps_smooth)  (pelvis-relative)
//     + lambda_depth sum_t rho(p_{t+1,z} - 2 p_tz + p_{t-1,z}; eps_depth)             (pelvis depth)
// rho(a; eps) = sqrt(|a|^2 + eps^2) - eps (Charbonnier: quadratic below eps, linear above, so
// a real fast movement costs in proportion to its size, not its square); w_tj = 1 in a first
// pass, then larger where that pass's joint is still, in a second (still_boost). Windows of
// `window` frames; each later window holds the two frames before its start fixed at the
// previous window's result (the acceleration across the boundary stays penalised) and
// re-optimises the previous window's last `overlap` frames, so memory is bounded for any
// length of video and windows run one after another.
//
// Segments: the usable frames (phd::has_usable_keypoints) in order; a cut (every keypoint
// seen in two consecutive usable frames moved by more than cut_fraction of the person box
// side) starts a new segment, and so does a gap in the frame numbers (FrameInput::gap_before):
// no smoothing crosses either. Skipped frames inside a
// segment are filled by interpolation (slerp of every joint rotation, the pelvis linearly),
// then smoothed with the others without a data term; before the first or after the last
// fitted frame of a segment (and between segments) the nearest fitted frame is held.
// Such frames come back ok and marked interpolated.
#pragma once

#include <cstdint>
#include <functional>
#include <vector>

#include "phd/fit/fit.h"
#include "smpl/body_layer.h"
#include "smpl/body_model.h"

namespace phd {

struct SequenceOptions {
  int window = 32;  // frames optimised together
  // The per-frame fits' FitOptions::hypotheses under the stage (0: the FitOptions' own). One:
  // the stage averages over neighbouring frames what the mean of K fits averages over
  // hypotheses (tuning set, phd-seq MPJPE 47.0 / 48.2 mm with one, 47.5 / 48.2 from the
  // mean of 3, seeds 1 / 2; fit.h), at a third of the per-frame cost.
  int per_frame_hypotheses = 1;
  int overlap = 8;  // frames of a window re-optimised by the next one
  // The constants were chosen on tuning sets (./phd_data benchmark --split val --frames 30
  // --seed 2, never the reported benchmark). On 4 subjects, from per-frame fits of MPJPE
  // 80.8, C-MPJPE 190.9 mm, accel 112.6, accel_cam 281.6 mm/frame^2: at the rates of the
  // per-frame fit (3e-3, 1e-3, 1e-3 constant) and 100 iterations the optimisation stopped
  // far from its optimum (accel 36.7 at any lambda_smooth from 100 to 300); at these rates
  // and 200 iterations: MPJPE / C-MPJPE mm, accel / accel_cam mm/frame^2
  //   lambda_smooth 30:  65.0 / 138.7, 27.7 / 27.4      lr_p 3e-2: 66.4 / 149.2, 16.8 / 18.3
  //   lambda_smooth 100: 66.3 / 126.9, 17.1 / 18.5      lr_p 2e-1: 66.6 / 109.1, 18.4 / 19.9
  //                                                     lr_p 3e-1: 67.6 / 99.9, 19.6 / 22.1
  // (right column at lambda_smooth 100); lambda_depth 1 instead of 10: 66.2 / 124.2, 17.4 / 18.5.
  // Then on 8 subjects (--subjects 8, seeds 1 and 2 averaged; per-frame 81.4 / 162.8, 121 /
  // 281; docs/RESULTS.md, Table 7): only the ratio lambda_data / lambda_smooth matters much
  //   lambda_smooth 30:  65.6 / 108.3, 20.0 / 23.2      lambda_smooth 100: 74.8 / 123.0, 16.7 / 21.7
  //   lambda_smooth 50:  68.8 / 113.0, 17.6 / 21.5      lambda_smooth 300: 78.7 / 133.4, 16.2 / 22.2
  // (lambda_data 30 at lambda_smooth 100 is lambda_smooth 33's result): 50 takes 6 mm off
  // MPJPE and 10 off C-MPJPE for 1 mm/frame^2 of accel, accel_cam unchanged (10 since the
  // pelvis-relative term below, Dec 24, session 12).
  int iterations = 200;
  double lr_theta = 3e-2, lr_phi = 3e-2, lr_p = 1e-1;
  double lr_final = 0.1;                          // the rates' cosine decay ends at this fraction
  double lambda_data = FitOptions{}.lambda_data;  // as the per-frame fit (box-side units)
  // The robust data term's scale (FitOptions::robust_sigma, a share of the person box's side;
  // 0: the plain L1). The per-frame fit's 0.05 lets go of a keypoint 2 % of the box off by half
  // (influence (sigma / (sigma + e))^2), and the stage then let the smoothness and the
  // per-frame targets override real detections: on camera 01 of the Pose2Sim recording a
  // correct raised wrist (confidence 0.6-0.7, 8 px from the pseudo-truth) stayed 100-125 px
  // off for 30 frames. The flagged frames are no targets (reject_flagged), so the stage's
  // inputs have met the robust per-frame fit already. On the tuning set (8 subjects, seeds
  // 1 / 2 averaged, 100 iterations; MPJPE / C-MPJPE mm, accel mm/frame^2; spread 1.0-1.2 mm):
  //   0.05 (the per-frame fit's): 50.6 / 97.8, 13.3    0.1: 48.3 / 93.8, 13.3
  //   0.2: 47.6 / 92.3, 13.7    0.3: 47.6 / 92.2, 13.9    0.5: 47.6 / 91.6, 14.2    0: 48.4 / 91.8, 15.0
  // every seed 2.5-3.1 mm better at 0.2 than at 0.05. By lambda_smooth_rel's rule (the lowest
  // MPJPE within 0.5 of the lowest accel) 0.2 it is; the per-frame fit stays at 0.05 (0.1 /
  // 0.2 there: C-MPJPE +2.8 / +7.5 mm, the stage's result unchanged).
  double robust_sigma = 0.2;
  double lambda_joints = 1, lambda_theta = 0.1, lambda_pelvis = 0.1;
  double lambda_smooth = 10, eps_smooth = 0.002;  // metres / frame^2
  // lambda_smooth's factor on the limbs' joints (knees, ankles, feet, elbows, wrists, hands),
  // which move fastest in real motion. On the tuning set (8 subjects, fitting seeds 1-2,
  // 100 iterations; MPJPE / C-MPJPE mm, accel / accel_cam mm/frame^2, docs/RESULTS.md Table 7):
  //   0.25: 51.7 / 104.6, 25.6 / 28.8     1: 52.6 / 105.5, 16.9 / 20.7     4: 59.7 / 119.5, 18.4 / 22.4
  //   0.5:  51.0 / 104.2, 19.1 / 22.5     2: 56.8 / 112.9, 17.2 / 21.4
  // Less smoothing of the limbs lets their per-frame noise through faster than the real
  // motion (on the running clip 07_12 the stage's accel, 43-48, is near the truth's own
  // acceleration, 45-52: the per-frame fits get the strides wrong, so there is no real leg
  // motion to keep); more costs MPJPE. 1 it is.
  double smooth_limbs = 1;
  // The pelvis-relative joints' acceleration, the quantity `accel` measures (VIBE / TCMR /
  // WHAM): lambda_smooth_rel sum_t mean_j rho(rel_{t+1,j} - 2 rel_tj + rel_{t-1,j}; eps_smooth).
  // The camera-space term above smooths rel only where the pelvis's own acceleration is
  // small: inside rho's linear part a joint's relative jitter hardly changes the cost. On the
  // tuning set (8 subjects, seeds 1 / 2, 100 iterations; MPJPE / C-MPJPE mm, accel /
  // accel_cam mm/frame^2, each the mean of the two seeds, spread 0.2-1.4 mm, 0.1-0.3):
  //   lambda_smooth (ls) 50, no rel term (the default before): 52.8 / 104.1, 16.8 / 20.7
  //   ls 75, no rel term:                                      55.9 / 109.5, 16.5 / 21.1
  //   ls 50, rel 10 / 25 / 50 / 100:  53.2 / 104.2, 15.5 / 20.1    54.4 / 106.4, 14.8 / 19.9
  //                                   56.6 / 109.6, 14.4 / 19.9    58.8 / 112.7, 14.1 / 19.8
  //   ls 30, rel 25 / 35 / 50:        52.4 / 102.1, 14.7 / 19.2    53.2 / 103.2, 14.4 / 19.0
  //                                   54.4 / 104.6, 14.1 / 18.9
  //   ls 20, rel 25 / 35 / 50:        51.3 / 100.7, 14.8 / 19.2    52.1 / 101.4, 14.3 / 18.9
  //                                   53.4 / 102.7, 14.1 / 18.8
  //   ls 15, rel 35 / 40:             51.7 / 100.2, 14.4 / 19.0    52.1 / 100.5, 14.2 / 19.0
  //   ls 10, rel 35 / 50:             51.1 / 98.8, 14.4 / 19.3     52.7 / 100.2, 14.0 / 19.3
  //   ls 25, rel 25 / 35:             52.0 / 101.3, 14.7 / 19.2    52.7 / 102.1, 14.3 / 18.9
  //   ls 40, rel 40:                  54.4 / 105.8, 14.4 / 19.3    ls 0, rel 40: 51.2 / 99.0, 14.6 / 32.0
  // The rule, fixed before choosing: the lowest MPJPE among the settings within 0.5 of the
  // lowest accel (13.9). That is ls 10, rel 35: every figure at or below the old default's
  // (accel -2.4, the slow clips' jitter more than halved, MPJPE -1.7, C-MPJPE -5.3); without
  // the camera-space term the pelvis's path is left unsmoothed (accel_cam 32).
  double lambda_smooth_rel = 35;
  // Motion-adaptive smoothing: where a joint is still, its pelvis-relative acceleration term
  // weighs up to still_boost times more. The stage runs once as above, a probe; each joint's
  // pelvis-relative speed v in the probe's result at each frame (its change over +-2 frames)
  // sets the factor 1 + (still_boost - 1) exp(-(v / still_speed)^2), and the stage runs
  // again from the per-frame fits with those weights. A still body's residual wander (the
  // slow clips' 3-7 mm/frame^2 of accel where the truth's own is 0.5) is smoothed more, a
  // limb in real fast motion (the running clip's 100 mm/frame) keeps the weight above. On
  // the tuning set (8 subjects, seeds 1 / 2 averaged, 100 iterations; MPJPE / C-MPJPE mm,
  // accel / accel_cam mm/frame^2; the one pass: 51.3 / 98.9, 14.5 / 19.6):
  //   still_speed 0.01: still_boost 2 / 3 / 5 / 10   50.7 / 98.3, 13.7 / 19.1   50.7 / 98.1, 13.5 / 18.8
  //                                                   50.6 / 97.8, 13.3 / 18.6   51.5 / 98.5, 13.2 / 18.4
  //   still_boost 3: still_speed 0.005 / 0.02         51.0 / 98.5, 13.8 / 19.0   51.0 / 97.8, 13.4 / 18.8
  // (the second pass started from the probe's result rather than from the per-frame fits:
  // 52.2 mm MPJPE at still_boost 10 against 51.5, as 400 iterations cost, the data term's
  // longer optimisation fitting the keypoints' noise). The rule of lambda_smooth_rel's choice
  // (the lowest MPJPE within 0.5 of the lowest accel) picks still_boost 5: every figure below
  // the one pass's. 1: one pass.
  double still_boost = 5, still_speed = 0.01;  // -, metres / frame
  double lambda_depth = 10, eps_depth = 0.002;
  bool smooth = true;  // the joints' acceleration terms (camera-space and pelvis-relative)
  bool depth = true;   // the pelvis depth's acceleration term
  double cut_fraction = 0.5;
  // Per-frame fits that phd/fit/judge.h rejects (high_reprojection, implausible_depth,
  // outside_view, facing_flip: a scrambled or mirrored frame's fit) are no targets: they are
  // filled like skipped frames (from their neighbours, flagged interpolated). As targets
  // they pulled the frames around them along: one scrambled frame moved 36 neighbours (about
  // +-8 frames) 0.5-1.5 m in depth, unflagged. Not when more than a third of a video's fitted
  // frames are rejected (a camera that is not the video's, say): then there would be little
  // left to fill from, and every frame keeps its fit and its flags.
  bool reject_flagged = true;
  // Throws std::invalid_argument naming the first setting out of range (window >= 4,
  // overlap >= 0, window - overlap >= 3, iterations >= 0, still_boost >= 1, still_speed > 0);
  // SequenceFitter checks with it.
  void check() const;
};

struct SequenceFit {
  std::vector<FrameFit> frames;       // one per input frame; ok for every frame of a segment
  std::vector<uint8_t> interpolated;  // 1: no usable keypoints, filled from its neighbours
  std::vector<int> segment;           // the frame's segment (0, 1, ... in order; -1: no fitted frame at all)
  // Per frame: the judge's flags of its per-frame fit when that fit was rejected and the
  // frame interpolated instead (SequenceOptions::reject_flagged), else 0.
  std::vector<uint32_t> rejected;
  double seconds = 0;  // the sequence stage alone (the per-frame fits not included)
};

// True when b looks like a different shot from a: every keypoint usable in both moved by
// more than `fraction` of the larger person box side (and at least 2 were seen in both).
bool is_cut(const FrameInput& a, const FrameInput& b, double fraction);

// The per-frame fits' options under the stage: fit with its hypotheses replaced by
// opt.per_frame_hypotheses unless that is 0. SequenceFitter and phd_eval's phd-seq methods.
FitOptions under_stage(FitOptions fit, const SequenceOptions& opt);

class SequenceFitter {
 public:
  // The per-frame fitter's arguments (fit.h; its hypotheses replaced by
  // opt.per_frame_hypotheses unless that is 0), plus the sequence stage's options.
  SequenceFitter(const smpl::BodyModel& model, const PointPrior* prior, std::vector<double> beta, FitOptions fit = {},
                 SequenceOptions opt = {});
  const Fitter& per_frame() const { return fitter_; }
  const SequenceOptions& options() const { return opt_; }

  // The frames of one video in order: the per-frame fits (timing and progress as
  // Fitter::fit; timing->total then includes the sequence stage), then refine() (with
  // refine_progress).
  SequenceFit fit(const std::vector<FrameInput>& frames, FitTiming* timing = nullptr,
                  const std::function<void(int, int)>& progress = nullptr,
                  const std::function<void(int, int)>& refine_progress = nullptr) const;
  // The sequence stage alone, from given per-frame fits (one per frame, !ok for skipped).
  // Deterministic for any thread count. progress(done, total) after each window, done the
  // frames finished (a long video's stage takes a minute: 18,000 frames at 300 frames/s).
  SequenceFit refine(const std::vector<FrameInput>& frames, const std::vector<FrameFit>& per_frame,
                     const std::function<void(int, int)>& progress = nullptr) const;

 private:
  const smpl::BodyModel* m_;
  std::vector<double> beta_;
  Fitter fitter_;
  SequenceOptions opt_;
  smpl::BodyLayer<float> layer_;
  class Window;  // one window's optimisation (sequence.cpp)

  // Per frame: the judge's flags that reject its per-frame fit as a target (0: kept; all 0
  // when SequenceOptions::reject_flagged is off or more than a third would be rejected).
  std::vector<uint32_t> rejected_fits(const std::vector<FrameInput>& frames, const std::vector<FrameFit>& per_frame,
                                      const std::vector<char>& fitted) const;
  // Frames [begin, end) of cur optimised (the first `held` fixed), targets the per-frame fits;
  // motion (or null): the fits whose motion sets the pelvis-relative term's weights (still_boost).
  void optimise(const std::vector<FrameInput>& frames, const std::vector<FrameFit>& targets, const std::vector<uint8_t>& interpolated,
                int begin, int end, int held, std::vector<FrameFit>& cur, const std::vector<FrameFit>* motion) const;
};

}  // namespace phd
