// phd/model/pointdit.h — PointDiT: a diffusion transformer over the 283 body points,
// conditioned on 2D keypoints and the body shape through adaLN-Zero (docs/method.md §3).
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
#include "smpl/body_model.h"

namespace phd {

struct PointDiTConfig {
  int width = 256;  // D
  int depth = 6;    // blocks
  int heads = 8;
  int mlp_ratio = 4;
  int points = smpl::kPoints;
  int keypoints = smpl::kCocoKeypoints;  // condition tokens from keypoints (+ 1 crop token)
  int shape_dims = 16;                   // B
  int freq_dim = 256;                    // sinusoidal timestep features
  std::string to_json() const;
  static PointDiTConfig from_json(const std::string& text, const std::string& source);
  int cond_tokens() const { return keypoints + 1; }
};

// The network's inputs for a batch of N (PointDiTInput: float).
template <typename T>
struct PointDiTModelInput {
  nn::Tensor<T> x;      // [N, P, 3] noised, normalised points
  nn::Tensor<T> sigma;  // [N, 1] noise level in [0, 1]
  nn::Tensor<T> beta;   // [N, B] shape (zeros: unconditional)
  nn::Tensor<T> kp;     // [N, K, 3] keypoints in crop coordinates with confidence
  nn::Tensor<T> crop;   // [N, 3] where the crop sits relative to the focal length
};

// T is float for use (PointDiT, below); double for the gradient checks of the tests.
template <typename T>
class PointDiTModel {
 public:
  explicit PointDiTModel(const PointDiTConfig& cfg);
  const PointDiTConfig& config() const { return cfg_; }
  nn::ParamStore<T>& params() { return ps_; }
  const nn::ParamStore<T>& params() const { return ps_; }
  int64_t parameter_count() const { return ps_.size(); }

  // Xavier-uniform weights, zero biases, zero adaLN and output layers, small embeddings.
  void init(nn::Rng& rng);
  // Takes every parameter of `smaller`, a network of this configuration with fewer blocks
  // (or as many); the blocks it lacks, appended after its own, keep this network's init,
  // under which a block is the identity (zero adaLN), so the output is smaller's exactly:
  // a deeper network warm-started from trained weights. Throws std::invalid_argument when
  // the configurations differ in anything but a smaller depth.
  void grow_from(const PointDiTModel& smaller);
  // The network output (the flow direction eps - x0 for x0-preconditioning) [N, P, 3].
  nn::Tensor<T> forward(nn::Tape<T>& tp, const PointDiTModelInput<T>& in) const;

  // One DiT block on tokens x [N, T, D] with conditioning c [N, D] (exposed for tests).
  nn::Tensor<T> block(nn::Tape<T>& tp, int b, const nn::Tensor<T>& x, const nn::Tensor<T>& silu_c) const;

  // safetensors with the config (and any extra metadata) in __metadata__.
  void save(const std::string& path, const std::vector<std::pair<std::string, std::string>>& metadata = {}) const;
  static PointDiTModel load(const std::string& path, std::vector<std::pair<std::string, std::string>>* metadata = nullptr);

 private:
  // Parameter ids in ps_ (the safetensors names are in the constructor).
  struct Block {
    int adaln_weight, adaln_bias, qkv_weight, qkv_bias, proj_weight, proj_bias, fc1_weight, fc1_bias, fc2_weight, fc2_bias;
  };
  PointDiTConfig cfg_;
  nn::ParamStore<T> ps_;
  int point_in_weight_, point_in_bias_, point_embed_;                                    // point tokens
  int keypoint_in_weight_, keypoint_in_bias_, keypoint_embed_;                           // keypoint tokens
  int crop_in_weight_, crop_in_bias_, crop_embed_;                                       // the crop token
  int time_mlp1_weight_, time_mlp1_bias_, time_mlp2_weight_, time_mlp2_bias_;            // TimestepMLP
  int beta_embed_weight_, beta_embed_bias_;                                              // Linear(B -> D)(beta)
  int final_adaln_weight_, final_adaln_bias_, final_linear_weight_, final_linear_bias_;  // read-out
  std::vector<Block> blocks_;
  std::vector<T> freqs_;  // [freq_dim / 2]
};

using PointDiT = PointDiTModel<float>;
using PointDiTInput = PointDiTModelInput<float>;

// Sinusoidal features of t [N, 1] -> [N, F]: cos(t w_k), sin(t w_k), w_k = 10000^(-2k/F).
template <typename T>
nn::Tensor<T> timestep_features(nn::Tape<T>& tp, const nn::Tensor<T>& t, const std::vector<T>& freqs);

}  // namespace phd
