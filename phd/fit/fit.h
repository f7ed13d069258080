// phd/fit/fit.h — prior-guided fitting of every frame (docs/method.md §7): the subject's shape
// beta* fixed, each frame's root rotation phi, joint rotations theta and pelvis position
// p fitted to its 2D keypoints with the point prior guiding the optimisation.
//
// Per frame and iteration:
//   L = lambda_data * sum_k c_k m_k(it) rho(|du_k| + |dv_k|) / box side (data term)
//     + lambda_prior * (L_p + L_a)                                       (point distillation)
//   L_p = lambda_p (mean_j |x0_j - P_j| + 0.1 mean_v |x0_v - P_v|)   pelvis-aligned, metres
//         over the 24 joints j and the 259 surface/keypoint vertices v
//   L_a = lambda_phi |phi_g - phi| + lambda_theta |theta_g - theta|
// rho is the saturating L1 sigma e / (sigma + e) (robust_sigma; the plain L1 when 0) and
// m_k(it) the keypoint schedule (shoulders and hips for the first quarter, then also the
// head, elbows and knees until half-way, then all). Every `refresh_every` iterations the
// current 283 points are re-noised to sigma ~ 0.75 and denoised by PointDiT conditioned on
// the keypoints and beta* into x0; (phi_g, theta_g) is the point fitter's reading of x0.
// phi is optimised as a small rotation delta about a reference (phi = exp(delta) R_ref),
// so the angle term compares deltas. Adam with per-group rates (theta 3e-3, phi and p 1e-3),
// from prior-sample starts each following a cosine down to 0.1x of itself (lr_final).
//
// Initialisation: a prior sample through the point fitter, a given pose (an external
// regressor's output), or the previous frame's result; p by weighted linear least squares
// of the projection equations.
#pragma once

#include <cstdint>
#include <functional>
#include <vector>

#include "phd/data/synth.h"
#include "phd/fit/losses.h"
#include "phd/fit/point_fitter.h"
#include "phd/model/prior.h"
#include "smpl/body_layer.h"
#include "smpl/body_model.h"
#include "smpl/rotation.h"

