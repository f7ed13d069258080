#include "nn/params.h"

#include <algorithm>
#include <stdexcept>

namespace nn {

template <typename T>
int ParamStore<T>::add(const std::string& name, const Shape& shape) {
  if (allocated_) throw std::logic_error("ParamStore: add(\"" + name + "\") after allocate()");
  if (find(name) >= 0) throw std::invalid_argument("ParamStore: duplicate parameter \"" + name + "\"");
  entries_.push_back({name, shape, total_});
  total_ += shape.numel();
  return int(entries_.size()) - 1;
}

template <typename T>
void ParamStore<T>::allocate() {
  values_.assign(size_t(total_), T(0));
  grads_.assign(size_t(total_), T(0));
  allocated_ = true;
}

template <typename T>
Tensor<T> ParamStore<T>::get(int id) const {
  if (!allocated_) throw std::logic_error("ParamStore: get() before allocate()");
  const Entry& e = entries_.at(size_t(id));
  Tensor<T> t;
  t.shape = e.shape;
  // The store owns the buffers; views hand out mutable pointers by design.
  t.data = const_cast<T*>(values_.data()) + e.offset;
  t.grad = const_cast<T*>(grads_.data()) + e.offset;
  return t;
}

template <typename T>
Tensor<T> ParamStore<T>::get(const std::string& name) const {
  const int id = find(name);
  if (id < 0) throw std::invalid_argument("ParamStore: unknown parameter \"" + name + "\"");
  return get(id);
}

template <typename T>
int ParamStore<T>::find(const std::string& name) const {
  for (size_t i = 0; i < entries_.size(); ++i)
    if (entries_[i].name == name) return int(i);
  return -1;
}

template <typename T>
void ParamStore<T>::zero_grad() {
  std::fill(grads_.begin(), grads_.end(), T(0));
}

template class ParamStore<float>;
template class ParamStore<double>;

}  // namespace nn
