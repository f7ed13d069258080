// phd/fit/point_fitter.cpp — the closed-form point fitter (point_fitter.h): its steps as a Solve.
#include "phd/fit/point_fitter.h"

#include <Eigen/Cholesky>
#include <Eigen/SVD>
#include <cmath>
#include <stdexcept>

#include "nn/parallel.h"
#include "smpl/rotation.h"

namespace phd {

using smpl::kJoints;
using smpl::Mat3;
using smpl::Vec3;
using MatX = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic>;
using VecX = Eigen::Matrix<double, Eigen::Dynamic, 1>;
using Mat3X = Eigen::Matrix<double, 3, Eigen::Dynamic>;

namespace {

// argmax_R tr(R M) over rotations: M = U S V^T -> R = V diag(1, 1, det) U^T.
Mat3 best_rotation(const Mat3& M) {
  Eigen::JacobiSVD<Mat3> svd(M, Eigen::ComputeFullU | Eigen::ComputeFullV);
  const Mat3 U = svd.matrixU(), V = svd.matrixV();
  Mat3 D = Mat3::Identity();
  if ((V * U.transpose()).determinant() < 0) D(2, 2) = -1;
  return V * D * U.transpose();
}

// The pull toward `prior` added to the cross-covariance M: a share of M's scale, so it
// only decides the directions the data leave open.
Mat3 with_prior(const Mat3& M, const Mat3& prior, double pull) {
  const double scale = M.norm();
  return M + (pull * scale + 1e-12) * prior.transpose();
}

constexpr int kJ0 = smpl::kSurface;  // the joints' first index among the points

}  // namespace

PointFitter::PointFitter(const smpl::BodyModel& model, int shape_dims) : m_(&model) {
  nb_ = shape_dims <= 0 ? model.B : shape_dims;
  if (nb_ > model.B)
    throw std::invalid_argument("PointFitter: " + std::to_string(nb_) + " shape dims, the model has " + std::to_string(model.B));
  if (int(model.surface_vertex_ids.size()) != smpl::kSurface || int(model.extra_vertex_ids.size()) != smpl::kExtra)
    throw std::invalid_argument("PointFitter: the body model has no surface / keypoint vertex ids");
  for (int j = 0; j < kJoints; ++j) merged_[j] = j;
  merged_[10] = 7;  // toes follow the feet
  merged_[11] = 8;
  children_.assign(kJoints, {});
  for (int j = 1; j < kJoints; ++j) children_[size_t(model.parents[j])].push_back(j);
  has_posedirs_ = !model.posedirs.empty();
  part_verts_.assign(kJoints, {});
  auto add_vertex = [&](int point, int v) {
    VertexPoint p;
    p.point = point;
    p.vertex = v;
    int best = 0;
    for (int j = 0; j < kJoints; ++j) {
      const double w = model.weights[size_t(v) * kJoints + size_t(j)];
      if (w > model.weights[size_t(v) * kJoints + size_t(best)]) best = j;
      if (w > 1e-8) p.w.push_back({j, w});
    }
    p.part = merged_[best];
    for (int c = 0; c < 3; ++c) p.rest[c] = model.v_template[size_t(v) * 3 + size_t(c)];
    p.dirs.resize(size_t(3 * nb_));
    for (int c = 0; c < 3; ++c)
      for (int b = 0; b < nb_; ++b)
        p.dirs[size_t(c * nb_ + b)] = model.shapedirs[(size_t(v) * 3 + size_t(c)) * size_t(model.B) + size_t(b)];
    part_verts_[size_t(p.part)].push_back(int(verts_.size()));
    verts_.push_back(std::move(p));
  };
  for (int i = 0; i < smpl::kSurface; ++i) add_vertex(i, model.surface_vertex_ids[size_t(i)]);
  for (int i = 0; i < smpl::kExtra; ++i) add_vertex(smpl::kSurface + kJoints + i, model.extra_vertex_ids[size_t(i)]);
}

PointFit PointFitter::fit(const float* targets, const float* weights, const PointFitOptions& opt) const {
  double t[smpl::kPoints * 3];
  for (int i = 0; i < smpl::kPoints * 3; ++i) t[i] = targets[i];
  return fit_impl(t, weights, opt);
}

PointFit PointFitter::fit(const double* targets, const float* weights, const PointFitOptions& opt) const {
  return fit_impl(targets, weights, opt);
}

std::vector<PointFit> PointFitter::fit_batch(int n, const float* targets, const float* weights,
                                             const std::vector<PointFitOptions>& opts) const {
  if (opts.size() != 1 && int(opts.size()) != n)
    throw std::invalid_argument("PointFitter::fit_batch: give one option set or one per cloud");
  std::vector<PointFit> out(static_cast<size_t>(n));
  nn::parallel_for(
      n, [&](int64_t i) { out[size_t(i)] = fit(targets + i * smpl::kPoints * 3, weights, opts.size() == 1 ? opts[0] : opts[size_t(i)]); },
      2);
  return out;
}

// One fit's state (fit_impl): the targets, the current rotations, shape and translation,
// and the rest-pose geometry of the current shape. The steps of point_fitter.h as methods.
class PointFitter::Solve {
 public:
  Solve(const PointFitter& pf, const double* Y, const float* wts, const PointFitOptions& opt);
  // Rest-pose geometry of the current shape (and the pose blend of the current rotations).
  void shape_rest(bool pose_blend);
  // Step 2: centred Kabsch per part, parents first.
  void fit_rotations();
  // Step 3: beta and t (or t alone) by weighted least squares with the rotations fixed.
  void fit_shape_translation();
  // Step 4: the tree pass, each part about its joint as placed by its fitted parent.
  void tree_pass();
  // Step 5: the parameters, and the weighted RMS of the model's points against the targets.
  PointFit result() const;

