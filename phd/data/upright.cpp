// phd/data/upright.cpp — see upright.h.
#include "phd/data/upright.h"

#include <cmath>

namespace phd {

namespace {

int wrap(int k) { return ((k % 4) + 4) % 4; }

// The COCO-17 torso's direction in the image, hips' midpoint to shoulders' (shoulders 5, 6;
// hips 11, 12); false when one of them is not seen at min_conf or the two midpoints meet.
bool torso_direction(const float* kp, double min_conf, double* dx, double* dy) {
  for (int j : {5, 6, 11, 12})
    if (!(kp[j * 3 + 2] >= min_conf) || !std::isfinite(kp[j * 3]) || !std::isfinite(kp[j * 3 + 1])) return false;
  *dx = 0.5 * (kp[5 * 3] + kp[6 * 3]) - 0.5 * (kp[11 * 3] + kp[12 * 3]);
  *dy = 0.5 * (kp[5 * 3 + 1] + kp[6 * 3 + 1]) - 0.5 * (kp[11 * 3 + 1] + kp[12 * 3 + 1]);
  return std::hypot(*dx, *dy) > 0;
}

}  // namespace

smpl::Camera turn_camera(const smpl::Camera& K, int k) {
  smpl::Camera c = K;
  for (int t = 0; t < wrap(k); ++t) {
    const smpl::Camera p = c;
    c.width = p.height;
    c.height = p.width;
    c.fx = p.fy;
    c.fy = p.fx;
    c.cx = (p.height - 1) - p.cy;
    c.cy = p.cx;
  }
  return c;
}

void turn_points(float* pts, int n, const smpl::Camera& K, int k) {
  smpl::Camera c = K;
  for (int t = 0; t < wrap(k); ++t) {
    for (int i = 0; i < n; ++i) {
      float* p = pts + i * 3;
      if (!(p[2] > 0) || !std::isfinite(p[0]) || !std::isfinite(p[1])) continue;
      const float x = p[0], y = p[1];
      p[0] = float(c.height - 1) - y;
      p[1] = x;
    }
    c = turn_camera(c, 1);
  }
}

smpl::Mat3 quarter_turn_rotation(int k) {
  smpl::Mat3 T;
  T << 0, -1, 0, 1, 0, 0, 0, 0, 1;  // x' = -y, y' = x
  smpl::Mat3 R = smpl::Mat3::Identity();
  for (int t = 0; t < wrap(k); ++t) R = T * R;
  return R;
}

UprightVote upright_turns(const std::vector<const float*>& coco_frames, double min_conf) {
  UprightVote v;
  for (const float* kp : coco_frames) {
    double dx = 0, dy = 0;
    if (!torso_direction(kp, min_conf, &dx, &dy)) continue;
    // The turns after which the torso points most nearly up (-y): each turn takes a
    // direction (dx, dy) to (-dy, dx).
    int best = 0;
    double up = -dy;
    for (int t = 1; t < 4; ++t) {
      const double ndx = -dy, ndy = dx;
      dx = ndx, dy = ndy;
      if (-dy > up) up = -dy, best = t;
    }
    ++v.votes[best];
    ++v.voting;
  }
  int top = 0;
  for (int t = 1; t < 4; ++t)
    if (v.votes[t] > v.votes[top]) top = t;
  v.turns = 2 * v.votes[top] > v.voting ? top : 0;
  return v;
}

bool torso_roll(const float* kp, double* theta, double min_conf) {
  *theta = 0;
  double dx = 0, dy = 0;
  if (!torso_direction(kp, min_conf, &dx, &dy)) return false;
  // (x, y) -> (c x - s y, s x + c y) takes the direction at angle atan2(dy, dx) to -pi / 2.
  *theta = std::remainder(-M_PI / 2 - std::atan2(dy, dx), 2 * M_PI);
  return true;
}

smpl::Camera roll_camera(const smpl::Camera& K) {
  smpl::Camera c = K;
  c.fx = c.fy = std::sqrt(K.fx * K.fy);
  return c;
}

void roll_points(float* pts, int n, const smpl::Camera& K, double theta) {
  const double c = std::cos(theta), s = std::sin(theta), f = std::sqrt(K.fx * K.fy);
  for (int i = 0; i < n; ++i) {
    float* p = pts + i * 3;
    if (!(p[2] > 0) || !std::isfinite(p[0]) || !std::isfinite(p[1])) continue;
    const double x = (p[0] - K.cx) / K.fx, y = (p[1] - K.cy) / K.fy;
    p[0] = float(K.cx + f * (c * x - s * y));
    p[1] = float(K.cy + f * (s * x + c * y));
  }
}

}  // namespace phd
