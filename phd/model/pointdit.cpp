#include "phd/model/pointdit.h"

#include <algorithm>
#include <cmath>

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
PointDiTT<T>::PointDiTT(const PointDiTConfig& cfg) : cfg_(cfg) {
  if (cfg.width % cfg.heads != 0) throw std::invalid_argument("PointDiT: width must be divisible by heads");
  const int D = cfg.width, H = cfg.mlp_ratio * D;
  pt_w_ = ps_.add("point_in.weight", Shape{D, 3});
  pt_b_ = ps_.add("point_in.bias", Shape{D});
  pt_emb_ = ps_.add("point_embed", Shape{cfg.points, D});
  kp_w_ = ps_.add("keypoint_in.weight", Shape{D, 3});
  kp_b_ = ps_.add("keypoint_in.bias", Shape{D});
  kp_emb_ = ps_.add("keypoint_embed", Shape{cfg.keypoints, D});
  crop_w_ = ps_.add("crop_in.weight", Shape{D, 3});
  crop_b_ = ps_.add("crop_in.bias", Shape{D});
  crop_emb_ = ps_.add("crop_embed", Shape{1, D});
  t1_w_ = ps_.add("t_embed.0.weight", Shape{D, cfg.freq_dim});
  t1_b_ = ps_.add("t_embed.0.bias", Shape{D});
  t2_w_ = ps_.add("t_embed.2.weight", Shape{D, D});
  t2_b_ = ps_.add("t_embed.2.bias", Shape{D});
  beta_w_ = ps_.add("beta_embed.weight", Shape{D, cfg.shape_dims});
  beta_b_ = ps_.add("beta_embed.bias", Shape{D});
  for (int b = 0; b < cfg.depth; ++b) {
    const std::string p = "blocks." + std::to_string(b) + ".";
    Block k;
    k.ada_w = ps_.add(p + "adaLN.weight", Shape{6 * D, D});
    k.ada_b = ps_.add(p + "adaLN.bias", Shape{6 * D});
    k.qkv_w = ps_.add(p + "attn.qkv.weight", Shape{3 * D, D});
    k.qkv_b = ps_.add(p + "attn.qkv.bias", Shape{3 * D});
    k.proj_w = ps_.add(p + "attn.proj.weight", Shape{D, D});
    k.proj_b = ps_.add(p + "attn.proj.bias", Shape{D});
    k.fc1_w = ps_.add(p + "mlp.fc1.weight", Shape{H, D});
    k.fc1_b = ps_.add(p + "mlp.fc1.bias", Shape{H});
    k.fc2_w = ps_.add(p + "mlp.fc2.weight", Shape{D, H});
    k.fc2_b = ps_.add(p + "mlp.fc2.bias", Shape{D});
    blocks_.push_back(k);
  }
  fin_ada_w_ = ps_.add("final.adaLN.weight", Shape{2 * D, D});
  fin_ada_b_ = ps_.add("final.adaLN.bias", Shape{2 * D});
  out_w_ = ps_.add("final.linear.weight", Shape{3, D});
  out_b_ = ps_.add("final.linear.bias", Shape{3});
  ps_.allocate();
  for (int k = 0; k < cfg.freq_dim / 2; ++k) freqs_.push_back(T(std::exp(-std::log(10000.0) * 2.0 * k / cfg.freq_dim)));
}

template <typename T>
void PointDiTT<T>::init(nn::Rng& rng) {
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
  for (int id : {pt_w_, kp_w_, crop_w_, t1_w_, t2_w_, beta_w_}) xavier(id);
  for (int id : {pt_emb_, kp_emb_, crop_emb_}) normal(id, 0.02);
  for (const Block& k : blocks_)
    for (int id : {k.qkv_w, k.proj_w, k.fc1_w, k.fc2_w}) xavier(id);
  // adaLN and the output layer stay zero: each block starts as the identity.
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
Tensor<T> chunk(nn::Tape<T>& tp, const Tensor<T>& mod, int k, int D) { return nn::slice(tp, mod, 1, k * D, (k + 1) * D); }
}  // namespace

