// phd/fit/losses.h — the camera and body terms of the fitting losses, as tape ops batched
// over N frames and shared by SHAPify, the prior-guided fitter and the SMPLify-style
// baseline: a body placed in camera space with its root rotation parametrised about a
// reference, the pinhole projection, the COCO rows of the 45 joints, the per-frame
// confidence-weighted L1 keypoint term, its robust form, and the height/weight measurements;
// plus two closed-form helpers (the facing-camera rotation, the pelvis by least squares,
// optionally re-weighted against outliers).
//
// Root rotation: R = rodrigues(delta) R_ref, with R_ref a constant per frame (e.g. the
// pose "facing the camera, upright", or the initial estimate). Optimising the small
// delta instead of phi itself keeps away from axis-angle's wrap at pi (a body facing a
// camera is a half turn about x from the model's rest orientation).
#pragma once

#include <vector>

#include "nn/ops.h"
#include "phd/data/keypoints_io.h"
#include "phd/data/synth.h"
#include "smpl/body_model.h"
#include "smpl/rotation.h"

namespace phd {

// The keypoints of the prior-guided fitter's and the sequence stage's data terms: COCO-17,
// then the six foot points (phd::kFeet order: big toe, small toe, heel, left then right; the
// body model's keypoint vertices smpl::kExtraNames[5..10]), then the top of the head (the
// mesh's crown, smpl::BodyModel::height_vertex_ids[0]; HeadTopRows). The prior's condition
// stays on COCO-17, as it was trained.
constexpr int kHeadTopRow = smpl::kCocoKeypoints + kFeet;
constexpr int kFitKeypoints = kHeadTopRow + 1;

// The top of the head as a fixed affine combination of head points among the 45 joints (the
// head joint, the nose, the eyes and the ears): all of them move with the head alone (skinned
// to the head joint), so the combination that gives the crown on the subject's rest mesh gives
// it in every pose, exactly for our model (no pose blend shapes, the head's vertices wholly on
// the head joint) and to within the blending of a real SMPL file's. No change to the 45 joints
// or to the prior's points.
constexpr int kHeadPoints = 6;
extern const int kHeadFrom45[kHeadPoints];  // 15 (head), 24 (nose), 25-28 (eyes, ears)
struct HeadTopRows {
  float w[kHeadPoints] = {};  // crown = sum_i w_i J45[kHeadFrom45[i]], sum_i w_i = 1
};
// The weights of the rest mesh of shape beta [nbeta] (the least-norm affine weights).
HeadTopRows head_top_rows(const smpl::BodyModel& model, const double* beta, int nbeta);

// The root rotation of a body standing upright and facing the camera (model +Y up, +Z
// front -> camera -Y, -Z): diag(1, -1, -1).
smpl::Mat3 facing_camera();

// Camera-space points: (X - X[pelvis]) R^T + p, R = rodrigues(delta) R_ref.
// X [N, P, 3] body-frame points (root rotation 0, any translation), delta [N, 3],
// R_ref [N, 3, 3] (constant), p [N, 3] the pelvis in camera coordinates.
template <typename T>
nn::Tensor<T> place_in_camera(nn::Tape<T>& tp, const nn::Tensor<T>& X, int pelvis, const nn::Tensor<T>& delta, const nn::Tensor<T>& R_ref,
                              const nn::Tensor<T>& p);

// Pixels [N, P, 2] of camera points X [N, P, 3]; K4 [N, 4] = (fx, fy, cx, cy) constant.
// Depths below 1 mm are clamped (no gradient through the clamp).
template <typename T>
nn::Tensor<T> project_points(nn::Tape<T>& tp, const nn::Tensor<T>& X, const nn::Tensor<T>& K4);

// The COCO-17 rows of joints45 [N, 45, 3] -> [N, 17, 3].
template <typename T>
nn::Tensor<T> coco_rows(nn::Tape<T>& tp, const nn::Tensor<T>& J45);
// The rows of the fitters' keypoints (phd::kFitKeypoints: COCO-17, the six foot points, the
// top of the head by head's weights) of joints45 [N, 45, 3] -> [N, 24, 3].
template <typename T>
nn::Tensor<T> fit_rows(nn::Tape<T>& tp, const nn::Tensor<T>& J45, const HeadTopRows& head);

// Per frame [N]: sum_k w[n, k] (|u - u_obs| + |v - v_obs|): uv, obs [N, K, 2], w [N, K, 1] or
// [N, K, 2] (constant: confidences times any per-frame normalisation and keypoint schedule).
template <typename T>
nn::Tensor<T> keypoint_l1(nn::Tape<T>& tp, const nn::Tensor<T>& uv, const nn::Tensor<T>& obs, const nn::Tensor<T>& w);

// The robust keypoint term (docs/method.md §7), per frame [N]: sum_k w[n, k] rho_n(e_k) with
// e_k = |du_k| + |dv_k| the keypoint's L1 residual and the saturating L1
//   rho_n(e) = e / (1 + e inv_sigma[n]) = sigma e / (sigma + e),
// which is the L1 for e << sigma (slope 1 at 0), is bounded by sigma, and whose influence
// sigma^2 / (sigma + e)^2 falls as 1 / e^2 (as Geman-McClure's): a keypoint 10 sigma off
// pulls 1/121 as hard as under the L1. uv, obs [N, K, 2]; w [N, K] and inv_sigma [N, 1]
// constant (inv_sigma = 1 / sigma in pixels).
template <typename T>
nn::Tensor<T> keypoint_robust(nn::Tape<T>& tp, const nn::Tensor<T>& uv, const nn::Tensor<T>& obs, const nn::Tensor<T>& w,
                              const nn::Tensor<T>& inv_sigma);

// The robust term's scale in pixels: share x the side of the person box (phd::person_box)
// of coco [51], or of the image's larger side when there is no box.
double robust_sigma_px(const float* coco, const smpl::Camera& K, double share);

// (H(beta), W(beta)) [1, 2]: the zero-pose mesh's height (m) and weight (kg) of beta [1, B].
// vol: the model's volume polynomial over beta's components.
template <typename T>
nn::Tensor<T> height_weight(nn::Tape<T>& tp, const smpl::BodyModel& model, const smpl::VolumePolynomial& vol, const nn::Tensor<T>& beta);

// Pelvis position from the projection equations, by weighted linear least squares:
// rel [45 * 3] the camera-rotated, pelvis-relative joints; coco [51] pixels and confidence
// (weights sqrt(confidence)). Returns false (and leaves p) if fewer than 2 keypoints.
// sigma_px > 0: iteratively re-weighted least squares against outliers (docs/method.md §7):
// after the plain solve, each round re-weights keypoint k by c_k s^2 / (s^2 + r_k^2), r_k its
// reprojection residual (pixels) at the last solution (Geman-McClure's IRLS weight), with s
// 8, 4, 2 then 1 x sigma_px for the last rounds (graduated: the first solution may sit
// where the outlier dragged it, and a wide s first pulls it back toward the majority).
bool solve_pelvis(const double* rel45, const float* coco, const smpl::Camera& K, double p[3], double sigma_px = 0);

}  // namespace phd
