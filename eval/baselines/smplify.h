// eval/baselines/smplify.h — the SMPLify-style baseline (Bogo et al. 2016, "Keep it SMPL"), fitted
// by the same machinery as phd/fit/fit.h: frames batched on one tape, the shape beta fixed,
// the root rotation a delta about a reference (phi = exp(delta) R_ref, R_ref the
// initial root), the pelvis p in camera coordinates, Adam (the project has no L-BFGS;
// SMPLify used dogleg).
//
// Weights: SMPLify's (smplify_public fit_3d.py; least squares, so each weight there
// multiplies a residual and enters the energy squared), at the last of its four
// prior-annealing stages, which is what SPIN's PyTorch SMPLify (Kolotouros et al. 2019,
// smplify/losses.py) uses throughout: pose 4.78 -> 4.78^2 on E_gmm; bending
// 0.317 * 4.78 * 10 exp(.) = 15.2 exp(.) -> 15.2^2 exp(.)^2; beta 0.5 * 1e1 = 5 -> 5^2;
// camera stage depth 1e2 -> 1e4 on the squared depth change (the torso residuals there
// plain squares, no robustifier):
//
//   camera stage (root delta and p; theta fixed), `camera_iterations` Adam steps:
//     E_cam = sum_{k in shoulders, hips} c_k s^2 (du_k^2 + dv_k^2) + w_depth (kappa (p_z - p_z0))^2
//   body stage (root delta and theta; p fixed, as SMPLify and SPIN fix the camera), `body_iterations` steps:
//     E_body = sum_k c_k (rho(s du_k) + rho(s dv_k))       all 17 COCO keypoints
//            + w_pose  E_gmm(theta)                         max-mixture NLL (eval/baselines/gmm.h)
//            + w_bend  sum_{elbows, knees} exp(2 sign_j theta_j)    (SPIN: exp(.)^2)
//            [+ w_beta |beta|^2: a constant here, beta is fixed, so the term is dropped]
//   rho(r) = sigma^2 r^2 / (sigma^2 + r^2), Geman-McClure, sigma = 100 px.
// du, dv are pixel residuals and c_k the detector confidence: the paper's w_i (eq. 2).
// Both implementations multiply the residual by it, so their energies carry c_k^2; we
// follow the paper. Like both, rho is applied to u and v separately. The camera stage
// weights its plain squares by c_k too (SMPLify: unweighted) so missing points drop out.
//
// Scaling. SMPLify's pixel weights are relative to its own image scale: SPIN fits 224-px
// person crops with a 5000-px focal length. So that the weights keep their balance on our
// full-resolution frames: residuals are multiplied by s = crop_px / box side (the person
// box of phd::person_box, 1.2x the keypoint extent, which is SPIN's crop convention),
// i.e. measured in pixels of a 224-px crop, and sigma = 100 is in those pixels; the depth
// difference is multiplied by kappa = ref_focal s / f (metres at our focal f and box ->
// SPIN's equivalent depth of the same image), so w_depth = 100^2 keeps its strength.
//
// Initialisation: theta = the mean of the GMM's heaviest component (or zero), the root
// facing the camera: facing_camera() times the rotation that makes that pose's torso
// upright (hips -> shoulders along +Y, its front along +Z; the identity for the rest
// pose, but the pose dataset's poses pitch the pelvis forward ~0.4 rad and undo it in the
// hips and spine, so its mixture means need it). p by solve_pelvis on the torso keypoints
// (all keypoints if fewer than 2 torso ones) with that pose; p_z0 of the depth term is
// this estimate. For the front/back ambiguity every frame is also fitted from the
// half-turned start (about the camera's vertical axis, with its own p and p_z0) and the
// result with the lower final data term is kept, as SMPLify's try_both_orient does
// (fit_3d.py keeps the lower 2D error; it tries the flip only when the 2D shoulders are
// closer than 25 px, relying on dogleg to turn the body otherwise: Adam's small steps
// cannot turn it half round, so we always try both). Both starts are rows of one batch.
// SMPLify starts theta at the weight-averaged mixture mean; we take the heaviest
// component's mean (a real pose rather than an average of poses).
// Schedule (SPIN): 100 + 100 Adam steps at lr 1e-2 for every parameter.
// Deterministic for any thread count (the tape ops and the mixture op are).
#pragma once

#include <functional>
#include <vector>

#include "eval/baselines/gmm.h"
#include "phd/fit/fit.h"
#include "smpl/body_layer.h"
#include "smpl/body_model.h"
#include "smpl/rotation.h"

namespace phd {

enum class SmplifyInit { GmmMean, Zero, Given };

struct SmplifyOptions {
  double sigma = 100;              // Geman-McClure scale (pixels of the reference crop)
  double w_pose = 4.78 * 4.78;     // GMM pose prior
  double w_bend = 15.2 * 15.2;     // elbow / knee bending prior
  double w_beta = 5.0 * 5.0;       // beta prior: unused while beta is fixed (a constant)
  double w_depth = 100.0 * 100.0;  // camera stage: pelvis depth near its initial estimate
  double crop_px = 224;            // residuals in pixels of a crop_px person crop (0: image pixels, kappa 1)
  double ref_focal = 5000;         // the focal length (px) of that crop's camera, for kappa
  int camera_iterations = 100, body_iterations = 100;
  double lr_camera = 1e-2, lr_body = 1e-2;  // Adam, every parameter of the stage
  bool body_stage_pelvis = false;           // true: p also optimised in the body stage (SMPLify keeps it)
  bool try_both_orientations = true;        // SMPLify's second start, turned a half turn (not for Given)
  SmplifyInit init = SmplifyInit::GmmMean;  // Given: FrameInput::init_pose (has_init)
  int batch = 32;                           // frames fitted together on one tape
};

class SmplifyFitter {
 public:
  // gmm: a finalized mixture over the 69 theta values; it must outlive the fitter.
  SmplifyFitter(const smpl::BodyModel& model, const Gmm& gmm, std::vector<double> beta, SmplifyOptions opt = {});
  const SmplifyOptions& options() const { return opt_; }

  // Frames without a usable keypoint (fewer than 2 with confidence) come back !ok.
  // FrameFit::data is the final robust data term (reference-crop pixels^2), point_loss
  // the final w_pose E_gmm and angle_loss the final w_bend term (this frame's shares).
  // progress(done, total) after each batch.
  std::vector<FrameFit> fit(const std::vector<FrameInput>& frames, FitTiming* timing = nullptr,
                            const std::function<void(int, int)>& progress = nullptr) const;

  // The bending prior's entries: theta index (joint j -> (j - 1) * 3 + axis) and the sign
  // of the unnatural direction (exp(sign * theta) grows when the joint over-extends).
  static const int kBendIndex[4];
  static const float kBendSign[4];

 private:
  const smpl::BodyModel* m_;
  const Gmm* gmm_;
  std::vector<double> beta_;
  SmplifyOptions opt_;
  smpl::BodyLayer<float> layer_;

  // The rotation that makes the body of theta (root 0) upright and facing +Z: the pose
  // dataset's poses carry a forward-pitched pelvis that the hips and spine undo.
  smpl::Mat3 upright(const double theta69[smpl::kThetaDims]) const;
  class BatchState;  // one batch's rows, stages and finish (smplify.cpp)
  void fit_batch(const std::vector<FrameInput>& frames, const std::vector<int>& idx, std::vector<FrameFit>& out) const;
};

}  // namespace phd
