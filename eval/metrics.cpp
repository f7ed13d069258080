// eval/metrics.cpp — pose errors (metrics.h): per-frame joint errors, Procrustes, acceleration errors.
#include "eval/metrics.h"

#include <Eigen/Dense>
#include <cmath>

namespace eval {

double mpjpe(const float* a, const float* b, int n) {
  double s = 0;
  for (int j = 0; j < n; ++j) {
    double d = 0;
    for (int c = 0; c < 3; ++c) {
      const double e = (a[3 * j + c] - a[c]) - (b[3 * j + c] - b[c]);
      d += e * e;
    }
    s += std::sqrt(d);
  }
  return s / n;
}

double c_mpjpe(const float* a, const float* b, int n) {
  double s = 0;
  for (int j = 0; j < n; ++j) {
    double d = 0;
    for (int c = 0; c < 3; ++c) d += double(a[3 * j + c] - b[3 * j + c]) * (a[3 * j + c] - b[3 * j + c]);
    s += std::sqrt(d);
  }
  return s / n;
}

void mpjpe_axes(const float* a, const float* b, int n, double* plane, double* view) {
  double sp = 0, sv = 0;
  for (int j = 0; j < n; ++j) {
    double d[3];
    for (int c = 0; c < 3; ++c) d[c] = (double(a[3 * j + c]) - a[c]) - (double(b[3 * j + c]) - b[c]);
    sp += std::hypot(d[0], d[1]);
    sv += std::fabs(d[2]);
  }
  *plane = sp / n;
  *view = sv / n;
}

double pa_mpjpe(const float* a, const float* b, int n, double* per_point) {
  Eigen::MatrixXd A(3, n), B(3, n);
  for (int j = 0; j < n; ++j)
    for (int c = 0; c < 3; ++c) {
      A(c, j) = a[3 * j + c];
      B(c, j) = b[3 * j + c];
    }
  const Eigen::Vector3d ma = A.rowwise().mean(), mb = B.rowwise().mean();
  A.colwise() -= ma;
  B.colwise() -= mb;
  const Eigen::Matrix3d H = B * A.transpose();
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(H, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d D = Eigen::Matrix3d::Identity();
  if ((svd.matrixU() * svd.matrixV().transpose()).determinant() < 0) D(2, 2) = -1;
  const Eigen::Matrix3d R = svd.matrixU() * D * svd.matrixV().transpose();  // a -> b
  const double var = A.squaredNorm();
  const double s = var > 0 ? (svd.singularValues().asDiagonal() * D).trace() / var : 1.0;
  double e = 0;
  for (int j = 0; j < n; ++j) {
    const double d = (s * R * A.col(j) - B.col(j)).norm();
    if (per_point) per_point[j] = d;
    e += d;
  }
  return e / n;
}

double aligned_error(const float* a, const float* b, int n, const float* ra, const float* rb) {
  double s = 0;
  for (int j = 0; j < n; ++j) {
    double d = 0;
    for (int c = 0; c < 3; ++c) {
      const double e = (double(a[3 * j + c]) - ra[c]) - (double(b[3 * j + c]) - rb[c]);
      d += e * e;
    }
    s += std::sqrt(d);
  }
  return n > 0 ? s / n : 0;
}

double point_error(const float* a, const float* b) { return c_mpjpe(a, b, 1); }

namespace {

// The mean norm of the second difference of a (minus b's, when given) over the inner frames
// (those with both neighbours valid, when valid is given) and points; aligned: every point
// relative to point 0 of its frame.
double accel_mean(const float* a, const float* b, int frames, int n, bool aligned, const uint8_t* valid, int* counted) {
  auto at = [&](const float* x, int t, int j, int c) {
    const double v = x[(size_t(t) * n + j) * 3 + c];
    return aligned ? v - x[size_t(t) * n * 3 + c] : v;
  };
  double s = 0;
  int used = 0;
  for (int t = 1; t + 1 < frames; ++t) {
    if (valid && !(valid[t - 1] && valid[t] && valid[t + 1])) continue;
    ++used;
    for (int j = 0; j < n; ++j) {
      double d = 0;
      for (int c = 0; c < 3; ++c) {
        auto acc = [&](const float* x) { return at(x, t + 1, j, c) - 2.0 * at(x, t, j, c) + at(x, t - 1, j, c); };
        const double e = b ? acc(a) - acc(b) : acc(a);
        d += e * e;
      }
      s += std::sqrt(d);
    }
  }
  if (counted) *counted = used;
  return used > 0 && n > 0 ? s / (double(used) * n) : 0;
}

}  // namespace

double accel_error(const float* a, const float* b, int frames, int n, const uint8_t* valid, int* counted) {
  return accel_mean(a, b, frames, n, false, valid, counted);
}

double accel_error_aligned(const float* a, const float* b, int frames, int n, const uint8_t* valid, int* counted) {
  return accel_mean(a, b, frames, n, true, valid, counted);
}

double mean_accel(const float* a, int frames, int n, bool aligned, const uint8_t* valid, int* counted) {
  return accel_mean(a, nullptr, frames, n, aligned, valid, counted);
}

}  // namespace eval
