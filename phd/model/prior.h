// phd/model/prior.h — the trained point prior as the fitting loop uses it: PointDiT, its point
// normaliser and the rectified-flow sampler behind one call, batched over frames.
//
// Clouds are camera-oriented and pelvis-relative ([283 * 3] metres, the BodyLayer::points
// order). A frame's condition is its COCO-17 keypoints (pixels, confidence), the person's
// box and the intrinsics (phd/model/condition.h).
#pragma once

#include <string>
#include <vector>

#include "phd/model/condition.h"
#include "phd/model/flow.h"
#include "phd/model/pointdit.h"

namespace phd {

struct PriorCondition {
  float kp[smpl::kCocoKeypoints * 3];  // encode_condition's crop-coordinate keypoints
  float crop[3];
};
// The condition of one frame (the box from its keypoints, as in training).
PriorCondition make_condition(const float coco[smpl::kCocoKeypoints * 3], const smpl::Camera& K);

class PointPrior {
 public:
  // Reads weights written by phd_train (safetensors: the network, norm.mean, norm.std,
  // the config in the metadata). Throws nn::IoError naming the file and the problem.
  static PointPrior load(const std::string& path);
  PointPrior(PointDiT net, PointNormalizer norm) : net_(std::move(net)), norm_(std::move(norm)) {}

  const PointDiT& network() const { return net_; }
  const PointNormalizer& normalizer() const { return norm_; }
  int shape_dims() const { return net_.config().shape_dims; }

  // Clean clouds for n frames [n * 283 * 3]: from noise (init = nullptr) or from the given
  // clouds re-noised to opt.start_level. beta [shape_dims] shared by all frames (the
  // subject's; missing components are zero). Deterministic in seeds[i] per frame.
  // calls: network evaluations made (each of batch n).
  std::vector<float> sample(int n, const PriorCondition* cond, const std::vector<double>& beta, const SamplerOptions& opt,
                            const uint64_t* seeds, const float* init = nullptr, int* calls = nullptr) const;
  // Seconds spent in the network since construction (for the timing split).
  double network_seconds() const { return seconds_; }

 private:
  PointDiT net_;
  PointNormalizer norm_;
  mutable nn::Tape<float> tape_;
  mutable double seconds_ = 0;
};

}  // namespace phd
