// Synthetic frames for the fitting tests (tests/phd/test_fit.cpp, tests/eval/test_smplify.cpp):
// validation-split poses seen 3-5 m away by the synthesizer, with detector-like keypoints,
// and the fitters' per-frame inputs made from them.
#pragma once

#include <algorithm>
#include <cstdint>
#include <vector>

#include "nn/rng.h"
#include "phd/data/synth.h"
#include "phd/fit/fit.h"
#include "phd/train/motion_data.h"
#include "smpl/body_model.h"

namespace testutil {

// n validation poses drawn with `seed` on the shape beta, observed with the same seed.
inline std::vector<phd::Observation> fitting_observations(const smpl::BodyModel& model, int n, uint64_t seed,
                                                          const std::vector<double>& beta) {
  static const phd::PoseDataset ds = phd::PoseDataset::load("weights/data/cmu_poses.npz");
  const std::vector<int> frames = ds.split_frames(1);
  nn::Rng rng(seed);
  std::vector<phd::WorldPose> poses(static_cast<size_t>(n));
  for (phd::WorldPose& w : poses) {
    const int f = frames[size_t(rng.uniform() * double(frames.size()))];
    for (int k = 0; k < 72; ++k) w.pose[k] = ds.poses[size_t(f) * 72 + size_t(k)];
    for (int k = 0; k < 3; ++k) w.transl[k] = ds.transl[size_t(f) * 3 + size_t(k)];
  }
  phd::CameraSampling cams;
  cams.distance_min = 3;
  cams.distance_max = 5;
  return phd::Synthesizer(model, cams).observe(poses, {beta}, seed);
}

// The keypoints and intrinsics of each observation, as the fitters take them.
inline std::vector<phd::FrameInput> frame_inputs(const std::vector<phd::Observation>& obs) {
  std::vector<phd::FrameInput> in;
  for (const phd::Observation& o : obs) {
    phd::FrameInput f;
    std::copy(o.coco, o.coco + 51, f.coco);
    f.K = o.K;
    in.push_back(f);
  }
  return in;
}

}  // namespace testutil
