// phd/fit/point_fitter.h — body parameters from the prior's 283 points in closed form
// (docs/method.md §8, after NLF / smplfitter): no gradient descent.
//
//   1. Each mesh vertex belongs to the part of its largest skinning weight (toes merged
//      into the feet). A part's points: its vertices, its own joint and its children's.
//   2. Each part's global rotation: weighted Kabsch between the rest-pose part (current
//      shape) and the target part, reflections excluded. A small pull toward the parent's
//      rotation decides what the points leave open (the twist of a two-point bone, a part
//      with no points: it then follows its parent).
//   3. With the rotations fixed, every point is affine in beta and the translation:
//      x = A beta + b + t. One weighted linear least-squares solve with a ridge toward a
//      reference beta (or beta held, then only t).
//   4. Steps 2-3 alternate `iterations` times; then one pass down the kinematic tree
//      re-fits each part's rotation about its joint, placed by its already-fitted parent.
//   5. Out: relative rotations R_parent^T R as axis-angle, the root's global rotation,
//      the layer's translation and beta.
//
// Any subset of the 283 points works (weights 0 for the absent ones); the 24 joints
// alone make it an inverse kinematics solver. Points are in any frame (e.g. camera
// coordinates); the result's pose[0] is the root rotation in that frame.
#pragma once

#include <cstdint>
#include <vector>

#include "smpl/body_model.h"

namespace phd {

struct PointFitOptions {
  int iterations = 3;            // rotation / shape alternations before the tree pass
  bool fit_shape = true;         // false: beta = beta_ref, only rotations and translation
  std::vector<double> beta_ref;  // ridge target (and the held beta); empty = zeros
  double shape_ridge = 1e-4;     // lambda of ||beta - beta_ref||^2 (point weights sum ~ 500)
  double joint_weight = 10;      // joints against surface points (weight 1)
  double parent_pull = 1e-3;     // step 2's pull toward the parent, relative to the data
};

struct PointFit {
  double pose[72];           // pose[0..2] the root rotation, then 23 relative rotations
  double transl[3];          // the body layer's translation: pelvis = J0(beta) + transl
  std::vector<double> beta;  // [shape dims]
  double rms = 0;            // weighted RMS distance of the fitted points to the targets (m)
};

class PointFitter {
 public:
  // shape_dims: how many leading shape components are fitted (<= model.B; 0 = all).
  explicit PointFitter(const smpl::BodyModel& model, int shape_dims = 0);
  const smpl::BodyModel& model() const { return *m_; }
  int shape_dims() const { return nb_; }

  // targets [283 * 3] (surface points, then the 45 joints: the BodyLayer::points order),
  // weights [283] per point (nullptr: all 1; 0: absent).
  PointFit fit(const float* targets, const float* weights, const PointFitOptions& opt = {}) const;
  PointFit fit(const double* targets, const float* weights, const PointFitOptions& opt = {}) const;
  // Many clouds [n * 283 * 3] in parallel (weights [283] shared, or nullptr); out[i] is
  // cloud i's fit, the same whatever the thread count. opts: one, or one per cloud.
  std::vector<PointFit> fit_batch(int n, const float* targets, const float* weights, const std::vector<PointFitOptions>& opts) const;

  // The 283 points of a parameter set, by the same LBS as the body layer (double).
  std::vector<double> points(const double pose[smpl::kPoseDims], const double transl[3], const std::vector<double>& beta) const;

 private:
  struct VertexPoint {
    int point;                              // index among the 283
    int part;                               // dominant joint after merging
    double rest[3];                         // v_template row
    std::vector<double> dirs;               // [3 * nb] shapedirs rows
    std::vector<std::pair<int, double>> w;  // non-zero skinning weights
    int vertex;                             // mesh vertex id
  };
  const smpl::BodyModel* m_;
  int nb_;
  std::vector<VertexPoint> verts_;            // the 259 vertex points
  std::vector<std::vector<int>> part_verts_;  // per joint: indices into verts_
  std::vector<std::vector<int>> children_;    // per joint
  int merged_[smpl::kJoints];                 // joint whose rotation each joint takes (itself, or its parent)
  bool has_posedirs_ = false;

  class Solve;  // one fit's state and steps (point_fitter.cpp)
  PointFit fit_impl(const double* targets, const float* weights, const PointFitOptions& opt) const;
};

}  // namespace phd