 private:
  const PointFitter& pf_;
  const smpl::BodyModel& m;
  const double* Y_;
  const float* wts_;
  const PointFitOptions& opt_;
  const int nb;
  VecX beta, beta_ref;
  Mat3 R[kJoints];
  Vec3 trans = Vec3::Zero();
  std::vector<Vec3> vrest;  // the vertex points' rest positions
  Vec3 jrest[kJoints];
  Mat3X JS[kJoints];  // the joints' shape directions

  double weight(int point) const {
    const double w = wts_ ? double(wts_[point]) : 1.0;
    return point >= kJ0 && point < kJ0 + kJoints ? w * opt_.joint_weight : w;
  }
  Vec3 target(int point) const { return Vec3(Y_[point * 3], Y_[point * 3 + 1], Y_[point * 3 + 2]); }
  // The normal equations of step 3 (H z = g, z = (beta, t) or t alone).
  void normal_equations(MatX& H, VecX& g) const;
};

PointFitter::Solve::Solve(const PointFitter& pf, const double* Y, const float* wts, const PointFitOptions& opt)
    : pf_(pf), m(*pf.m_), Y_(Y), wts_(wts), opt_(opt), nb(pf.nb_), beta(VecX::Zero(nb)), beta_ref(VecX::Zero(nb)), vrest(pf.verts_.size()) {
  for (int b = 0; b < nb && b < int(opt.beta_ref.size()); ++b) beta_ref[b] = opt.beta_ref[size_t(b)];
  beta = beta_ref;
  for (Mat3& r : R) r = Mat3::Identity();
}

void PointFitter::Solve::shape_rest(bool pose_blend) {
  for (int j = 0; j < kJoints; ++j) {
    JS[j].resize(3, nb);
    for (int c = 0; c < 3; ++c) {
      double s = m.J_template[size_t(j * 3 + c)];
      for (int b = 0; b < nb; ++b) {
        const double d = m.J_shapedirs[(size_t(j) * 3 + size_t(c)) * size_t(m.B) + size_t(b)];
        JS[j](c, b) = d;
        s += d * beta[b];
      }
      jrest[j][c] = s;
    }
  }
  double feat[smpl::kPoseBlend];
  const bool blend = pose_blend && pf_.has_posedirs_;
  if (blend)
    for (int j = 1; j < kJoints; ++j) {
      const Mat3 rel = R[m.parents[j]].transpose() * R[j];
      for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) feat[(j - 1) * 9 + r * 3 + c] = rel(r, c) - (r == c ? 1.0 : 0.0);
    }
  for (size_t i = 0; i < pf_.verts_.size(); ++i) {
    const VertexPoint& p = pf_.verts_[i];
    for (int c = 0; c < 3; ++c) {
      double s = p.rest[c];
      for (int b = 0; b < nb; ++b) s += p.dirs[size_t(c * nb + b)] * beta[b];
      if (blend) {
        const double* pd = &m.posedirs[(size_t(p.vertex) * 3 + size_t(c)) * smpl::kPoseBlend];
        for (int f = 0; f < smpl::kPoseBlend; ++f) s += pd[f] * feat[f];
      }
      vrest[i][c] = s;
    }
  }
}