namespace phd {

enum class InitSource { PriorSample, Given, Previous };

struct FitOptions {
  int iterations = 100;
  double lr_theta = 3e-3, lr_phi = 1e-3, lr_p = 1e-3;
  // With point distillation (prior) from prior-sample starts, the rates follow a cosine from
  // 1x at the first iteration to lr_final x at the last (1: constant, the paper's and the
  // released code's, the default until session 23). Given and previous-frame starts, and
  // the data term alone, keep constant rates: a start that is not the prior's has farther
  // to travel, and on the tuning set (seed 1, 100 iterations, MPJPE / PA-MPJPE / C-MPJPE)
  // phd-previous-init went 58.1 / 45.4 / 132.0 at constant rates, 59.3 / 48.5 / 134.7 at
  // 0.3, 60.9 / 50.8 / 135.8 at 0.1, phd-regressor-init's C-MPJPE 87.9, 93.4, 102.9 (its
  // MPJPE 47.9, 46.5, 48.4), phd-structured-init 52.6, 49.7, 50.2 (mixed). At a
  // constant rate each round's fresh targets keep moving the fit by Adam's full step to the
  // end, and phd-no-angle's PA-MPJPE rose with iterations (session 22, cmu-val seeds 1-4:
  // 48.7 -> 49.1 -> 49.2 mm at 100 -> 200 -> 300). On the two tuning sets (session 23,
  // sweep_fit_round11.configs; first set seeds 1 / 2 averaged, the second set seeds 1 / 2),
  // MPJPE / PA-MPJPE in mm at 100 -> 300 iterations:
  //   constant      phd 59.8 / 46.6 -> 58.4 / 45.8, 51.9 / 39.9 -> 51.3 / 39.6
  //                 phd-no-angle 60.8 / 47.9 -> 59.7 / 47.5, 52.3 / 40.5 -> 52.0 / 40.6
  //   lr_final 0.3  phd 59.9 / 46.7 -> 58.2 / 45.7, 51.5 / 39.6 -> 50.7 / 39.2 (seed 1)
  //                 phd-no-angle 60.7 / 47.6 -> 59.6 / 47.2, 51.8 / 40.2 -> 51.5 / 40.1 (seed 1)
  //   lr_final 0.1  phd 60.0 / 46.7 -> 58.4 / 45.7, 51.6 / 39.7 -> 50.7 / 39.2
  //                 phd-no-angle 60.8 / 47.6 -> 59.7 / 47.2, 51.8 / 40.2 -> 51.3 / 40.0
  // (the seed spread 1.7 / 1.1 mm). At 0.1, MPJPE and PA-MPJPE of both methods fall or hold
  // at 100 -> 200 -> 300 on each set and seed, where at constant rates phd-no-angle's
  // PA-MPJPE went up and down (first set seed 1: 47.2 -> 47.7 -> 47.2; second set seed 2:
  // 40.5 -> 40.8 -> 40.5); phd's C-MPJPE on the second set still rises (107.5 -> 111.0, at
  // constant rates 108.3 -> 113.2). 0.3 and 0.1 are within 0.2 mm; 0.1 is the sequence
  // stage's and SHAPify's.
  double lr_final = 0.1;
  // The paper's constants are lambda_data 1, lambda_prior 100, (lambda_p, lambda_phi,
  // lambda_theta) = (0.1, 0.1, 1.0), with a data term whose normalisation it does not
  // give. Ours is in box-side units (above). Measured on the tuning set (issue 17;
  // ./phd_data benchmark --split val --subjects 8 --frames 30 --seed 2, never the reported
  // benchmark; tools/scripts/sweep_fit.sh, docs/RESULTS.md), MPJPE / PA-MPJPE / C-MPJPE
  // in mm of phd at 100 iterations, fitting seed 1 (seeds 1-3 of these defaults with a round
  // every 20: 80.9 / 80.3 / 79.2 MPJPE, a 1.7 mm spread):
  //   then (lambda_p 0.1 inside and out)             80.9 / 63.6 / 162.9 (300 its: 77.8 / 62.2 / 164.3)
  //   the released code's L_p (lambda_p 1)           86.4 / 66.8 / 174.0 (300 its: 85.3 / 66.3 / 185.1)
  //   lambda_data 1                                  85.7 / 66.1 / 168.6
  //   lambda_theta 1 (the paper's)                   84.3 / 64.8 / 165.8
  //   L_a off (phd-no-angle; the released default)   80.5 / 63.8 / 168.3 (300 its: 80.7 / 65.9 / 186.4)
  //   rates x3 / x0.3                                82.4 / 65.2 / 162.5, 81.6 / 63.7 / 169.1
  // Adam is invariant to the loss's scale, so lambda_data 1 and lambda_p 1 are the same
  // balance for L_p (phd-no-angle gives the same figures for both): the prior 10x stronger
  // against the keypoints. It loses here, at 100 iterations and at 300. Re-checked with
  // the third run's weights (round 4; defaults 68.0 / 54.0 / 149.4, mean of seeds 1-3,
  // spread 1.7 mm): lambda_p 1 +3.9 mm, lambda_theta 1 +2.8, lambda_p 0.3 / 0.05 and rates
  // x0.3 within the spread; 4 hypotheses +0.0; a round every 10 -2.0 at 2x the network.
  // Session 21 (the eighth run's weights, the mean of 3 hypotheses; seeds 1 / 2 averaged,
  // spread 1.7 / 1.1 / 5.2), phd and phd-no-angle at 100 -> 200 -> 300 iterations:
  //   lambda_p 0.1   59.7 / 46.7 / 135.7 -> 59.0 / 46.2 -> 58.3 / 45.7 / 130.4;  62.0 / 49.1 -> 62.0 / 49.4 -> 61.7 / 49.5
  //   lambda_p 0.2   59.7 / 46.5 / 135.5 -> 59.0 / 46.3 -> 58.1 / 45.7 / 129.8;  61.0 / 48.1 -> 60.7 / 48.3 -> 60.1 / 48.0
  //   lambda_p 0.3   59.8 / 46.6 / 135.6 -> 59.1 / 46.4 -> 58.4 / 45.8 / 129.6;  60.8 / 47.9 -> 60.5 / 48.0 -> 59.7 / 47.5
  //   lambda_p 0.5   60.2 / 46.9 / 135.7 ->             58.9 / 46.1 / 129.6;  60.8 / 47.7 ->             59.7 / 47.3
  // A second tuning set (--frames 60 --seed 3, fitting seed 1), 100 -> 300 iterations:
  //   lambda_p 0.1   phd 50.4 / 39.4 -> 50.2 / 39.6;  phd-no-angle 51.8 / 41.2 -> 52.6 / 42.4
  //   lambda_p 0.2   phd 51.2 / 39.5 -> 50.6 / 39.5;  phd-no-angle 51.8 / 40.5 -> 51.9 / 41.1
  //   lambda_p 0.3   phd 52.0 / 39.7 -> 51.3 / 39.6;  phd-no-angle 52.4 / 40.4 -> 52.0 / 40.7
  //   lambda_p 0.5   phd 53.1 / 40.2 -> 52.4 / 40.1;  phd-no-angle 53.2 / 40.6 -> 52.5 / 40.6
  //   lambda_p 1     phd 53.9 / 40.7 -> 53.3 / 40.6;  phd-no-angle 54.0 / 40.9 -> 53.3 / 40.8
  // 0.3 is the weakest point term under which phd-no-angle's errors do not rise from 100 to
  // 300 iterations over the two sets (PA-MPJPE 44.1 -> 44.1 averaged; 45.1 -> 46.0 at 0.1).
  // It costs phd 0.9 mm MPJPE at 100 iterations averaged over the sets (inside the seed
  // spread of 1.7; PA-MPJPE the same): the prior pulls the global orientation too (turning
  // the targets onto the fit before L_p, tried, gave the drift back). The released code's
  // weighting (1) is still 3x this. What is left on cmu-val (session 22, seeds 1-4): phd
  // falls from 100 to 300 in all three errors, phd-no-angle's PA-MPJPE rises 0.45 mm. Tried
  // against it on the two sets, each within the spread of 0.3 (sweep_fit_round10.configs):
  // a pseudo-Huber floor under the data term (0.005-0.02 of the box side), lr_phi 3e-4 and
  // 1e-4, lr_theta 1e-3. The rates' decay (lr_final, above; session 23) halved it: +0.2 mm
  // over seeds 1-4, both methods lower than before at every iteration count.
  double lambda_data = 10, lambda_prior = 100;
  double lambda_p = 0.3, lambda_phi = 0.1, lambda_theta = 0.1;
  bool prior = true;       // point distillation (false: the data term only)
  bool angle_term = true;  // L_a (false: L_p only)
  bool keypoint_schedule = true;
  // Distillation rounds and guidance: the paper refreshes every 10 iterations with
  // guidance 1.5 (two network passes per sampler step). On an earlier tuning set
  // (./phd_data benchmark --seed 2, 4 subjects x 6 frames, weights at step 12,000; the old
  // 2-step re-noising) MPJPE / MVE / C-MPJPE in mm and network calls per frame were:
  //   every 10, g 1.5: 84.9 / 105.6 / 195.6, 50 calls    every 10, g 1: 84.1 / 105.1 / 199.8, 25
  //   every 20, g 1.5: 85.1 / 105.1 / 181.7, 30 calls    every 20, g 1: 84.3 / 104.4 / 183.0, 15
  //   every 50, g 1.5: 87.2 / 107.9 / 176.2, 14 calls    every 25, g 1: 84.9 / 104.6 / 179.0, 13
  //                                                      every 50, g 1: 86.5 / 107.1 / 172.1, 9
  // so guidance buys nothing. With the 3-step re-noising (issue 17; the tuning set above,
  // seed 1, MPJPE / PA-MPJPE / C-MPJPE, calls per frame = 5 for the start + 3 per round):
  //   every 10: 78.8 / 62.1 / 163.8, 35 calls   every 20: 80.9 / 63.6 / 162.9, 20
  //   every 25: 81.5 / 63.9 / 163.5, 17 calls
  // every 10 gains 2 mm (1.2x the seed spread) for 1.75x the network; every 25 is within
  // the spread of every 20 and keeps phd_fit at about 21 frames/s (estimated from the
  // calls: the last quiet make bench gave 24 frames/s at 15; 20 calls would give about
  // 19), so it is the default.
  int refresh_every = 25;
  // Re-solve p by weighted least squares of the projection equations (the current
  // rotations held) at the first resolve_rounds refreshes (-1: every one, the default until
  // session 18): p's Adam rate (1e-3 per step) moves the depth at most 0.1 m in 100
  // iterations, less than a start's depth is off when its pose is poor (a regressor's, the
  // previous frame's: the pose's errors shorten its projection). But re-solving to the end
  // lets the depth follow the rotations as they over-fit the keypoints: a limb turned out
  // of the image plane shortens the body's projection, and the re-solve brings the body
  // nearer to make up for it. On the tuning set (8 subjects x 30 frames; docs/RESULTS.md,
  // session 18), phd-no-angle's mid-hip depth error (signed mean, fitting seeds 1 / 2) went
  // -26 / -38 mm at 100 iterations, -52 / -54 at 200, -69 / -73 at 300 with a re-solve at
  // every refresh. MPJPE / PA-MPJPE / C-MPJPE in mm, seed 1, at 100 -> 300 iterations
  // (phd-regressor-init: C-MPJPE only):
  //   re-solves   phd                              phd-no-angle                     regressor-init
  //   every       60.6/47.4/137.4 -> 60.4/47.5/138.1  62.9/49.7/142.3 -> 63.0/50.7/155.1  128.3 -> 126.7
  //   first 3     (= every)       -> 59.8/47.0/132.0  (= every)       -> 62.2/50.1/136.0  128.3 -> 118.8
  //   first 2     60.7/47.4/138.4 -> 59.8/47.0/133.9  62.8/49.6/142.2 -> 62.4/50.2/139.0  142.8 -> 124.7
  //   first 1     60.7/47.4/136.6 -> 59.8/47.0/132.9  62.8/49.6/140.0 -> 62.3/50.2/137.0  185.6
  //   never       60.7/47.4/137.8 -> 59.9/46.9/132.5  62.6/49.5/139.7 -> 62.5/50.2/136.8  327.3 -> 239.0
  // (structured-init and previous-init starts go the same way: never 210.3 and 147.4 at 100,
  // every 125.1 and 133.4). Tried and not kept: every re-solve kept only where it lowers the
  // data term at once (C at 100: 136.1 / 139.1 / 154.9, the start's depth not mended); p's
  // rate 3e-4 (phd-no-angle C 158.7 at 300). The first 3 it is: at the paper's 100
  // iterations (refreshes at 25, 50, 75) the fit is every-refresh's bit for bit; seed 2,
  // 100 -> 200 -> 300: phd 62.6 / 61.9 / 60.5 MPJPE, 140.7 / 139.5 / 134.7 C-MPJPE;
  // phd-no-angle 64.4 / 64.3 / 63.3, 145.4 / 143.3 / 135.4.
  bool resolve_pelvis = true;
  int resolve_rounds = 3;
  // The robust data term and pelvis solve (docs/method.md §7): sigma = robust_sigma x the
  // person box's side (pixels) in the saturating L1 rho(e) = sigma e / (sigma + e) of each
  // keypoint's L1 residual e (losses.h keypoint_robust), and in the re-weighting of the
  // pelvis least squares (solve_pelvis). 0: the plain L1 term and solve. On the validation
  // benchmark (./phd_eval --bench bench/cmu-val --subjects 4 --frames 20 --methods phd; its
  // keypoints carry 3 % outliers) MPJPE / PA-MPJPE / C-MPJPE in mm: off 92.3 / 72.7 / 464.9,
  // 0.1: 91.7 / 75.1 / 352.1, 0.05: 91.9 / 75.6 / 327.8; with one
  // keypoint 500 px off (tests/phd/test_fit.cpp) the pelvis moves up to 0.11 m at 0.1 and
  // 0.024 m at 0.05 (1.9 m off): 0.05 it is.
  double robust_sigma = 0.05;
  double renoise_level = 0.75;
  // T of the sampler's grid (docs/method.md §4): a start from noise runs T steps, a round
  // re-noised at renoise_level the share of them its level leaves (3 of 5, 1 of 1). With
  // x0-predicting weights, one step is the network's clean estimate x0_hat = x_s - s v
  // itself: from noise the condition's mean pose, from a re-noised fit the nearest plausible
  // pose; more steps go on to a sharper sample, farther from the truth on average. On the
  // tuning set (8 subjects x 30 frames, seeds 1-3, 100 iterations; MPJPE / PA-MPJPE /
  // C-MPJPE mm, network passes per frame; docs/RESULTS.md, round 5):
  //   T 5 (the authors'):                  68.0 / 54.0 / 149.4, 17    one sample alone 74.2
  //   start 1 step, rounds 3 (T 5):        65.8 / 51.9 / 144.7, 13
  //   start 1 step, rounds 2 (T 3):        64.8 / 51.2 / 144.0,  9
  //   T 1 (start 1 step, rounds 1 step):   63.0 / 49.6 / 143.5,  5    one sample alone 66.2
  // every seed better by 4.8-5.2 mm (the seed spread 1.7-1.9); 200 iterations 62.4. At T 1
  // the other settings stay (round 6: guidance 1.5 +0.5, lambda_p 0.3 / 1 +0.8 / +2.1,
  // lambda_theta 0.3 +0.1, lambda_data 20 / 5 +0.7 / +0.3); 4 hypotheses +0.7 (one-step
  // starts from four noises lie close together), and 4 of T 5 +4.3.
  int sampler_steps = 1;
  double guidance = 1.0;
  InitSource init = InitSource::PriorSample;
  // Several hypotheses per frame (InitSource::PriorSample only; ignored for the others):
  // K prior samples per frame, batched through the network as K rows of the batch. By
  // default their fits are averaged (hypothesis_mean, below); otherwise each is
  // fitted for the first hypothesis_warmup iterations; then per frame the row with the
  // lowest fitting objective (data term over all keypoints + L_p + L_a, as optimised) is
  // kept and goes on alone, its optimiser state and targets with it. Hypothesis 0 draws
  // the single-start fit's streams, so K = 1 is the single-start fit bit for bit (with a
  // warm-up too: the state carries over exactly). On the tuning set (above; seed 1, a round
  // every 20), MPJPE / PA-MPJPE / C-MPJPE in mm and network calls per frame:
  //   K 1: 80.9 / 63.6 / 162.9, 20      K 2, no warm-up: 80.1 / 63.2 / 167.1, 25
  //   K 4, no warm-up: 78.6 / 61.9 / 164.8, 35     K 4, warm-up 20: 79.5 / 62.6 / 167.6, 44
  //   K 4, the mean of the samples: 78.7 / 62.2 / 160.4, 35     K 8, the mean: 78.6 / 62.4 / 158.5, 55
  // K 4 gains 1.5-2.3 mm (the seed spread is 1.7 mm) for 1.75x the network, which would
  // put phd_fit well under 20 frames/s; the default stayed 1. With one-step starts (T 1)
  // the K starts lie close together (best of 4 +0.7 mm); what differs is where the rounds'
  // re-noising takes each fit, so the authors' combination, each fitted to the end and the
  // fits averaged (hypothesis_mean), is what gains (session 19, the tuning set, 8 x 30,
  // seeds 1 / 2, 100 iterations; MPJPE / PA-MPJPE / C-MPJPE in mm, s per frame):
  //   K 1:          60.6 / 47.4 / 137.4, 62.6 / 49.3 / 140.7   0.027   phd-no-angle 62.9, 64.4
  //   K 2, mean:    59.6 / 46.7 / 135.7, 61.1 / 47.9 / 137.5   0.053                61.8, 63.4
  //   K 3, mean:    59.0 / 46.1 / 134.2, 60.3 / 47.2 / 137.2   0.080                61.3, 62.7
  //   K 4, mean:    58.6 / 45.7 / 134.4, 59.5 / 46.7 / 136.7   0.100                61.0, 61.9
  // and at 300 iterations K 3 58.0 / 45.6 / 129.1, 58.5 / 45.8 / 131.7, K 4 57.8 / 45.3 /
  // 130.1, 58.2 / 45.3 / 130.9. K 3 takes 2 of K 4's 2.6 mm at 3x the single fit. Under the sequence
  // stage it gains nothing (SequenceOptions::per_frame_hypotheses, 1 there).
  int hypotheses = 3;
  int hypothesis_warmup = 0;
  // Instead of keeping the best: start from the mean of the K sampled clouds (each
  // pelvis-relative), read by the point fitter (the warm-up is then unused).
  bool hypothesis_average = false;
  // The authors' combination (K > 1): each of the K fitted for all the iterations, then per
  // frame the rotations averaged (per joint, the chordal mean: the sum of the K matrices
  // projected onto SO(3)) and the pelvis positions averaged; the result's terms are
  // measured against hypothesis 0's targets (the warm-up is then unused; hypothesis_average,
  // when set, comes first). false: the lowest objective after the warm-up kept (above).
  bool hypothesis_mean = true;
  int batch = 32;  // frames fitted together (one network call per sampler step)
  // InitSource::Previous: the frames are cut into up to `batch` contiguous chains of at
  // least min_chain frames (fewer, longer chains for a short video), fitted side by side:
  // a chain's first frame starts from a prior sample, each later one from the frame before
  // it. batch 1 (or fewer than 2 * min_chain frames) is one chain, frame after frame.
  int min_chain = 8;
  uint64_t seed = 1;
};

struct FrameInput {
  float coco[51];              // COCO-17 pixels and confidence
  float feet[kFeet * 3] = {};  // the foot points (confidence 0: the layout has none, e.g. COCO-17)
  float head_top[3] = {};      // the top of the head (confidence 0: the layout has none)
  smpl::Camera K;
  bool has_init = false;  // for InitSource::Given
  double init_pose[72];   // phi (camera axes) then theta
  // Frames of the video are missing just before this one (its number jumps further than the
  // video's step, phd::frame_number_gaps): the sequence stage starts a new segment here
  // instead of smoothing across the gap as if the frames were neighbours.
  bool gap_before = false;
};

struct FrameFit {
  bool ok = false;       // false: skipped (no usable keypoints); the rest is unset
  double pose[72];       // phi (camera axes), theta
  double transl[3];      // the body layer's translation (pelvis = J0(beta) + transl)
  double pelvis[3];      // the pelvis in camera coordinates
  double init_pose[72];  // where the optimisation started
  // Final terms: the mean confidence-weighted keypoint error (pixels) over all keypoints,
  // the data term as optimised, and the last L_p and L_a (0 without the prior).
  double reprojection_px = 0, data = 0, point_loss = 0, angle_loss = 0;
  // The same mean without the keypoint of the largest error when at least 8 are seen: one
  // wrong detection (a bystander's nose, a point at the image edge), which the robust data
  // term lets go, moves reprojection_px by tens of pixels on a body that fits the rest.
  // phd/fit/judge.h flags high_reprojection by this one.
  double reprojection_trimmed_px = 0;
  int hypothesis = 0;  // the hypothesis kept (FitOptions::hypotheses)
};

// Hypothesis h of a fit with seed `seed` draws the streams of a single-start fit with seed
// hypothesis_seed(seed, h) (h = 0: seed itself).
uint64_t hypothesis_seed(uint64_t seed, int h);

// True when a keypoint (x, y, confidence) has finite coordinates and a positive confidence.
bool usable_keypoint(const float* p);
// True when the frame has at least 2 usable keypoints; fitters skip (return !ok) the
// others. Shared by every fitter.
bool has_usable_keypoints(const FrameInput& f);

// Frame f's rows of a batch's constants: K4 [4] = (fx, fy, cx, cy), obs [K * 2] the
// keypoint pixels and conf [K] their confidences (0, pixels 0, for an unusable keypoint),
// K = 17 (COCO-17) or, with all, kFitKeypoints (then the foot points and the top of the
// head). Shared by the prior-guided fitter, the sequence stage and the SMPLify-style
// baseline (COCO-17 only).
void keypoint_rows(const FrameInput& f, float* K4, float* obs, float* conf, bool all = false);

// Fills a fitted frame's parameters and reprojection error from the optimiser's state of
// frame i: the root delta [3] about R_ref, theta [69], the pelvis p [3] (J0: the shape's
// rest pelvis), and the final pixels uv [K * 2] against obs [K * 2] with conf [K] (K
// keypoints: 17, or kFitKeypoints). Shared by the prior-guided fitter and the
// SMPLify-style baseline.
void finish_frame(FrameFit& r, const float* delta, const smpl::Mat3& R_ref, const float* theta, const float* p, const double* J0,
                  const float* uv, const float* obs, const float* conf, const std::vector<double>& init,
                  int keypoints = smpl::kCocoKeypoints);

// A fit made in a camera whose coordinates are R X of another's X (e.g. the video's camera
// turned upright, phd/data/upright.h), expressed in that other camera: the root rotation, the
// start's root rotation and the pelvis turned by R^T, the translation re-derived from the
// pelvis (J0: the shape's rest pelvis). The joint rotations and the errors do not change.
void rotate_fit(FrameFit& f, const smpl::Mat3& R, const double* J0);
// A pose's root rotation (axis-angle, pose[0..3), camera axes) turned by R: R R_root.
void rotate_root(double* pose, const smpl::Mat3& R);

struct FitTiming {
  double total = 0, network = 0, point_fitter = 0;  // seconds
  // The optimisation's own parts (seconds): the body model's forward (shape, pose, skin,
  // placement), the losses' forward (projection, data term, L_p, L_a), the backward pass
  // through both, and the Adam steps.
  double body_model = 0, losses = 0, backward = 0, optimiser = 0;
  int network_calls = 0;     // batched calls
  int64_t network_rows = 0;  // samples through the network: each call's rows (frames x hypotheses), summed
  int frames = 0;
};

class Fitter {
 public:
  // prior may be null when opt.prior is false and the init is not a prior sample.
  Fitter(const smpl::BodyModel& model, const PointPrior* prior, std::vector<double> beta, FitOptions opt = {});
  const FitOptions& options() const { return opt_; }
  const HeadTopRows& head_top() const { return head_; }  // the top of the head of the fitter's shape (losses.h fit_rows)

