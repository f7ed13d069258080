#include "optim/adam.h"

#include <cmath>
#include <cstdint>
#include <cstring>
#include <istream>
#include <ostream>
#include <stdexcept>

#include "nn/parallel.h"

namespace optim {

template <typename T>
Adam<T>::Adam(nn::ParamStore<T>& params, const AdamConfig& cfg) : params_(params), cfg_(cfg) {
  if (!params.allocated()) throw std::logic_error("Adam: the parameter store is not allocated");
  groups_.push_back({cfg.lr, cfg.weight_decay});
  group_of_.assign(size_t(params.count()), 0);
  m_.assign(size_t(params.size()), T(0));
  v_.assign(size_t(params.size()), T(0));
  if (cfg.amsgrad) vmax_.assign(size_t(params.size()), T(0));
}

template <typename T>
int Adam<T>::add_group(const std::vector<int>& ids, double lr, double weight_decay) {
  groups_.push_back({lr, weight_decay});
  const int g = int(groups_.size()) - 1;
  for (int id : ids) group_of_.at(size_t(id)) = g;
  return g;
}

template <typename T>
void Adam<T>::step() {
  ++t_;
  const double bc1 = 1.0 - std::pow(cfg_.beta1, double(t_));
  const double bc2 = 1.0 - std::pow(cfg_.beta2, double(t_));
  const T b1 = T(cfg_.beta1), b2 = T(cfg_.beta2), eps = T(cfg_.eps);
  const T sqrt_bc2 = T(std::sqrt(bc2));
  T* p = params_.values();
  const T* grad = params_.grads();
  for (int id = 0; id < params_.count(); ++id) {
    const Group& g = groups_[size_t(group_of_[size_t(id)])];
    const double lr = g.lr * lr_scale;
    const T step_size = T(lr / bc1);
    const T wd = T(g.weight_decay);
    const T decay = T(1.0 - lr * g.weight_decay);
    const auto& e = params_.entry(id);
    const int64_t begin = e.offset, n = e.shape.numel();
    nn::parallel_for(
        n,
        [&](int64_t k) {
          const int64_t i = begin + k;
          T gi = grad[i];
          if (cfg_.decoupled)
            p[i] *= decay;
          else if (wd != T(0))
            gi += wd * p[i];
          m_[size_t(i)] = b1 * m_[size_t(i)] + (T(1) - b1) * gi;
          v_[size_t(i)] = b2 * v_[size_t(i)] + (T(1) - b2) * gi * gi;
          T vv = v_[size_t(i)];
          if (cfg_.amsgrad) {
            vmax_[size_t(i)] = vmax_[size_t(i)] > vv ? vmax_[size_t(i)] : vv;
            vv = vmax_[size_t(i)];
          }
          p[i] -= step_size * m_[size_t(i)] / (std::sqrt(vv) / sqrt_bc2 + eps);
        },
        1 << 14);
  }
}

template <typename T>
void Adam<T>::set_state(long steps, const std::vector<T>& m, const std::vector<T>& v, const std::vector<T>& vmax) {
  if (m.size() != m_.size() || v.size() != v_.size() || vmax.size() != vmax_.size())
    throw std::invalid_argument("Adam::set_state: sizes do not match the parameters");
  t_ = steps;
  m_ = m;
  v_ = v;
  vmax_ = vmax;
}

static const char kMagic[8] = {'P', 'H', 'D', 'A', 'D', 'A', 'M', '1'};

template <typename T>
void Adam<T>::save(std::ostream& os) const {
  const int64_t header[4] = {int64_t(sizeof(T)), int64_t(t_), int64_t(m_.size()), int64_t(vmax_.size())};
  os.write(kMagic, sizeof kMagic);
  os.write(reinterpret_cast<const char*>(header), sizeof header);
  os.write(reinterpret_cast<const char*>(m_.data()), std::streamsize(sizeof(T) * m_.size()));
  os.write(reinterpret_cast<const char*>(v_.data()), std::streamsize(sizeof(T) * v_.size()));
  os.write(reinterpret_cast<const char*>(vmax_.data()), std::streamsize(sizeof(T) * vmax_.size()));
}

template <typename T>
void Adam<T>::load(std::istream& is) {
  char magic[8];
  int64_t header[4];
  if (!is.read(magic, sizeof magic) || std::memcmp(magic, kMagic, sizeof magic) != 0)
    throw std::runtime_error("Adam::load: not an optimizer state (bad magic)");
  if (!is.read(reinterpret_cast<char*>(header), sizeof header)) throw std::runtime_error("Adam::load: truncated header");
  if (header[0] != int64_t(sizeof(T)) || header[2] != int64_t(m_.size()) || header[3] != int64_t(vmax_.size()))
    throw std::runtime_error("Adam::load: the state was saved for other parameters or settings");
  std::vector<T> m(m_.size()), v(v_.size()), vmax(vmax_.size());
  is.read(reinterpret_cast<char*>(m.data()), std::streamsize(sizeof(T) * m.size()));
  is.read(reinterpret_cast<char*>(v.data()), std::streamsize(sizeof(T) * v.size()));
  is.read(reinterpret_cast<char*>(vmax.data()), std::streamsize(sizeof(T) * vmax.size()));
  if (!is) throw std::runtime_error("Adam::load: truncated state");
  set_state(long(header[1]), m, v, vmax);
}

template <typename T>
double clip_grad_norm(nn::ParamStore<T>& params, double max_norm) {
  T* g = params.grads();
  const double norm = std::sqrt(nn::det_sum(params.size(), [&](int64_t i) { return double(g[i]) * double(g[i]); }));
  const double coef = max_norm / (norm + 1e-6);
  if (coef < 1.0) {
    const T c = T(coef);
    nn::parallel_for(
        params.size(), [&](int64_t i) { g[i] *= c; }, 1 << 14);
  }
  return norm;
}

template class Adam<float>;
template class Adam<double>;
template double clip_grad_norm<float>(nn::ParamStore<float>&, double);
template double clip_grad_norm<double>(nn::ParamStore<double>&, double);

}  // namespace optim
