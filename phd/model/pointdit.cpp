#include "phd/model/pointdit.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include "nn/io/io.h"
#include "nn/io/json.h"
#include "nn/io/safetensors.h"

namespace phd {

using nn::Shape;
using nn::Tensor;

std::string PointDiTConfig::to_json() const {
  json::Value v = json::Value::object();
  v.set("width", width);
  v.set("depth", depth);
  v.set("heads", heads);
  v.set("mlp_ratio", mlp_ratio);
  v.set("points", points);
  v.set("keypoints", keypoints);
  v.set("shape_dims", shape_dims);
  v.set("freq_dim", freq_dim);
  return v.dump();
}

PointDiTConfig PointDiTConfig::from_json(const std::string& text, const std::string& source) {
  PointDiTConfig c;
  try {
    const json::Value v = json::Value::parse(text, source + " (config)");
    auto get = [&](const char* k, int& out) {
      const double x = v.at(k).as_number();
      if (x < 1 || x > 1e6 || x != std::floor(x)) throw nn::IoError(source + ": config \"" + k + "\" must be a positive integer");
      out = int(x);
    };
    get("width", c.width);
    get("depth", c.depth);
    get("heads", c.heads);
    get("mlp_ratio", c.mlp_ratio);
    get("points", c.points);
    get("keypoints", c.keypoints);
    get("shape_dims", c.shape_dims);
    get("freq_dim", c.freq_dim);
  } catch (const json::Error& e) {
    throw nn::IoError(source + ": bad PointDiT config: " + e.what());
  }
  if (c.width % c.heads != 0) throw nn::IoError(source + ": config width is not divisible by heads");
  return c;
}

template <typename T>
PointDiTModel<T>::PointDiTModel(const PointDiTConfig& cfg) : cfg_(cfg) {
  if (cfg.width % cfg.heads != 0) throw std::invalid_argument("PointDiT: width must be divisible by heads");
  const int D = cfg.width, H = cfg.mlp_ratio * D;
  point_in_weight_ = ps_.add("point_in.weight", Shape{D, 3});
  point_in_bias_ = ps_.add("point_in.bias", Shape{D});
  point_embed_ = ps_.add("point_embed", Shape{cfg.points, D});
  keypoint_in_weight_ = ps_.add("keypoint_in.weight", Shape{D, 3});
  keypoint_in_bias_ = ps_.add("keypoint_in.bias", Shape{D});
  keypoint_embed_ = ps_.add("keypoint_embed", Shape{cfg.keypoints, D});
  crop_in_weight_ = ps_.add("crop_in.weight", Shape{D, 3});
  crop_in_bias_ = ps_.add("crop_in.bias", Shape{D});
  crop_embed_ = ps_.add("crop_embed", Shape{1, D});
  time_mlp1_weight_ = ps_.add("t_embed.0.weight", Shape{D, cfg.freq_dim});
  time_mlp1_bias_ = ps_.add("t_embed.0.bias", Shape{D});
  time_mlp2_weight_ = ps_.add("t_embed.2.weight", Shape{D, D});
  time_mlp2_bias_ = ps_.add("t_embed.2.bias", Shape{D});
  beta_embed_weight_ = ps_.add("beta_embed.weight", Shape{D, cfg.shape_dims});
  beta_embed_bias_ = ps_.add("beta_embed.bias", Shape{D});
  for (int b = 0; b < cfg.depth; ++b) {
    const std::string p = "blocks." + std::to_string(b) + ".";
    Block k;
    k.adaln_weight = ps_.add(p + "adaLN.weight", Shape{6 * D, D});
    k.adaln_bias = ps_.add(p + "adaLN.bias", Shape{6 * D});
    k.qkv_weight = ps_.add(p + "attn.qkv.weight", Shape{3 * D, D});
    k.qkv_bias = ps_.add(p + "attn.qkv.bias", Shape{3 * D});
    k.proj_weight = ps_.add(p + "attn.proj.weight", Shape{D, D});
    k.proj_bias = ps_.add(p + "attn.proj.bias", Shape{D});
    k.fc1_weight = ps_.add(p + "mlp.fc1.weight", Shape{H, D});
    k.fc1_bias = ps_.add(p + "mlp.fc1.bias", Shape{H});
    k.fc2_weight = ps_.add(p + "mlp.fc2.weight", Shape{D, H});
    k.fc2_bias = ps_.add(p + "mlp.fc2.bias", Shape{D});
    blocks_.push_back(k);
  }
  final_adaln_weight_ = ps_.add("final.adaLN.weight", Shape{2 * D, D});
  final_adaln_bias_ = ps_.add("final.adaLN.bias", Shape{2 * D});
  final_linear_weight_ = ps_.add("final.linear.weight", Shape{3, D});
  final_linear_bias_ = ps_.add("final.linear.bias", Shape{3});
  ps_.allocate();
  for (int k = 0; k < cfg.freq_dim / 2; ++k) freqs_.push_back(T(std::exp(-std::log(10000.0) * 2.0 * k / cfg.freq_dim)));
}

template <typename T>
void PointDiTModel<T>::init(nn::Rng& rng) {
  std::fill(ps_.values(), ps_.values() + ps_.size(), T(0));
  auto xavier = [&](int id) {
    Tensor<T> t = ps_.get(id);
    const double bound = std::sqrt(6.0 / (t.dim(0) + t.dim(1)));
    for (int64_t i = 0; i < t.numel(); ++i) t.data[i] = T(rng.uniform(-bound, bound));
  };
  auto normal = [&](int id, double s) {
    Tensor<T> t = ps_.get(id);
    for (int64_t i = 0; i < t.numel(); ++i) t.data[i] = T(rng.normal() * s);
  };
  for (int id : {point_in_weight_, keypoint_in_weight_, crop_in_weight_, time_mlp1_weight_, time_mlp2_weight_, beta_embed_weight_})
    xavier(id);
  for (int id : {point_embed_, keypoint_embed_, crop_embed_}) normal(id, 0.02);
  for (const Block& k : blocks_)
    for (int id : {k.qkv_weight, k.proj_weight, k.fc1_weight, k.fc2_weight}) xavier(id);
  // adaLN and the output layer stay zero: each block starts as the identity.
}

template <typename T>
void PointDiTModel<T>::grow_from(const PointDiTModel& smaller) {
  PointDiTConfig c = smaller.cfg_;
  c.depth = cfg_.depth;
  if (smaller.cfg_.depth > cfg_.depth || c.to_json() != cfg_.to_json())
    throw std::invalid_argument("PointDiT: cannot grow " + smaller.cfg_.to_json() + " into " + cfg_.to_json());
  for (int id = 0; id < smaller.ps_.count(); ++id) {
    const typename nn::ParamStore<T>::Entry& e = smaller.ps_.entry(id);
    const Tensor<T> to = ps_.get(e.name);  // the same name and shape: the configurations match
    std::copy_n(smaller.ps_.values() + e.offset, to.numel(), to.data);
  }
}

template <typename T>
Tensor<T> timestep_features(nn::Tape<T>& tp, const Tensor<T>& t, const std::vector<T>& freqs) {
  const int N = t.dim(0), F2 = int(freqs.size());
  Tensor<T> out = tp.empty(Shape{N, 2 * F2});
  for (int n = 0; n < N; ++n)
    for (int k = 0; k < F2; ++k) {
      const double a = double(t.data[n]) * freqs[size_t(k)];
      out.data[size_t(n) * 2 * F2 + size_t(k)] = T(std::cos(a));
      out.data[size_t(n) * 2 * F2 + size_t(F2 + k)] = T(std::sin(a));
    }
  return out;
}

namespace {
template <typename T>
Tensor<T> chunk(nn::Tape<T>& tp, const Tensor<T>& mod, int k, int D) {
  return nn::slice(tp, mod, 1, k * D, (k + 1) * D);
}

// nn::linear with its weight and bias given by their parameter ids.
template <typename T>
Tensor<T> linear(nn::Tape<T>& tp, const nn::ParamStore<T>& ps, const Tensor<T>& x, int weight, int bias) {
  const Tensor<T> b = ps.get(bias);
  return nn::linear(tp, x, ps.get(weight), &b);
}
}  // namespace

template <typename T>
Tensor<T> PointDiTModel<T>::block(nn::Tape<T>& tp, int b, const Tensor<T>& x, const Tensor<T>& silu_c) const {
  const Block& k = blocks_[size_t(b)];
  const int D = cfg_.width;
  const Tensor<T> mod = linear(tp, ps_, silu_c, k.adaln_weight, k.adaln_bias);  // [N, 6D]: shift, scale, gate (x2)
  // h = LN(x) (1 + scale) + shift; x + gate h: fused ops (nn/ops.h), same values as the
  // plain ones.
  Tensor<T> h = nn::modulate_ln(tp, x, chunk(tp, mod, 0, D), chunk(tp, mod, 1, D));
  h = linear(tp, ps_, nn::attention(tp, linear(tp, ps_, h, k.qkv_weight, k.qkv_bias), cfg_.heads), k.proj_weight, k.proj_bias);
  const Tensor<T> x1 = nn::gated_add(tp, x, chunk(tp, mod, 2, D), h);
  h = nn::modulate_ln(tp, x1, chunk(tp, mod, 3, D), chunk(tp, mod, 4, D));
  h = linear(tp, ps_, nn::gelu(tp, linear(tp, ps_, h, k.fc1_weight, k.fc1_bias)), k.fc2_weight, k.fc2_bias);
  return nn::gated_add(tp, x1, chunk(tp, mod, 5, D), h);
}

template <typename T>
Tensor<T> PointDiTModel<T>::forward(nn::Tape<T>& tp, const PointDiTModelInput<T>& in) const {
  const int N = in.x.dim(0), P = cfg_.points, K = cfg_.keypoints, D = cfg_.width;
  if (in.x.shape != Shape{N, P, 3} || in.sigma.shape != Shape{N, 1} || in.beta.shape != Shape{N, cfg_.shape_dims} ||
      in.kp.shape != Shape{N, K, 3} || in.crop.shape != Shape{N, 3})
    throw std::invalid_argument("PointDiT: inputs must be x [N, " + std::to_string(P) + ", 3], sigma [N, 1], beta [N, " +
                                std::to_string(cfg_.shape_dims) + "], kp [N, " + std::to_string(K) + ", 3], crop [N, 3]");
  // Conditioning vector.
  const Tensor<T> tf = timestep_features(tp, nn::scale(tp, in.sigma, 1000.0), freqs_);
  Tensor<T> c = linear(tp, ps_, nn::silu(tp, linear(tp, ps_, tf, time_mlp1_weight_, time_mlp1_bias_)), time_mlp2_weight_, time_mlp2_bias_);
  c = nn::add(tp, c, linear(tp, ps_, in.beta, beta_embed_weight_, beta_embed_bias_));
  const Tensor<T> silu_c = nn::silu(tp, c);
  // Tokens.
  const Tensor<T> kp_tok = nn::add(tp, linear(tp, ps_, in.kp, keypoint_in_weight_, keypoint_in_bias_), ps_.get(keypoint_embed_));
  const Tensor<T> crop_tok =
      nn::add(tp, nn::reshape(tp, linear(tp, ps_, in.crop, crop_in_weight_, crop_in_bias_), Shape{N, 1, D}), ps_.get(crop_embed_));
  const Tensor<T> pt_tok = nn::add(tp, linear(tp, ps_, in.x, point_in_weight_, point_in_bias_), ps_.get(point_embed_));
  Tensor<T> x = nn::concat(tp, {kp_tok, crop_tok, pt_tok}, 1);
  for (int b = 0; b < cfg_.depth; ++b) {
    if (tp.grad_enabled()) {
      x = block(tp, b, x, silu_c);
      continue;
    }
    // Tape-free (sampling): nothing refers to a block's intermediates once it is done, so
    // its output goes back into x and the arena is rewound. Peak memory is one block's
    // (not the network's), and the same pages serve every block and every call.
    const nn::Arena::Mark m = tp.arena().mark();
    const Tensor<T> y = block(tp, b, x, silu_c);
    std::copy(y.data, y.data + y.numel(), x.data);
    tp.arena().rewind(m);
  }
  // Read out the point tokens.
  const Tensor<T> mod = linear(tp, ps_, silu_c, final_adaln_weight_, final_adaln_bias_);
  Tensor<T> h = nn::slice(tp, x, 1, K + 1, K + 1 + P);
  h = nn::modulate_ln(tp, h, chunk(tp, mod, 0, D), chunk(tp, mod, 1, D));
  return linear(tp, ps_, h, final_linear_weight_, final_linear_bias_);
}

template <typename T>
void PointDiTModel<T>::save(const std::string& path, const std::vector<std::pair<std::string, std::string>>& metadata) const {
  nn::SafeTensors st;
  for (int i = 0; i < ps_.count(); ++i) {
    const auto& e = ps_.entry(i);
    std::vector<int64_t> shape(e.shape.d, e.shape.d + e.shape.ndim);
    const std::vector<float> v(ps_.values() + e.offset, ps_.values() + e.offset + e.shape.numel());
    st.add_f32(e.name, shape, v.data());
  }
  st.metadata["config"] = cfg_.to_json();
  st.metadata["format"] = "phd-pointdit-1";
  for (const auto& kv : metadata) st.metadata[kv.first] = kv.second;
  st.save(path);
}

template <typename T>
PointDiTModel<T> PointDiTModel<T>::load(const std::string& path, std::vector<std::pair<std::string, std::string>>* metadata) {
  const nn::SafeTensors st = nn::SafeTensors::load(path);
  auto it = st.metadata.find("config");
  if (it == st.metadata.end()) throw nn::IoError(path + ": no PointDiT config in the safetensors metadata");
  PointDiTModel<T> m(PointDiTConfig::from_json(it->second, path));
  // phd_train's checkpoint (net/NAME, adam/..., train_options) given where weights go.
  if (st.metadata.count("train_options") && m.ps_.count() > 0 && !st.find(m.ps_.entry(0).name))
    throw nn::IoError(path +
                      ": a phd_train checkpoint, not weights: give the weights the run wrote (its --out), "
                      "or continue the run with phd_train --resume --checkpoint " +
                      path);
  for (int i = 0; i < m.ps_.count(); ++i) {
    const auto& e = m.ps_.entry(i);
    const std::vector<float> v = st.read_f32(e.name, std::vector<int64_t>(e.shape.d, e.shape.d + e.shape.ndim));
    std::copy(v.begin(), v.end(), m.ps_.values() + e.offset);
  }
  if (metadata)
    for (const auto& kv : st.metadata) metadata->push_back(kv);
  return m;
}

template class PointDiTModel<float>;
template class PointDiTModel<double>;

}  // namespace phd
