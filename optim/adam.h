// optim/adam.h — Adam, AdamW and AMSGrad over a ParamStore, with parameter groups.
//
// The update is PyTorch's (torch.optim.Adam / AdamW), so the first steps match it:
//   g   = grad (+ wd * p for Adam's coupled L2; AdamW instead scales p by 1 - lr * wd)
//   m   = b1 m + (1 - b1) g
//   v   = b2 v + (1 - b2) g^2             (AMSGrad: vmax = max(vmax, v), used below)
//   p  -= lr / (1 - b1^t) * m / (sqrt(v) / sqrt(1 - b2^t) + eps)
// Every parameter belongs to one group (initially group 0, with the config's lr and
// weight decay); groups carry their own lr and weight decay. lr_scale multiplies every
// group's lr (for warm-up and decay schedules).
#pragma once

#include <cmath>
#include <iosfwd>
#include <vector>

#include "nn/params.h"

namespace optim {

struct AdamConfig {
  double lr = 1e-3;
  double beta1 = 0.9;
  double beta2 = 0.999;
  double eps = 1e-8;
  double weight_decay = 0.0;
  bool decoupled = false;  // true: AdamW
  bool amsgrad = false;
};

template <typename T>
class Adam {
 public:
  Adam(nn::ParamStore<T>& params, const AdamConfig& cfg);

  // Moves the given parameters into a new group; returns the group's index.
  int add_group(const std::vector<int>& param_ids, double lr, double weight_decay = 0.0);
  void set_group_lr(int group, double lr) { groups_.at(size_t(group)).lr = lr; }
  double group_lr(int group) const { return groups_.at(size_t(group)).lr; }
  double lr_scale = 1.0;

  void step();  // one update from the gradients in the store
  void zero_grad() { params_.zero_grad(); }
  long steps() const { return t_; }

  // Optimizer state (moments and step count), for checkpoints.
  const std::vector<T>& m() const { return m_; }
  const std::vector<T>& v() const { return v_; }
  const std::vector<T>& vmax() const { return vmax_; }
  void set_state(long steps, const std::vector<T>& m, const std::vector<T>& v, const std::vector<T>& vmax);
  void save(std::ostream& os) const;  // binary, versioned
  void load(std::istream& is);        // throws std::runtime_error on a mismatch or truncation

 private:
  struct Group {
    double lr, weight_decay;
  };
  nn::ParamStore<T>& params_;
  AdamConfig cfg_;
  std::vector<Group> groups_;
  std::vector<int> group_of_;  // per parameter id
  std::vector<T> m_, v_, vmax_;
  long t_ = 0;
};

// The cosine schedule's lr_scale at progress t in [0, 1]: 1 at t = 0, final_share at t = 1,
// 1 throughout when final_share is 1.
inline double cosine_decay(double t, double final_share) {
  return final_share + (1 - final_share) * 0.5 * (1 + std::cos(3.14159265358979323846 * t));
}

// Scales all gradients so that their global L2 norm is at most max_norm (PyTorch's
// clip_grad_norm_: factor max_norm / (norm + 1e-6) when below 1). Returns the norm
// before clipping. The norm is summed deterministically.
template <typename T>
double clip_grad_norm(nn::ParamStore<T>& params, double max_norm);

}  // namespace optim