void PointFitter::Solve::fit_rotations() {
  for (int k = 0; k < kJoints; ++k) {
    if (pf_.merged_[k] != k) {
      R[k] = R[pf_.merged_[k]];
      continue;
    }
    double wsum = 0;
    Vec3 sc = Vec3::Zero(), yc = Vec3::Zero();
    auto each = [&](auto&& f) {
      for (int vi : pf_.part_verts_[size_t(k)]) f(vrest[size_t(vi)], pf_.verts_[size_t(vi)].point);
      f(jrest[k], kJ0 + k);
      for (int c : pf_.children_[size_t(k)]) f(jrest[c], kJ0 + c);
    };
    each([&](const Vec3& s, int pt) {
      const double w = weight(pt);
      wsum += w;
      sc += w * s;
      yc += w * target(pt);
    });
    const Mat3 prior = k == 0 ? R[0] : R[m.parents[k]];
    if (wsum <= 0) {
      R[k] = prior;
      continue;
    }
    sc /= wsum;
    yc /= wsum;
    Mat3 M = Mat3::Zero();
    each([&](const Vec3& s, int pt) { M += weight(pt) * (s - sc) * (target(pt) - yc).transpose(); });
    R[k] = best_rotation(with_prior(M, prior, opt_.parent_pull));
  }
}

void PointFitter::Solve::normal_equations(MatX& H, VecX& g) const {
  // Q_j = Qa_j beta + Qb_j.
  Mat3X Qa[kJoints];
  Vec3 Qb[kJoints];
  const Vec3 jt0(m.J_template[0], m.J_template[1], m.J_template[2]);
  Qa[0] = JS[0];
  Qb[0] = jt0;
  Vec3 jt[kJoints];
  for (int j = 0; j < kJoints; ++j)
    jt[j] = Vec3(m.J_template[size_t(j * 3)], m.J_template[size_t(j * 3 + 1)], m.J_template[size_t(j * 3 + 2)]);
  for (int j = 1; j < kJoints; ++j) {
    const int p = m.parents[j];
    Qa[j] = Qa[p] + R[p] * (JS[j] - JS[p]);
    Qb[j] = Qb[p] + R[p] * (jt[j] - jt[p]);
  }
  // Normal equations of sum_pt w |A beta + t - r|^2 in z = (beta, t): with Z = [A  I],
  // Z^T Z = [A^T A  A^T; A  I] and Z^T r = (A^T r, r), accumulated block by block.
  Mat3X A(3, nb), RS(3, nb);
  auto accumulate = [&](const Mat3X& Ai, const Vec3& bi, int pt) {
    const double w = weight(pt);
    if (w <= 0) return;
    const Vec3 r = target(pt) - bi;  // = A beta + t
    if (opt_.fit_shape) {
      H.topLeftCorner(nb, nb).noalias() += w * Ai.transpose() * Ai;
      H.topRightCorner(nb, 3).noalias() += w * Ai.transpose();
      H.bottomLeftCorner(3, nb).noalias() += w * Ai;
      H.bottomRightCorner(3, 3) += w * Mat3::Identity();
      g.head(nb).noalias() += w * Ai.transpose() * r;
      g.tail<3>() += w * r;
    } else {
      H.block<3, 3>(0, 0) += w * Mat3::Identity();
      g.head<3>() += w * (r - Ai * beta);
    }
  };
  for (int j = 0; j < kJoints; ++j) accumulate(Qa[j], Qb[j], kJ0 + j);
  // Per joint, the parts of a vertex's A and b that do not depend on the vertex:
  // A_v = sum_j w_j (R_j (S_v - JS_j) + Qa_j) = (sum_j w_j R_j) S_v - sum_j w_j (R_j JS_j - Qa_j),
  // b_v = (sum_j w_j R_j) t0_v - sum_j w_j (R_j jt_j - Qb_j).
  Mat3X CA[kJoints];
  Vec3 cb[kJoints];
  for (int j = 0; j < kJoints; ++j) {
    CA[j].noalias() = R[j] * JS[j];
    CA[j] -= Qa[j];
    cb[j] = R[j] * jt[j] - Qb[j];
  }
  for (size_t i = 0; i < pf_.verts_.size(); ++i) {
    const VertexPoint& p = pf_.verts_[i];
    // The pose-blend offset enters b: rest = template + dirs beta + blend.
    Vec3 blend = vrest[i];
    for (int c = 0; c < 3; ++c) {
      blend[c] -= p.rest[c];
      for (int k = 0; k < nb; ++k) blend[c] -= p.dirs[size_t(c * nb + k)] * beta[k];
    }
    const Vec3 t0 = Vec3(p.rest[0], p.rest[1], p.rest[2]) + blend;
    const Eigen::Map<const Eigen::Matrix<double, 3, Eigen::Dynamic, Eigen::RowMajor>> S(p.dirs.data(), 3, nb);
    Mat3 Rw = Mat3::Zero();
    A.setZero();
    Vec3 b = Vec3::Zero();
    for (const auto& jw : p.w) {
      Rw += jw.second * R[jw.first];
      A -= jw.second * CA[jw.first];
      b -= jw.second * cb[jw.first];
    }
    RS.noalias() = Rw * S;
    A += RS;
    b += Rw * t0;
    accumulate(A, b, p.point);
  }
}

