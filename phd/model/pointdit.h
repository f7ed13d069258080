// phd/model/pointdit.h — PointDiT: a diffusion transformer over the 283 body points,
// conditioned on 2D keypoints and the body shape through adaLN-Zero (method.md §3).
//
// Tokens: [condition tokens ; point tokens], self-attention only.
//   point token      Linear(3 -> D)(normalised point) + a learned per-point embedding
//   keypoint tokens  Linear(3 -> D)(x, y, confidence in crop coordinates) + a learned
//                    per-keypoint embedding (one token per COCO keypoint)
//   crop token       Linear(3 -> D)((cx - W/2)/f, (cy - H/2)/f, s/f) + a learned embedding
// Conditioning vector c = TimestepMLP(sinusoidal(1000 sigma)) + Linear(B -> D)(beta).
// Block (DiT adaLN-Zero): SiLU(c) -> Linear(D, 6D) = shift/scale/gate for attention
// and MLP; x += gate_a Attn(LN(x)(1 + scale_a) + shift_a);
//       x += gate_m MLP(LN(x)(1 + scale_m) + shift_m); MLP = Linear(D, rD), tanh-GELU,
// Linear(rD, D). Final: LN(x)(1 + scale) + shift on the point tokens, Linear(D -> 3).
// Zero-initialised: every adaLN linear and the output linear (a new model outputs 0
// and each new block is the identity); Xavier-uniform elsewhere.
#pragma once

#include <string>
#include <vector>

#include "nn/ops.h"
#include "nn/params.h"
#include "nn/rng.h"

namespace phd {

struct PointDiTConfig {
  int width = 256;         // D
  int depth = 6;           // blocks
  int heads = 8;
  int mlp_ratio = 4;
  int points = 283;
  int keypoints = 17;      // condition tokens from keypoints (+ 1 crop token)
  int shape_dims = 16;     // B
  int freq_dim = 256;      // sinusoidal timestep features
  std::string to_json() const;
  static PointDiTConfig from_json(const std::string& text, const std::string& source);
  int cond_tokens() const { return keypoints + 1; }
};

// The network's inputs for a batch of N.
template <typename T>
struct PointDiTInputT {
  nn::Tensor<T> x;      // [N, P, 3] noised, normalised points
  nn::Tensor<T> sigma;  // [N, 1] noise level in [0, 1]
  nn::Tensor<T> beta;   // [N, B] shape (zeros: unconditional)
  nn::Tensor<T> kp;     // [N, K, 3] keypoints in crop coordinates with confidence
  nn::Tensor<T> crop;   // [N, 3] where the crop sits relative to the focal length
};

// T is float for use; double for the gradient checks of the tests.
template <typename T>
class PointDiTT {
 public:
  explicit PointDiTT(const PointDiTConfig& cfg);
  const PointDiTConfig& config() const { return cfg_; }
  nn::ParamStore<T>& params() { return ps_; }
  const nn::ParamStore<T>& params() const { return ps_; }
  int64_t parameter_count() const { return ps_.size(); }

  // Xavier-uniform weights, zero biases, zero adaLN and output layers, small embeddings.
  void init(nn::Rng& rng);
  // The network output (the flow direction eps - x0 for x0-preconditioning) [N, P, 3].
  nn::Tensor<T> forward(nn::Tape<T>& tp, const PointDiTInputT<T>& in) const;

  // One DiT block on tokens x [N, T, D] with conditioning c [N, D] (exposed for tests).
  nn::Tensor<T> block(nn::Tape<T>& tp, int b, const nn::Tensor<T>& x, const nn::Tensor<T>& silu_c) const;

  // safetensors with the config (and any extra metadata) in __metadata__.
  void save(const std::string& path, const std::vector<std::pair<std::string, std::string>>& metadata = {}) const;
  static PointDiTT load(const std::string& path, std::vector<std::pair<std::string, std::string>>* metadata = nullptr);

 private:
  struct Block {
    int ada_w, ada_b, qkv_w, qkv_b, proj_w, proj_b, fc1_w, fc1_b, fc2_w, fc2_b;
  };
  PointDiTConfig cfg_;
  nn::ParamStore<T> ps_;
  int pt_w_, pt_b_, pt_emb_, kp_w_, kp_b_, kp_emb_, crop_w_, crop_b_, crop_emb_;
  int t1_w_, t1_b_, t2_w_, t2_b_, beta_w_, beta_b_;
  int fin_ada_w_, fin_ada_b_, out_w_, out_b_;
  std::vector<Block> blocks_;
  std::vector<T> freqs_;  // [freq_dim / 2]
};

using PointDiT = PointDiTT<float>;
using PointDiTInput = PointDiTInputT<float>;

// Sinusoidal features of t [N, 1] -> [N, F]: cos(t w_k), sin(t w_k), w_k = 10000^(-2k/F).
template <typename T>
nn::Tensor<T> timestep_features(nn::Tape<T>& tp, const nn::Tensor<T>& t, const std::vector<T>& freqs);

}  // namespace phd
