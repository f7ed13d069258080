// phd/fit/losses.cpp — the fitting losses' camera and body terms (losses.h).
#include "phd/fit/losses.h"

#include <Eigen/Cholesky>
#include <cmath>
#include <stdexcept>

namespace phd {

using nn::Shape;
using nn::Tensor;

smpl::Mat3 facing_camera() {
  smpl::Mat3 R = smpl::Mat3::Identity();
  R(1, 1) = -1;
  R(2, 2) = -1;
  return R;
}

template <typename T>
Tensor<T> place_in_camera(nn::Tape<T>& tp, const Tensor<T>& X, int pelvis, const Tensor<T>& delta, const Tensor<T>& R_ref,
                          const Tensor<T>& p) {
  const int N = X.dim(0);
  const Tensor<T> rel = nn::sub(tp, X, nn::slice(tp, X, 1, pelvis, pelvis + 1));
  const Tensor<T> R = nn::matmul(tp, nn::rodrigues(tp, delta), R_ref);
  return nn::add(tp, nn::matmul(tp, rel, R, false, true), nn::reshape(tp, p, Shape{N, 1, 3}));
}

namespace {

constexpr double kMinDepth = 1e-3;

template <typename T>
void project_backward(const nn::Node<T>& n) {
  const Tensor<T>& X = n.in[0];
  if (!X.grad) return;
  const Tensor<T>& K = n.in[1];
  const int N = X.dim(0), P = X.dim(1);
  for (int i = 0; i < N; ++i)
    for (int k = 0; k < P; ++k) {
      const T* x = X.data + (int64_t(i) * P + k) * 3;
      T* g = X.grad + (int64_t(i) * P + k) * 3;
      const T* go = n.out.grad + (int64_t(i) * P + k) * 2;
      const T fx = K.data[i * 4], fy = K.data[i * 4 + 1];
      const bool clamped = x[2] < T(kMinDepth);
      const T z = clamped ? T(kMinDepth) : x[2];
      g[0] += go[0] * fx / z;
      g[1] += go[1] * fy / z;
      if (!clamped) g[2] += -(go[0] * fx * x[0] + go[1] * fy * x[1]) / (z * z);
    }
}

template <typename T>
void height_weight_backward(const nn::Node<T>& n) {
  const Tensor<T>& beta = n.in[0];
  if (!beta.grad) return;
  const Tensor<T>& J = n.in[1];  // [2, B]
  const int B = beta.dim(1);
  for (int b = 0; b < B; ++b) beta.grad[b] += n.out.grad[0] * J.data[b] + n.out.grad[1] * J.data[B + b];
}

}  // namespace

template <typename T>
Tensor<T> project_points(nn::Tape<T>& tp, const Tensor<T>& X, const Tensor<T>& K4) {
  if (X.ndim() != 3 || X.dim(2) != 3 || K4.ndim() != 2 || K4.dim(0) != X.dim(0) || K4.dim(1) != 4)
    throw std::invalid_argument("project_points: X [N, P, 3] and K4 [N, 4], got " + X.shape.str() + " and " + K4.shape.str());
  const int N = X.dim(0), P = X.dim(1);
  Tensor<T> out = tp.empty(Shape{N, P, 2});
  for (int i = 0; i < N; ++i)
    for (int k = 0; k < P; ++k) {
      const T* x = X.data + (int64_t(i) * P + k) * 3;
      T* o = out.data + (int64_t(i) * P + k) * 2;
      const T z = x[2] < T(kMinDepth) ? T(kMinDepth) : x[2];
      o[0] = K4.data[i * 4] * x[0] / z + K4.data[i * 4 + 2];
      o[1] = K4.data[i * 4 + 1] * x[1] / z + K4.data[i * 4 + 3];
    }
  return nn::custom(tp, {X, nn::detach(K4)}, out, &project_backward<T>, nullptr, 6.0 * N * P);
}

namespace {

// Rows `from45[0..K)` of each frame's joints45 [N, 45, 3] -> [N, K, 3].
template <typename T>
Tensor<T> joint_rows(nn::Tape<T>& tp, const Tensor<T>& J45, const int* from45, int K) {
  const int N = J45.dim(0);
  std::vector<int> idx(size_t(N) * size_t(K));
  for (int i = 0; i < N; ++i)
    for (int k = 0; k < K; ++k) idx[size_t(i * K + k)] = i * smpl::kJoints45 + from45[k];
  const Tensor<T> rows = nn::gather_rows(tp, nn::reshape(tp, J45, Shape{N * smpl::kJoints45, 3}), idx.data(), N * K);
  return nn::reshape(tp, rows, Shape{N, K, 3});
}

// COCO-17, then the feet: the keypoint vertices after the face's five (smpl::kExtraNames[5..10]).
struct FitFrom45 {
  int idx[kHeadTopRow];
  FitFrom45() {
    for (int k = 0; k < smpl::kCocoKeypoints; ++k) idx[k] = smpl::kCocoFrom45[k];
    for (int k = 0; k < kFeet; ++k) idx[smpl::kCocoKeypoints + k] = smpl::kJoints + kFirstFootExtra + k;
  }
};
const FitFrom45 kFitFrom45;

}  // namespace

template <typename T>
Tensor<T> coco_rows(nn::Tape<T>& tp, const Tensor<T>& J45) {
  return joint_rows(tp, J45, smpl::kCocoFrom45, smpl::kCocoKeypoints);
}

const int kHeadFrom45[kHeadPoints] = {15, smpl::kJoints + 0, smpl::kJoints + 1, smpl::kJoints + 2, smpl::kJoints + 3, smpl::kJoints + 4};

HeadTopRows head_top_rows(const smpl::BodyModel& model, const double* beta, int nbeta) {
  const std::vector<double> V = model.shaped_vertices(beta, nbeta), J = model.shaped_joints(beta, nbeta);
  // Rows 0-2 the points' coordinates, row 3 ones: A w = (crown, 1), least norm w = A^T (A A^T)^-1 b.
  Eigen::Matrix<double, 4, kHeadPoints> A;
  for (int i = 0; i < kHeadPoints; ++i) {
    const int j = kHeadFrom45[i];
    const double* x = j < smpl::kJoints ? &J[size_t(j) * 3] : &V[size_t(model.extra_vertex_ids[size_t(j - smpl::kJoints)]) * 3];
    A.col(i) << x[0], x[1], x[2], 1.0;
  }
  const double* crown = &V[size_t(model.height_vertex_ids[0]) * 3];
  const Eigen::Vector4d b(crown[0], crown[1], crown[2], 1.0);
  const Eigen::Matrix<double, kHeadPoints, 1> w = A.transpose() * (A * A.transpose()).ldlt().solve(b);
  HeadTopRows r;
  for (int i = 0; i < kHeadPoints; ++i) r.w[i] = float(w[i]);
  return r;
}

template <typename T>
Tensor<T> fit_rows(nn::Tape<T>& tp, const Tensor<T>& J45, const HeadTopRows& head) {
  const int N = J45.dim(0);
  const Tensor<T> rows = joint_rows(tp, J45, kFitFrom45.idx, kHeadTopRow);
  // [N, 6, 3]^T [6, 1] -> [N, 3, 1]: the crown of each frame.
  T w[kHeadPoints];
  for (int i = 0; i < kHeadPoints; ++i) w[i] = T(head.w[i]);
  const Tensor<T> crown = nn::matmul(tp, joint_rows(tp, J45, kHeadFrom45, kHeadPoints), tp.constant(Shape{kHeadPoints, 1}, w), true);
  return nn::concat(tp, {rows, nn::reshape(tp, crown, Shape{N, 1, 3})}, 1);
}

template <typename T>
Tensor<T> keypoint_l1(nn::Tape<T>& tp, const Tensor<T>& uv, const Tensor<T>& obs, const Tensor<T>& w) {
  const int N = uv.dim(0);
  return nn::sum(tp, nn::reshape(tp, nn::mul(tp, nn::abs(tp, nn::sub(tp, uv, obs)), w), Shape{N, int(uv.numel() / N)}), 1);
}

template <typename T>
Tensor<T> keypoint_robust(nn::Tape<T>& tp, const Tensor<T>& uv, const Tensor<T>& obs, const Tensor<T>& w, const Tensor<T>& inv_sigma) {
  const Tensor<T> e = nn::sum(tp, nn::abs(tp, nn::sub(tp, uv, obs)), 2);  // [N, K]
  const Tensor<T> rho = nn::div(tp, e, nn::scale(tp, nn::mul(tp, e, inv_sigma), 1.0, 1.0));
  return nn::sum(tp, nn::mul(tp, rho, w), 1);
}

double robust_sigma_px(const float* coco, const smpl::Camera& K, double share) {
  float box[4];
  return share * (person_box(coco, box) ? std::max(double(box[2]), 1.0) : double(std::max(K.width, K.height)));
}

template <typename T>
Tensor<T> height_weight(nn::Tape<T>& tp, const smpl::BodyModel& model, const smpl::VolumePolynomial& vol, const Tensor<T>& beta) {
  const int B = beta.dim(1);
  if (beta.ndim() != 2 || beta.dim(0) != 1 || B != vol.nbeta())
    throw std::invalid_argument("height_weight: beta [1, B] with the polynomial's B");
  std::vector<double> b(beta.data, beta.data + B), gh(size_t(B), 0.0), gw(size_t(B), 0.0);
  const double H = smpl::body_height(model, b.data(), B, gh.data());
  const double W = vol.weight(b.data(), gw.data());
  Tensor<T> J = tp.empty(Shape{2, B});
  for (int k = 0; k < B; ++k) {
    J.data[k] = T(gh[size_t(k)]);
    J.data[B + k] = T(gw[size_t(k)]);
  }
  Tensor<T> out = tp.empty(Shape{1, 2});
  out.data[0] = T(H);
  out.data[1] = T(W);
  return nn::custom(tp, {beta, J}, out, &height_weight_backward<T>, nullptr, 0);
}

namespace {

// One weighted solve of the projection equations: keypoint k's rows weighted by w[k] (0:
// unused; the rows are sqrt(w)-weighted, so the normal equations carry w).
bool solve_weighted(const double* rel, const float* coco, const smpl::Camera& K, const double* w, double p[3]) {
  // u = fx (X + px) / (Z + pz) + cx  ->  fx px - (u - cx) pz = (u - cx) Z - fx X  (and v).
  Eigen::Matrix3d A = Eigen::Matrix3d::Zero();
  Eigen::Vector3d b = Eigen::Vector3d::Zero();
  int used = 0;
  for (int k = 0; k < smpl::kCocoKeypoints; ++k) {
    if (!(w[k] > 0)) continue;
    const double* X = rel + smpl::kCocoFrom45[k] * 3;
    const double du = coco[k * 3] - K.cx, dv = coco[k * 3 + 1] - K.cy;
    const Eigen::Vector3d ru(K.fx, 0, -du), rv(0, K.fy, -dv);
    A += w[k] * (ru * ru.transpose() + rv * rv.transpose());
    b += w[k] * (ru * (du * X[2] - K.fx * X[0]) + rv * (dv * X[2] - K.fy * X[1]));
    ++used;
  }
  if (used < 2) return false;
  const Eigen::Vector3d s = A.ldlt().solve(b);
  if (!s.allFinite()) return false;
  for (int c = 0; c < 3; ++c) p[c] = s[c];
  return true;
}

// The IRLS rounds' scales, in units of sigma_px (solve_pelvis).
constexpr double kIrlsScales[] = {8, 4, 2, 1, 1, 1};

}  // namespace

bool solve_pelvis(const double* rel, const float* coco, const smpl::Camera& K, double p[3], double sigma_px) {
  double c[smpl::kCocoKeypoints], w[smpl::kCocoKeypoints], s[3];
  for (int k = 0; k < smpl::kCocoKeypoints; ++k) c[k] = w[k] = coco[k * 3 + 2] > 0 ? double(coco[k * 3 + 2]) : 0.0;
  if (!solve_weighted(rel, coco, K, w, s)) return false;
  if (sigma_px > 0) {
    for (const double scale : kIrlsScales) {
      const double s2 = std::pow(scale * sigma_px, 2);
      for (int k = 0; k < smpl::kCocoKeypoints; ++k) {
        if (!(c[k] > 0)) continue;
        const double* X = rel + smpl::kCocoFrom45[k] * 3;
        const double z = X[2] + s[2];
        // A keypoint behind the camera at this solution counts as far off.
        const double r2 = z > kMinDepth ? std::pow(K.fx * (X[0] + s[0]) / z + K.cx - coco[k * 3], 2) +
                                              std::pow(K.fy * (X[1] + s[1]) / z + K.cy - coco[k * 3 + 1], 2)
                                        : 1e6 * s2;
        w[k] = c[k] * s2 / (s2 + r2);
      }
      double next[3];
      if (!solve_weighted(rel, coco, K, w, next)) break;
      std::copy(next, next + 3, s);
    }
  }
  std::copy(s, s + 3, p);
  return true;
}

#define PHD_LOSSES(T)                                                                                                            \
  template Tensor<T> place_in_camera(nn::Tape<T>&, const Tensor<T>&, int, const Tensor<T>&, const Tensor<T>&, const Tensor<T>&); \
  template Tensor<T> project_points(nn::Tape<T>&, const Tensor<T>&, const Tensor<T>&);                                           \
  template Tensor<T> coco_rows(nn::Tape<T>&, const Tensor<T>&);                                                                  \
  template Tensor<T> fit_rows(nn::Tape<T>&, const Tensor<T>&, const HeadTopRows&);                                               \
  template Tensor<T> keypoint_l1(nn::Tape<T>&, const Tensor<T>&, const Tensor<T>&, const Tensor<T>&);                            \
  template Tensor<T> keypoint_robust(nn::Tape<T>&, const Tensor<T>&, const Tensor<T>&, const Tensor<T>&, const Tensor<T>&);      \
  template Tensor<T> height_weight(nn::Tape<T>&, const smpl::BodyModel&, const smpl::VolumePolynomial&, const Tensor<T>&);
PHD_LOSSES(float)
PHD_LOSSES(double)
#undef PHD_LOSSES

}  // namespace phd