void PointFitter::Solve::fit_shape_translation() {
  const int n = opt_.fit_shape ? nb + 3 : 3;
  MatX H = MatX::Zero(n, n);
  VecX g = VecX::Zero(n);
  normal_equations(H, g);
  if (opt_.fit_shape) {
    for (int k = 0; k < nb; ++k) {
      H(k, k) += opt_.shape_ridge;
      g[k] += opt_.shape_ridge * beta_ref[k];
    }
    const VecX z = H.ldlt().solve(g);
    beta = z.head(nb);
    trans = z.tail<3>();
  } else if (H(0, 0) > 0) {
    trans = g.head<3>() / H(0, 0);
  }
}

void PointFitter::Solve::tree_pass() {
  // Posed joints Q_j (without the translation), each placed by its already re-fitted parent.
  Vec3 Q[kJoints];
  Q[0] = jrest[0];
  for (int k = 0; k < kJoints; ++k) {
    if (k > 0) Q[k] = Q[m.parents[k]] + R[m.parents[k]] * (jrest[k] - jrest[m.parents[k]]);
    if (pf_.merged_[k] != k) {
      R[k] = R[pf_.merged_[k]];
      continue;
    }
    const Vec3 anchor = Q[k] + trans;
    Mat3 M = Mat3::Zero();
    double wsum = 0;
    auto add = [&](const Vec3& s, int pt) {
      const double w = weight(pt);
      if (w <= 0) return;
      wsum += w;
      M += w * s * (target(pt) - anchor).transpose();
    };
    for (int vi : pf_.part_verts_[size_t(k)]) add(vrest[size_t(vi)] - jrest[k], pf_.verts_[size_t(vi)].point);
    for (int c : pf_.children_[size_t(k)]) add(jrest[c] - jrest[k], kJ0 + c);
    if (k == 0) {
      // The root has no parent to place it: keep step 2's centred rotation unless the
      // anchored fit has data (it always does when the pelvis region is observed).
      if (wsum > 0) R[0] = best_rotation(with_prior(M, R[0], opt_.parent_pull));
      continue;
    }
    R[k] = wsum > 0 ? best_rotation(with_prior(M, R[m.parents[k]], opt_.parent_pull)) : R[m.parents[k]];
  }
}

