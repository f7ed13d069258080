#include "phd/model/prior.h"

#include <algorithm>
#include <chrono>
#include <cmath>

#include "nn/io/io.h"
#include "nn/io/safetensors.h"
#include "smpl/body_model.h"

namespace phd {

PriorCondition make_condition(const float coco[smpl::kCocoKeypoints * 3], const smpl::Camera& K) {
  PriorCondition c;
  float box[4];
  if (!person_box(coco, box)) {
    box[0] = 0;
    box[1] = 0;
    box[2] = box[3] = float(std::max(K.width, K.height));
  }
  encode_condition(coco, box, K, c.kp, c.crop);
  return c;
}

PointPrior PointPrior::load(const std::string& path) {
  PointDiT net = PointDiT::load(path);
  if (net.config().points != smpl::kPoints || net.config().keypoints != smpl::kCocoKeypoints)
    throw nn::IoError(path + ": the network is for " + std::to_string(net.config().points) + " points and " +
                      std::to_string(net.config().keypoints) + " keypoints, fitting needs " + std::to_string(smpl::kPoints) + " and " +
                      std::to_string(smpl::kCocoKeypoints));
  const nn::SafeTensors st = nn::SafeTensors::load(path);
  st.require_checksum();
  const auto& ps = net.params();
  for (int i = 0; i < ps.count(); ++i)
    for (int64_t k = 0; k < ps.entry(i).shape.numel(); ++k)
      if (!std::isfinite(ps.values()[ps.entry(i).offset + size_t(k)]))
        throw nn::IoError(path + ": weight \"" + ps.entry(i).name + "\" value " + std::to_string(k) + " is not finite");
  PointNormalizer norm;
  norm.mean = st.read_f32("norm.mean", {smpl::kPoints, 3});
  norm.stddev = st.read_f32("norm.std", {smpl::kPoints, 3});
  for (size_t k = 0; k < norm.mean.size(); ++k)
    if (!std::isfinite(norm.mean[k]) || !std::isfinite(norm.stddev[k]) || !(norm.stddev[k] > 0))
      throw nn::IoError(path + ": the point normaliser's value " + std::to_string(k) + " is " +
                        (std::isfinite(norm.mean[k]) && std::isfinite(norm.stddev[k]) ? "a standard deviation <= 0" : "not finite"));
  return PointPrior(std::move(net), std::move(norm));
}

std::vector<float> PointPrior::sample(int n, const PriorCondition* cond, const std::vector<double>& beta, const SamplerOptions& opt,
                                      const uint64_t* seeds, const float* init, int* calls) const {
  const int P = smpl::kPoints, K = smpl::kCocoKeypoints, B = shape_dims();
  const size_t per = size_t(P) * 3;
  std::vector<float> kp(size_t(n) * K * 3), crop(size_t(n) * 3), bc(size_t(n) * size_t(B), 0.f), bz(size_t(n) * size_t(B), 0.f);
  for (int i = 0; i < n; ++i) {
    std::copy(cond[i].kp, cond[i].kp + K * 3, kp.begin() + i * K * 3);
    std::copy(cond[i].crop, cond[i].crop + 3, crop.begin() + i * 3);
    for (int b = 0; b < B && b < int(beta.size()); ++b) bc[size_t(i * B + b)] = float(beta[size_t(b)]);
  }
  // The network runs on chunks of at most kChunk frames: per frame, a chunk of 4-16 costs
  // about what one frame alone does, while 32 at once run ~2x slower per frame (the
  // activations, 2.4 MB per tensor at 32 frames, no longer stay in cache). Each frame's
  // output does not depend on the chunking.
  constexpr int kChunk = 8;
  Velocity v = [&](const std::vector<float>& x, double s, bool conditional, std::vector<float>* out) {
    const auto t0 = std::chrono::steady_clock::now();
    out->resize(x.size());
    const std::vector<float> sig(static_cast<size_t>(kChunk), float(s));
    for (int c0 = 0; c0 < n; c0 += kChunk) {
      const int m = std::min(kChunk, n - c0);
      tape_.reset();
      nn::NoGrad<float> ng(tape_);
      PointDiTInput in;
      in.x = tape_.constant(nn::Shape{m, P, 3}, x.data() + size_t(c0) * per);
      in.sigma = tape_.constant(nn::Shape{m, 1}, sig.data());
      in.beta = tape_.constant(nn::Shape{m, B}, (conditional ? bc.data() : bz.data()) + size_t(c0) * size_t(B));
      in.kp = tape_.constant(nn::Shape{m, K, 3}, kp.data() + size_t(c0) * K * 3);
      in.crop = tape_.constant(nn::Shape{m, 3}, crop.data() + size_t(c0) * 3);
      const nn::Tensor<float> y = net_.forward(tape_, in);
      std::copy(y.data, y.data + y.numel(), out->begin() + std::ptrdiff_t(size_t(c0) * per));
    }
    seconds_ += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  };
  // Each frame's noise from its own stream, whatever the batch.
  std::vector<float> x0, noise(size_t(n) * per);
  if (init) {
    x0.resize(size_t(n) * per);
    for (int i = 0; i < n; ++i) norm_.normalize(init + size_t(i) * per, &x0[size_t(i) * per]);
  }
  for (int i = 0; i < n; ++i) {
    nn::Rng rng(seeds[i]);
    for (size_t k = 0; k < per; ++k) noise[size_t(i) * per + k] = float(rng.normal());
  }
  nn::Rng unused(0);
  int count = 0;
  const std::vector<float> x = phd::sample(v, size_t(n) * per, opt, unused, init ? &x0 : nullptr, &count, &noise);
  if (calls) *calls = count;
  std::vector<float> out(x.size());
  for (int i = 0; i < n; ++i) norm_.denormalize(&x[size_t(i) * per], &out[size_t(i) * per]);
  return out;
}

}  // namespace phd