  // Fits the frames: in batches of opt.batch when each frame starts on its own (prior
  // sample or given init), in side-by-side chains when each starts from the previous one
  // (FitOptions::min_chain).
  // Frames without a usable keypoint (fewer than 2 with confidence) come back !ok.
  // Deterministic for any thread count (each frame's draws from its own stream).
  // progress(done, total) after each batch (or frame, when fitted one after another).
  std::vector<FrameFit> fit(const std::vector<FrameInput>& frames, FitTiming* timing = nullptr,
                            const std::function<void(int, int)>& progress = nullptr) const;

 private:
  const smpl::BodyModel* m_;
  const PointPrior* prior_;
  std::vector<double> beta_;
  FitOptions opt_;
  smpl::BodyLayer<float> layer_;
  PointFitter point_fitter_;  // reads poses off point clouds (prior samples, distillation targets)
  HeadTopRows head_;          // the top of the head of this shape (losses.h fit_rows)
  class FitState;             // one batch's optimisation (fit.cpp)

  // Fits the frames idx of `frames` with the inits given in init[] (72 each, in idx order).
  void fit_batch(const std::vector<FrameInput>& frames, const std::vector<int>& idx, std::vector<FrameFit>& out,
                 const std::vector<std::vector<double>>& init, FitTiming& timing) const;
  // The same from opt.hypotheses prior samples per frame, the best kept after the warm-up.
  void fit_hypotheses(const std::vector<FrameInput>& frames, const std::vector<int>& idx, std::vector<FrameFit>& out,
                      FitTiming& timing) const;
  // InitSource::Previous: the usable frames `good` as chains (FitOptions::min_chain).
  void fit_chains(const std::vector<FrameInput>& frames, const std::vector<int>& good, std::vector<FrameFit>& out, FitTiming& timing,
                  const std::function<void(int, int)>& progress) const;
  // The start without a prior: upright, facing the camera, the rest pose.
  std::vector<double> rest_start() const;
  // Iterations [from, to) of a batch's optimisation.
  void run(FitState& s, int from, int to) const;
  // Prior samples for frames idx (their streams of `round`; -1: the initial sample;
  // hyp[i]: row i's hypothesis, none: all 0) from noise, or with start [n * 283 * 3] from
  // the pelvis-relative points re-noised.
  std::vector<float> sample(const std::vector<FrameInput>& frames, const std::vector<int>& idx, const std::vector<int>& hyp, int round,
                            const float* start, FitTiming& timing) const;
  // Initial poses from prior samples (point fitter on a sample from noise).
  std::vector<std::vector<double>> prior_init(const std::vector<FrameInput>& frames, const std::vector<int>& idx,
                                              const std::vector<int>& hyp, FitTiming& timing) const;
};

}  // namespace phd