PointFit PointFitter::Solve::result() const {
  PointFit out;
  const Vec3 root = smpl::matrix_to_axis_angle(R[0]);
  for (int c = 0; c < 3; ++c) out.pose[c] = root[c];
  for (int j = 1; j < kJoints; ++j) {
    const Vec3 a = smpl::matrix_to_axis_angle(R[m.parents[j]].transpose() * R[j]);
    for (int c = 0; c < 3; ++c) out.pose[j * 3 + c] = a[c];
  }
  for (int c = 0; c < 3; ++c) out.transl[c] = trans[c];
  out.beta.assign(beta.data(), beta.data() + nb);

  const std::vector<double> P = pf_.points(out.pose, out.transl, out.beta);
  double se = 0, ws = 0;
  for (int pt = 0; pt < smpl::kPoints; ++pt) {
    const double w = weight(pt);
    if (w <= 0) continue;
    for (int c = 0; c < 3; ++c) se += w * (P[size_t(pt * 3 + c)] - Y_[pt * 3 + c]) * (P[size_t(pt * 3 + c)] - Y_[pt * 3 + c]);
    ws += w;
  }
  out.rms = ws > 0 ? std::sqrt(se / ws) : 0;
  return out;
}

PointFit PointFitter::fit_impl(const double* Y, const float* wts, const PointFitOptions& opt) const {
  Solve s(*this, Y, wts, opt);
  for (int it = 0; it < opt.iterations; ++it) {
    s.shape_rest(it > 0);
    s.fit_rotations();
    s.shape_rest(true);
    s.fit_shape_translation();
  }
  s.shape_rest(true);
  if (opt.iterations <= 0) {
    s.fit_rotations();
    s.fit_shape_translation();
  }
  s.tree_pass();
  return s.result();
}

std::vector<double> PointFitter::points(const double pose[smpl::kPoseDims], const double transl[3], const std::vector<double>& beta) const {
  const smpl::BodyModel& m = *m_;
  const int nb = std::min<int>(int(beta.size()), m.B);
  Vec3 jrest[kJoints];
  for (int j = 0; j < kJoints; ++j)
    for (int c = 0; c < 3; ++c) {
      double s = m.J_template[size_t(j * 3 + c)];
      for (int b = 0; b < nb; ++b) s += m.J_shapedirs[(size_t(j) * 3 + size_t(c)) * size_t(m.B) + size_t(b)] * beta[size_t(b)];
      jrest[j][c] = s;
    }
  Mat3 R[kJoints];
  Vec3 Q[kJoints];
  for (int j = 0; j < kJoints; ++j) {
    const Mat3 local = smpl::axis_angle_to_matrix(Vec3(pose[j * 3], pose[j * 3 + 1], pose[j * 3 + 2]));
    if (j == 0) {
      R[0] = local;
      Q[0] = jrest[0];
    } else {
      const int p = m.parents[j];
      R[j] = R[p] * local;
      Q[j] = Q[p] + R[p] * (jrest[j] - jrest[p]);
    }
  }
  double feat[smpl::kPoseBlend];
  if (has_posedirs_)
    for (int j = 1; j < kJoints; ++j) {
      const Mat3 rel = smpl::axis_angle_to_matrix(Vec3(pose[j * 3], pose[j * 3 + 1], pose[j * 3 + 2]));
      for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) feat[(j - 1) * 9 + r * 3 + c] = rel(r, c) - (r == c ? 1.0 : 0.0);
    }
  const Vec3 t(transl[0], transl[1], transl[2]);
  std::vector<double> out(size_t(smpl::kPoints) * 3);
  for (const VertexPoint& p : verts_) {
    Vec3 v;
    for (int c = 0; c < 3; ++c) {
      double s = m.v_template[size_t(p.vertex) * 3 + size_t(c)];
      for (int b = 0; b < nb; ++b) s += m.shapedirs[(size_t(p.vertex) * 3 + size_t(c)) * size_t(m.B) + size_t(b)] * beta[size_t(b)];
      if (has_posedirs_) {
        const double* pd = &m.posedirs[(size_t(p.vertex) * 3 + size_t(c)) * smpl::kPoseBlend];
        for (int f = 0; f < smpl::kPoseBlend; ++f) s += pd[f] * feat[f];
      }
      v[c] = s;
    }
    Vec3 x = Vec3::Zero();
    for (const auto& jw : p.w) x += jw.second * (R[jw.first] * (v - jrest[jw.first]) + Q[jw.first]);
    x += t;
    for (int c = 0; c < 3; ++c) out[size_t(p.point * 3 + c)] = x[c];
  }
  for (int j = 0; j < kJoints; ++j)
    for (int c = 0; c < 3; ++c) out[size_t((smpl::kSurface + j) * 3 + c)] = Q[j][c] + t[c];
  return out;
}

}  // namespace phd
