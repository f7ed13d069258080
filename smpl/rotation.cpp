#include "smpl/rotation.h"

#include <cmath>
#include <stdexcept>

#include <Eigen/Geometry>
#include <Eigen/SVD>

namespace smpl {

static Mat3 skew(const Vec3& w) {
  Mat3 K;
  K << 0, -w.z(), w.y(), w.z(), 0, -w.x(), -w.y(), w.x(), 0;
  return K;
}

Mat3 axis_angle_to_matrix(const Vec3& w) {
  const double s = w.squaredNorm();
  double A, B;  // sin(t)/t, (1 - cos t)/t^2
  if (s < 1e-8) {
    A = 1 - s / 6;
    B = 0.5 - s / 24;
  } else {
    const double t = std::sqrt(s);
    A = std::sin(t) / t;
    B = (1 - std::cos(t)) / s;
  }
  const Mat3 K = skew(w);
  return Mat3::Identity() + A * K + B * K * K;
}

Vec3 matrix_to_axis_angle(const Mat3& R) {
  const double c = std::max(-1.0, std::min(1.0, 0.5 * (R.trace() - 1)));
  const Vec3 v(R(2, 1) - R(1, 2), R(0, 2) - R(2, 0), R(1, 0) - R(0, 1));  // 2 sin(t) axis
  const double s = 0.5 * v.norm();
  const double t = std::atan2(s, c);
  if (s > 1e-6) return v * (t / (2 * s));
  if (c > 0) return 0.5 * v;  // t ~ 0: v ~ 2 t axis
  // t ~ pi: R ~ 2 a a^T - I; take the largest diagonal for the axis.
  int k = 0;
  for (int i = 1; i < 3; ++i)
    if (R(i, i) > R(k, k)) k = i;
  Vec3 a;
  a(k) = std::sqrt(std::max(0.0, 0.5 * (R(k, k) + 1)));
  for (int i = 0; i < 3; ++i)
    if (i != k) a(i) = 0.5 * (R(i, k) + R(k, i)) / (2 * a(k));
  a.normalize();
  // Keep the sign consistent with the (small) antisymmetric part.
  if (a.dot(v) < 0) a = -a;
  return a * t;
}

Mat3 project_to_so3(const Mat3& M) {
  Eigen::JacobiSVD<Mat3> svd(M, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Mat3 U = svd.matrixU();
  const Mat3 V = svd.matrixV();
  if ((U * V.transpose()).determinant() < 0) U.col(2) *= -1;
  return U * V.transpose();
}

Mat3 rot6d_to_matrix(const double r6[6]) {
  Vec3 a1(r6[0], r6[1], r6[2]), a2(r6[3], r6[4], r6[5]);
  const Vec3 b1 = a1.normalized();
  const Vec3 b2 = (a2 - b1.dot(a2) * b1).normalized();
  Mat3 R;
  R.col(0) = b1;
  R.col(1) = b2;
  R.col(2) = b1.cross(b2);
  return R;
}

void matrix_to_rot6d(const Mat3& R, double r6[6]) {
  for (int i = 0; i < 3; ++i) {
    r6[i] = R(i, 0);
    r6[3 + i] = R(i, 1);
  }
}

Mat3 axis_rotation(char axis, double a) {
  const double c = std::cos(a), s = std::sin(a);
  Mat3 R;
  switch (axis) {
    case 'X':
    case 'x': R << 1, 0, 0, 0, c, -s, 0, s, c; break;
    case 'Y':
    case 'y': R << c, 0, s, 0, 1, 0, -s, 0, c; break;
    case 'Z':
    case 'z': R << c, -s, 0, s, c, 0, 0, 0, 1; break;
    default: throw std::invalid_argument(std::string("axis_rotation: unknown axis '") + axis + "'");
  }
  return R;
}

Mat3 euler_to_matrix(const double angles[3], const char order[3]) {
  return axis_rotation(order[0], angles[0]) * axis_rotation(order[1], angles[1]) * axis_rotation(order[2], angles[2]);
}

Mat3 minimal_rotation(const Vec3& from, const Vec3& to) {
  const Vec3 a = from.normalized(), b = to.normalized();
  const Vec3 axis = a.cross(b);
  const double s = axis.norm(), c = a.dot(b);
  if (s >= 1e-12) return axis_angle_to_matrix(axis / s * std::atan2(s, c));
  if (c > 0) return Mat3::Identity();
  // Opposite: half a turn about the coordinate axis least aligned with a, made perpendicular.
  Vec3 e = Vec3::Zero();
  e(std::abs(a.x()) < std::abs(a.y()) ? (std::abs(a.x()) < std::abs(a.z()) ? 0 : 2) : (std::abs(a.y()) < std::abs(a.z()) ? 1 : 2)) = 1;
  return axis_angle_to_matrix(a.cross(e).normalized() * M_PI);
}

double rotation_angle_between(const Mat3& A, const Mat3& B) { return matrix_to_axis_angle(A.transpose() * B).norm(); }

}  // namespace smpl
