#include "phd/data/synth.h"

#include <algorithm>
#include <cmath>

#include "nn/parallel.h"
#include "smpl/rotation.h"

namespace phd {

using smpl::Mat3;
using smpl::Vec3;

namespace {

// COCO's per-keypoint constants (the OKS sigmas): how loosely each is localised.
const double kCocoKappa[smpl::kCocoKeypoints] = {0.026, 0.025, 0.025, 0.035, 0.035, 0.079, 0.079, 0.072, 0.072,
                                                 0.062, 0.062, 0.107, 0.107, 0.087, 0.087, 0.089, 0.089};
// Left/right pairs in COCO order.
const int kCocoPairs[8][2] = {{1, 2}, {3, 4}, {5, 6}, {7, 8}, {9, 10}, {11, 12}, {13, 14}, {15, 16}};

constexpr double kDeg = 3.14159265358979323846 / 180;

}  // namespace

const std::vector<std::pair<int, int>> kCocoEdges = {{15, 13}, {13, 11}, {16, 14}, {14, 12}, {11, 12}, {5, 11}, {6, 12},
                                                     {5, 6},   {5, 7},   {6, 8},   {7, 9},   {8, 10},  {1, 2},  {0, 1},
                                                     {0, 2},   {1, 3},   {2, 4},   {3, 5},   {4, 6}};

Synthesizer::Synthesizer(const smpl::BodyModel& model, CameraSampling cams, DetectorNoise noise)
    : model_(&model), layer_(model), cams_(cams), noise_(noise), surface_part_(surface_parts(model)) {}

std::vector<int> surface_parts(const smpl::BodyModel& model) {
  const std::vector<int> part = model.vertex_part();
  std::vector<int> out;
  for (int v : model.surface_vertex_ids) out.push_back(part[size_t(v)]);
  return out;
}

namespace {

// The SMPL joints of the limb beyond COCO-17 point k (its own joint first), for the limbs'
// joints; none (-1) for the face, shoulders and hips.
void own_limb(int k, int out[3]) {
  static const int limbs[17][3] = {{-1, -1, -1}, {-1, -1, -1}, {-1, -1, -1}, {-1, -1, -1}, {-1, -1, -1}, {-1, -1, -1},
                                   {-1, -1, -1}, {18, 20, 22}, {19, 21, 23}, {20, 22, -1}, {21, 23, -1}, {-1, -1, -1},
                                   {-1, -1, -1}, {4, 7, 10},   {5, 8, 11},   {7, 10, -1},  {8, 11, -1}};
  for (int c = 0; c < 3; ++c) out[c] = limbs[k][c];
}

}  // namespace

void self_occluded(const float* points, const int* surface_part, const DetectorNoise& noise, bool hidden[smpl::kCocoKeypoints]) {
  for (int k = 0; k < smpl::kCocoKeypoints; ++k) {
    const float* p = points + (smpl::kSurface + smpl::kCocoFrom45[k]) * 3;
    hidden[k] = false;
    if (!(p[2] > 0)) continue;
    int own[3];
    own_limb(k, own);
    // Compared on the image plane at the point's depth: the occluder's ray passes within
    // occluder_radius of the point.
    const double x = p[0] / p[2], y = p[1] / p[2], r = noise.occluder_radius / p[2];
    for (int v = 0; v < smpl::kSurface && !hidden[k]; ++v) {
      const float* q = points + v * 3;
      if (!(q[2] > 0.01f) || q[2] > p[2] - noise.occluder_depth) continue;
      const int part = surface_part[v];
      if (part == own[0] || part == own[1] || part == own[2]) continue;
      const double dx = q[0] / q[2] - x, dy = q[1] / q[2] - y;
      hidden[k] = dx * dx + dy * dy < r * r;
    }
  }
}

void Synthesizer::detect(const float* exact, double depth, nn::Rng& rng, float* out, const smpl::Camera* K, const bool* hidden) const {
  for (int k = 0; k < smpl::kCocoKeypoints; ++k) {
    float* o = out + 3 * k;
    o[0] = exact[2 * k];
    o[1] = exact[2 * k + 1];
    o[2] = 1;
    if (!noise_.enabled) continue;
    const double sigma = noise_.pixel_sigma * (0.5 + 0.25 * depth) * kCocoKappa[k] / 0.05;
    const double u = rng.uniform();
    if (hidden && hidden[k]) {  // the body hides it: missing, or a poor guess at a low confidence
      if (u < noise_.hidden_missing_prob) {
        o[0] = o[1] = o[2] = 0;
      } else {
        o[0] += float(rng.normal() * sigma * noise_.hidden_sigma_scale);
        o[1] += float(rng.normal() * sigma * noise_.hidden_sigma_scale);
        o[2] = float(rng.uniform(noise_.hidden_conf_lo, noise_.hidden_conf_hi));
      }
    } else if (u < noise_.missing_prob) {
      o[0] = o[1] = o[2] = 0;
    } else if (u < noise_.missing_prob + noise_.outlier_prob) {
      o[0] += float(rng.normal() * noise_.outlier_sigma);
      o[1] += float(rng.normal() * noise_.outlier_sigma);
      o[2] = float(rng.uniform(0.05, 0.4));
    } else {
      const double ex = rng.normal() * sigma, ey = rng.normal() * sigma;
      o[0] += float(ex);
      o[1] += float(ey);
      const double e = std::sqrt(ex * ex + ey * ey) / (2 * sigma);
      o[2] = float(0.65 + 0.35 * std::exp(-e * e) - rng.uniform(0, 0.1));
    }
  }
  if (noise_.enabled && rng.uniform() < noise_.swap_prob) {
    const int* p = kCocoPairs[rng.below(8)];
    for (int c = 0; c < 2; ++c) std::swap(out[3 * p[0] + c], out[3 * p[1] + c]);
  }
  if (K)
    for (int k = 0; k < smpl::kCocoKeypoints; ++k)
      if (!(exact[2 * k] >= 0 && exact[2 * k] < K->width && exact[2 * k + 1] >= 0 && exact[2 * k + 1] < K->height))
        out[3 * k] = out[3 * k + 1] = out[3 * k + 2] = 0;
}

bool keypoint_box(const float* kp, int count, float min_conf, float box[4]) {
  float lo[2] = {1e30f, 1e30f}, hi[2] = {-1e30f, -1e30f};
  int n = 0;
  for (int k = 0; k < count; ++k) {
    if (!(kp[3 * k + 2] >= min_conf) || !std::isfinite(kp[3 * k]) || !std::isfinite(kp[3 * k + 1])) continue;
    for (int c = 0; c < 2; ++c) {
      lo[c] = std::min(lo[c], kp[3 * k + c]);
      hi[c] = std::max(hi[c], kp[3 * k + c]);
    }
    ++n;
  }
  if (n < 2) return false;
  const float side = 1.2f * std::max(hi[0] - lo[0], hi[1] - lo[1]);
  box[0] = 0.5f * (lo[0] + hi[0]) - 0.5f * side;
  box[1] = 0.5f * (lo[1] + hi[1]) - 0.5f * side;
  box[2] = box[3] = side;
  return true;
}

float confident_min(const float coco[smpl::kCocoKeypoints * 3]) {
  float c[smpl::kCocoKeypoints];
  int n = 0;
  for (int k = 0; k < smpl::kCocoKeypoints; ++k)
    if (coco[3 * k + 2] > 0 && std::isfinite(coco[3 * k + 2])) c[n++] = coco[3 * k + 2];
  if (n == 0) return 0.3f;
  std::nth_element(c, c + n / 2, c + n);
  return std::min(0.3f, 0.5f * c[n / 2]);
}

bool person_box(const float coco[smpl::kCocoKeypoints * 3], float box[4]) {
  return keypoint_box(coco, smpl::kCocoKeypoints, confident_min(coco), box) || keypoint_box(coco, smpl::kCocoKeypoints, 1e-6f, box);
}

void Synthesizer::sample_camera(const std::vector<float>& J, nn::Rng& rng, smpl::Camera* K, double R[9], double C[3]) const {
  const bool portrait = rng.uniform() < cams_.portrait_prob;
  K->width = int(std::lround((portrait ? 1440 : 1920) * cams_.image_scale));
  K->height = int(std::lround((portrait ? 1920 : 1080) * cams_.image_scale));
  K->fx = K->fy = rng.uniform(cams_.focal_min, cams_.focal_max) * cams_.image_scale;
  K->cx = 0.5 * (K->width - 1);
  K->cy = 0.5 * (K->height - 1);
  // The body's centre and size, from its joints (45 per frame, any number of frames).
  const int count = int(J.size() / 3);
  Vec3 lo(1e9, 1e9, 1e9), hi(-1e9, -1e9, -1e9);
  for (int j = 0; j < count; ++j)
    for (int c = 0; c < 3; ++c) {
      lo(c) = std::min(lo(c), double(J[size_t(j) * 3 + size_t(c)]));
      hi(c) = std::max(hi(c), double(J[size_t(j) * 3 + size_t(c)]));
    }
  const Vec3 centre = 0.5 * (lo + hi);
  const double size = (hi - lo).norm();
  Vec3 pelvis = Vec3::Zero();  // mean pelvis over the frames
  const size_t per_frame = size_t(smpl::kJoints45) * 3;
  for (int f = 0; f < count / smpl::kJoints45; ++f)
    pelvis += Vec3(J[size_t(f) * per_frame], J[size_t(f) * per_frame + 1], J[size_t(f) * per_frame + 2]);
  pelvis /= std::max(1, count / smpl::kJoints45);
  for (int attempt = 0;; ++attempt) {
    const double azimuth = rng.uniform(0, 360) * kDeg;
    const double dist = rng.uniform(cams_.distance_min, cams_.distance_max) * (1 + 0.1 * attempt);
    const Vec3 eye(pelvis.x() + dist * std::sin(azimuth), rng.uniform(cams_.height_min, cams_.height_max),
                   pelvis.z() + dist * std::cos(azimuth));
    const Vec3 aim = centre + cams_.aim_jitter * size * Vec3(rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5));
    const Vec3 fwd = (aim - eye).normalized();
    Vec3 right = fwd.cross(Vec3(0, 1, 0)).normalized();  // image x: right
    Vec3 down = fwd.cross(right);                        // image y: down (fwd x right, right-handed)
    const double roll = rng.normal() * cams_.roll_sigma_deg * kDeg;
    const Vec3 r2 = std::cos(roll) * right + std::sin(roll) * down;
    const Vec3 d2 = -std::sin(roll) * right + std::cos(roll) * down;
    right = r2;
    down = d2;
    for (int c = 0; c < 3; ++c) {
      R[c] = right(c);
      R[3 + c] = down(c);
      R[6 + c] = fwd(c);
      C[c] = eye(c);
    }
    // Accept when every joint is in front and inside the image (2% margin).
    bool inside = true;
    for (int j = 0; j < count && inside; ++j) {
      const Vec3 p(J[size_t(j) * 3], J[size_t(j) * 3 + 1], J[size_t(j) * 3 + 2]);
      const Vec3 q = Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(R) * (p - eye);
      const double u = K->fx * q.x() / q.z() + K->cx, v = K->fy * q.y() / q.z() + K->cy;
      inside = q.z() > 0.5 && u > 0.02 * K->width && u < 0.98 * K->width && v > 0.02 * K->height && v < 0.98 * K->height;
    }
    if (inside || attempt >= 20) return;
  }
}

