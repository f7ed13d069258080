// nn/params.h — model parameters in one flat buffer.
//
// Parameters are declared first (add), then allocated once (allocate): values and
// gradients are each one contiguous array, so the optimizer is one flat loop, a
// checkpoint is one write, and zero_grad is one memset (llm.c's layout).
#pragma once

#include <string>
#include <vector>

#include "nn/tensor.h"

namespace nn {

template <typename T>
class ParamStore {
 public:
  struct Entry {
    std::string name;
    Shape shape;
    int64_t offset;  // into values() / grads()
  };

  // Declares a parameter; returns its id. Only before allocate().
  int add(const std::string& name, const Shape& shape);
  // Allocates zeroed values and gradients for everything declared.
  void allocate();
  bool allocated() const { return allocated_; }

  // A view of parameter `id` (data and gradient).
  Tensor<T> get(int id) const;
  Tensor<T> get(const std::string& name) const;  // throws if unknown
  int find(const std::string& name) const;       // -1 if unknown

  int count() const { return int(entries_.size()); }
  const Entry& entry(int id) const { return entries_[size_t(id)]; }
  int64_t size() const { return total_; }  // number of scalars
  T* values() { return values_.data(); }
  const T* values() const { return values_.data(); }
  T* grads() { return grads_.data(); }
  const T* grads() const { return grads_.data(); }
  void zero_grad();

 private:
  std::vector<Entry> entries_;
  std::vector<T> values_, grads_;
  int64_t total_ = 0;
  bool allocated_ = false;
};

}  // namespace nn