template <typename T>
Tensor<T> PointDiTT<T>::block(nn::Tape<T>& tp, int b, const Tensor<T>& x, const Tensor<T>& silu_c) const {
  const Block& k = blocks_[size_t(b)];
  const int D = cfg_.width;
  const Tensor<T> ab = ps_.get(k.ada_b), qb = ps_.get(k.qkv_b), pb = ps_.get(k.proj_b), f1b = ps_.get(k.fc1_b), f2b = ps_.get(k.fc2_b);
  const Tensor<T> mod = nn::linear(tp, silu_c, ps_.get(k.ada_w), &ab);  // [N, 6D]: shift, scale, gate (x2)
  // h = LN(x) (1 + scale) + shift; x + gate h: fused ops (nn/ops.h), same values as the
  // plain ones.
  Tensor<T> h = nn::modulate_ln(tp, x, chunk(tp, mod, 0, D), chunk(tp, mod, 1, D));
  h = nn::linear(tp, nn::attention(tp, nn::linear(tp, h, ps_.get(k.qkv_w), &qb), cfg_.heads), ps_.get(k.proj_w), &pb);
  const Tensor<T> x1 = nn::gated_add(tp, x, chunk(tp, mod, 2, D), h);
  h = nn::modulate_ln(tp, x1, chunk(tp, mod, 3, D), chunk(tp, mod, 4, D));
  h = nn::linear(tp, nn::gelu(tp, nn::linear(tp, h, ps_.get(k.fc1_w), &f1b)), ps_.get(k.fc2_w), &f2b);
  return nn::gated_add(tp, x1, chunk(tp, mod, 5, D), h);
}

template <typename T>
Tensor<T> PointDiTT<T>::forward(nn::Tape<T>& tp, const PointDiTInputT<T>& in) const {
  const int N = in.x.dim(0), P = cfg_.points, K = cfg_.keypoints, D = cfg_.width;
  if (in.x.shape != Shape{N, P, 3} || in.sigma.shape != Shape{N, 1} || in.beta.shape != Shape{N, cfg_.shape_dims} ||
      in.kp.shape != Shape{N, K, 3} || in.crop.shape != Shape{N, 3})
    throw std::invalid_argument("PointDiT: inputs must be x [N, " + std::to_string(P) + ", 3], sigma [N, 1], beta [N, " +
                                std::to_string(cfg_.shape_dims) + "], kp [N, " + std::to_string(K) + ", 3], crop [N, 3]");
  const Tensor<T> tb1 = ps_.get(t1_b_), tb2 = ps_.get(t2_b_), bb = ps_.get(beta_b_), pb = ps_.get(pt_b_), kb = ps_.get(kp_b_),
                      cb = ps_.get(crop_b_), fab = ps_.get(fin_ada_b_), ob = ps_.get(out_b_);
  // Conditioning vector.
  const Tensor<T> tf = timestep_features(tp, nn::scale(tp, in.sigma, 1000.0), freqs_);
  Tensor<T> c = nn::linear(tp, nn::silu(tp, nn::linear(tp, tf, ps_.get(t1_w_), &tb1)), ps_.get(t2_w_), &tb2);
  c = nn::add(tp, c, nn::linear(tp, in.beta, ps_.get(beta_w_), &bb));
  const Tensor<T> silu_c = nn::silu(tp, c);
  // Tokens.
  const Tensor<T> kp_tok = nn::add(tp, nn::linear(tp, in.kp, ps_.get(kp_w_), &kb), ps_.get(kp_emb_));
  const Tensor<T> crop_tok = nn::add(tp, nn::reshape(tp, nn::linear(tp, in.crop, ps_.get(crop_w_), &cb), Shape{N, 1, D}), ps_.get(crop_emb_));
  const Tensor<T> pt_tok = nn::add(tp, nn::linear(tp, in.x, ps_.get(pt_w_), &pb), ps_.get(pt_emb_));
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
  const Tensor<T> mod = nn::linear(tp, silu_c, ps_.get(fin_ada_w_), &fab);
  Tensor<T> h = nn::slice(tp, x, 1, K + 1, K + 1 + P);
  h = nn::modulate_ln(tp, h, chunk(tp, mod, 0, D), chunk(tp, mod, 1, D));
  return nn::linear(tp, h, ps_.get(out_w_), &ob);
}

template <typename T>
void PointDiTT<T>::save(const std::string& path, const std::vector<std::pair<std::string, std::string>>& metadata) const {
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
PointDiTT<T> PointDiTT<T>::load(const std::string& path, std::vector<std::pair<std::string, std::string>>* metadata) {
  const nn::SafeTensors st = nn::SafeTensors::load(path);
  auto it = st.metadata.find("config");
  if (it == st.metadata.end()) throw nn::IoError(path + ": no PointDiT config in the safetensors metadata");
  PointDiTT<T> m(PointDiTConfig::from_json(it->second, path));
  for (int i = 0; i < m.ps_.count(); ++i) {
    const auto& e = m.ps_.entry(i);
    const std::vector<float> v = st.read_f32(e.name, std::vector<int64_t>(e.shape.d, e.shape.d + e.shape.ndim));
    std::copy(v.begin(), v.end(), m.ps_.values() + e.offset);
  }
  if (metadata)
    for (const auto& kv : st.metadata) metadata->push_back(kv);
  return m;
}

template class PointDiTT<float>;
template class PointDiTT<double>;

}  // namespace phd