namespace {
// World points [283, 3] of one pose through the layer (double, tape-free).
std::vector<double> world_points(const smpl::BodyLayer<double>& layer, const WorldPose& wp, const std::vector<double>& beta) {
  nn::Tape<double> tp(size_t(1) << 18);
  tp.set_grad_enabled(false);
  nn::Tensor<double> b = tp.constant(nn::Shape{1, int(beta.size())}, beta.data());
  nn::Tensor<double> p = tp.constant(nn::Shape{1, smpl::kJoints, 3}, wp.pose);
  nn::Tensor<double> t = tp.constant(nn::Shape{1, 3}, wp.transl);
  nn::Tensor<double> pts = layer.points(tp, b, p, &t);
  return std::vector<double>(pts.data, pts.data + smpl::kPoints * 3);
}
}  // namespace

void Synthesizer::finish(Observation& o, const WorldPose& wp, const double* world, const smpl::Camera& K, const double Rw[9],
                         const double C[3], nn::Rng& rng) const {
  o.K = K;
  const Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>> R(Rw);
  const Vec3 cc(C[0], C[1], C[2]);
  // Root orientation into camera axes; the translation so that the pelvis lands where
  // it is seen: transl_c = R (J0 + transl_w - C) - J0.
  const Mat3 root = R * smpl::axis_angle_to_matrix(Vec3(wp.pose[0], wp.pose[1], wp.pose[2]));
  const Vec3 phi = smpl::matrix_to_axis_angle(root);
  std::copy(wp.pose, wp.pose + smpl::kPoseDims, o.pose);
  for (int c = 0; c < 3; ++c) o.pose[c] = phi(c);
  const std::vector<double> J = model_->shaped_joints(o.beta.data(), int(o.beta.size()));
  const Vec3 j0(J[0], J[1], J[2]);
  const Vec3 tc = R * (j0 + Vec3(wp.transl[0], wp.transl[1], wp.transl[2]) - cc) - j0;
  for (int c = 0; c < 3; ++c) o.transl[c] = tc(c);
  // The points are rigidly moved into the camera: p_c = R (p_w - C).
  o.points.resize(size_t(smpl::kPoints) * 3);
  for (int k = 0; k < smpl::kPoints; ++k) {
    const Vec3 q = R * (Vec3(world[3 * k], world[3 * k + 1], world[3 * k + 2]) - cc);
    for (int c = 0; c < 3; ++c) o.points[size_t(k) * 3 + size_t(c)] = float(q(c));
  }
  o.joints45.assign(o.points.begin() + smpl::kSurface * 3, o.points.end());
  float exact[smpl::kCocoKeypoints * 2];
  for (int k = 0; k < smpl::kCocoKeypoints; ++k) project(K, &o.joints45[size_t(smpl::kCocoFrom45[k]) * 3], exact + 2 * k);
  bool hidden[smpl::kCocoKeypoints];
  const bool occlusion = noise_.enabled && noise_.self_occlusion;
  if (occlusion) self_occluded(o.points.data(), surface_part_.data(), noise_, hidden);
  detect(exact, o.joints45[2], rng, o.coco, &K, occlusion ? hidden : nullptr);
  if (!keypoint_box(o.coco, smpl::kCocoKeypoints, 0.3f, o.bbox)) {
    float all[smpl::kCocoKeypoints * 3];
    for (int k = 0; k < smpl::kCocoKeypoints; ++k) {
      all[3 * k] = exact[2 * k];
      all[3 * k + 1] = exact[2 * k + 1];
      all[3 * k + 2] = 1;
    }
    keypoint_box(all, smpl::kCocoKeypoints, 0.5f, o.bbox);
  }
}

