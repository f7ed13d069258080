// Inputs shared by the benchmark sections: random PointDiT inputs bound to a tape, and
// 64 validation poses seen by the synthetic camera (exact points and keypoints).
#pragma once

#include <algorithm>
#include <vector>

#include "nn/rng.h"
#include "nn/tape.h"
#include "phd/data/synth.h"
#include "phd/fit/shapify.h"
#include "phd/model/pointdit.h"
#include "phd/train/motion_data.h"
#include "smpl/body_model.h"

namespace bench {

struct PointDiTInputs {
  std::vector<float> x, sigma, beta, kp, crop;
};

// Uniform values in the ranges the network meets (points, level, shape, keypoints, crop).
inline PointDiTInputs make_pointdit_inputs(const phd::PointDiTConfig& c, int N, nn::Rng& rng) {
  PointDiTInputs in;
  auto fill = [&](std::vector<float>& v, size_t n, double lo, double hi) {
    v.resize(n);
    for (float& f : v) f = float(lo + (hi - lo) * rng.uniform());
  };
  fill(in.x, size_t(N) * c.points * 3, -2, 2);
  fill(in.sigma, size_t(N), 0, 1);
  fill(in.beta, size_t(N) * c.shape_dims, -1, 1);
  fill(in.kp, size_t(N) * c.keypoints * 3, -1, 1);
  fill(in.crop, size_t(N) * 3, -0.5, 0.5);
  return in;
}

inline phd::PointDiTInput bind(nn::Tape<float>& tp, const phd::PointDiTConfig& c, int N, const PointDiTInputs& v) {
  phd::PointDiTInput in;
  in.x = tp.constant(nn::Shape{N, c.points, 3}, v.x.data());
  in.sigma = tp.constant(nn::Shape{N, 1}, v.sigma.data());
  in.beta = tp.constant(nn::Shape{N, c.shape_dims}, v.beta.data());
  in.kp = tp.constant(nn::Shape{N, c.keypoints, 3}, v.kp.data());
  in.crop = tp.constant(nn::Shape{N, 3}, v.crop.data());
  return in;
}

// 64 validation-split poses (every 7th frame), one random shape (seed 3), observed by the
// synthesizer (seed 5): the points and keypoints the fitter benchmarks run on.
struct ValidationViews {
  std::vector<double> beta;
  std::vector<phd::Observation> obs;
  std::vector<float> points;  // [64, 283, 3], the observations' exact points
};

inline ValidationViews validation_views(const smpl::BodyModel& model) {
  const phd::PoseDataset ds = phd::PoseDataset::load("weights/data/cmu_poses.npz");
  const std::vector<int> frames = ds.split_frames(1);
  std::vector<phd::WorldPose> poses(64);
  for (size_t i = 0; i < poses.size(); ++i) {
    const int f = frames[i * 7 % frames.size()];
    for (int k = 0; k < 72; ++k) poses[i].pose[k] = ds.poses[size_t(f) * 72 + size_t(k)];
    for (int k = 0; k < 3; ++k) poses[i].transl[k] = ds.transl[size_t(f) * 3 + size_t(k)];
  }
  ValidationViews v;
  nn::Rng rng(3);
  v.beta = phd::sample_shape(model, rng);
  v.obs = phd::Synthesizer(model).observe(poses, {v.beta}, 5);
  for (const phd::Observation& o : v.obs) v.points.insert(v.points.end(), o.points.begin(), o.points.end());
  return v;
}

// A T-pose calibration frame of the shape beta (synthesizer seed 9), 1.75 m and 70 kg.
inline phd::ShapifyInput calibration_input(const smpl::BodyModel& model, const std::vector<double>& beta) {
  phd::WorldPose cal{};
  phd::t_pose(cal.pose + 3);
  const phd::Observation co = phd::Synthesizer(model).observe({cal}, {beta}, 9)[0];
  phd::ShapifyInput in;
  std::copy(co.coco, co.coco + 51, in.coco);
  in.K = co.K;
  in.height = 1.75;
  in.weight = 70;
  return in;
}

}  // namespace bench