Observation Synthesizer::observe_with_camera(const WorldPose& wp, const std::vector<double>& beta, const smpl::Camera& K,
                                             const double Rw[9], const double C[3], nn::Rng& rng) const {
  Observation o;
  o.beta = beta;
  const std::vector<double> world = world_points(layer_, wp, beta);
  finish(o, wp, world.data(), K, Rw, C, rng);
  return o;
}

std::vector<Observation> Synthesizer::observe(const std::vector<WorldPose>& poses, const std::vector<std::vector<double>>& shapes,
                                              uint64_t seed) const {
  const int N = int(poses.size());
  std::vector<Observation> out(static_cast<size_t>(N));
  if (N == 0) return out;
  if (shapes.empty() || (shapes.size() != 1 && shapes.size() != poses.size()))
    throw std::invalid_argument("Synthesizer::observe: give one shape, or one per pose");
  const int B = int(shapes[0].size());
  // World points of every pose in one batched pass (on this thread's reused tape).
  thread_local nn::Tape<double> tp(size_t(16) << 20);
  tp.reset();
  nn::NoGrad<double> ng(tp);
  nn::Tensor<double> b = tp.empty(nn::Shape{shapes.size() == 1 ? 1 : N, B});
  for (size_t i = 0; i < shapes.size(); ++i) std::copy(shapes[i].begin(), shapes[i].end(), b.data + i * size_t(B));
  nn::Tensor<double> p = tp.empty(nn::Shape{N, smpl::kJoints, 3});
  nn::Tensor<double> t = tp.empty(nn::Shape{N, 3});
  for (int i = 0; i < N; ++i) {
    std::copy(poses[size_t(i)].pose, poses[size_t(i)].pose + smpl::kPoseDims, p.data + size_t(i) * smpl::kPoseDims);
    std::copy(poses[size_t(i)].transl, poses[size_t(i)].transl + 3, t.data + size_t(i) * 3);
  }
  nn::Tensor<double> P = layer_.points(tp, b, p, &t);
  nn::parallel_for(
      N,
      [&](int64_t i) {
        nn::Rng rng(seed * 0x9E3779B97F4A7C15ULL + uint64_t(i));
        const double* world = P.data + i * smpl::kPoints * 3;
        std::vector<float> wj(size_t(smpl::kJoints45) * 3);
        for (size_t k = 0; k < wj.size(); ++k) wj[k] = float(world[smpl::kSurface * 3 + k]);
        smpl::Camera K;
        double R[9], C[3];
        sample_camera(wj, rng, &K, R, C);
        Observation& o = out[size_t(i)];
        o.beta = shapes.size() == 1 ? shapes[0] : shapes[size_t(i)];
        finish(o, poses[size_t(i)], world, K, R, C, rng);
      },
      2);
  return out;
}

void t_pose(double theta[smpl::kThetaDims]) { std::fill(theta, theta + smpl::kThetaDims, 0.0); }

void i_pose(double theta[smpl::kThetaDims]) {
  std::fill(theta, theta + smpl::kThetaDims, 0.0);
  // Shoulders (joints 16, 17; theta index j - 1) lowered by 85 degrees about Z.
  theta[(16 - 1) * 3 + 2] = -85 * kDeg;
  theta[(17 - 1) * 3 + 2] = 85 * kDeg;
}

std::vector<double> sample_shape(const smpl::BodyModel& model, nn::Rng& rng, double scale) {
  std::vector<double> b(size_t(model.B));
  for (double& x : b) x = rng.normal() * scale;
  return b;
}

}  // namespace phd
