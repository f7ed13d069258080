// nn/tensor.h — shapes, tensors and the arena they live in.
//
// A Tensor is a plain view: a pointer to contiguous row-major data, an optional
// pointer to a gradient buffer of the same shape, and up to 4 dimensions. It owns
// nothing. Memory comes from an Arena (bump allocator, reset once per training step
// or sampler call) or from a ParamStore (model parameters, see nn/params.h).
//
// The scalar type T is float for models and double for gradient checks; every op is
// instantiated for both.
#pragma once

#include <cstddef>
#include <cstdint>
#include <initializer_list>
#include <string>
#include <vector>

namespace nn {

constexpr int kMaxDims = 4;

struct Shape {
  int ndim = 0;
  int d[kMaxDims] = {1, 1, 1, 1};

  Shape() = default;
  Shape(std::initializer_list<int> dims);
  static Shape of(const int* dims, int ndim);

  int64_t numel() const {
    int64_t n = 1;
    for (int i = 0; i < ndim; ++i) n *= d[i];
    return n;
  }
  // Negative indices count from the back: dim(-1) is the last dimension.
  int dim(int i) const { return d[i < 0 ? i + ndim : i]; }
  int& dim(int i) { return d[i < 0 ? i + ndim : i]; }
  // The shape right-aligned into 4 dims, leading ones padded: {3,5} -> {1,1,3,5}.
  Shape padded4() const;
  bool operator==(const Shape& o) const;
  bool operator!=(const Shape& o) const { return !(*this == o); }
  std::string str() const;  // "[2, 300, 256]"
};

template <typename T>
struct Tensor {
  T* data = nullptr;
  T* grad = nullptr;  // non-null iff this tensor takes part in backward
  Shape shape;

  int64_t numel() const { return shape.numel(); }
  int ndim() const { return shape.ndim; }
  int dim(int i) const { return shape.dim(i); }
  bool requires_grad() const { return grad != nullptr; }
  T& operator[](int64_t i) const { return data[i]; }
  T item() const { return data[0]; }
};

// Bump allocator. Allocation is a pointer increment inside the current block; when a
// block is full a new one is chained (old pointers stay valid). reset() frees
// nothing but rewinds; if more than one block was used, the blocks are merged into
// one block of the total size so that the next step runs without new allocations.
class Arena {
 public:
  explicit Arena(size_t initial_bytes = size_t(16) << 20);
  ~Arena();
  Arena(const Arena&) = delete;
  Arena& operator=(const Arena&) = delete;

  void* alloc_bytes(size_t bytes);  // 64-byte aligned, uninitialised
  template <typename T>
  T* alloc(int64_t n) {
    return static_cast<T*>(alloc_bytes(sizeof(T) * size_t(n)));
  }
  void reset();
  // A position to come back to: rewind(m) hands the memory allocated since mark() out
  // again (every tensor allocated since then must be dead). Where a new block was added
  // since the mark, rewind keeps it (reclaimed at the next reset()).
  struct Mark {
    size_t block = 0, used = 0;
  };
  Mark mark() const { return {blocks_.size() - 1, blocks_.back().used}; }
  void rewind(const Mark& m) {
    if (m.block == blocks_.size() - 1 && m.used <= blocks_.back().used) blocks_.back().used = m.used;
  }
  size_t used() const;      // bytes handed out since the last reset
  size_t capacity() const;  // bytes held
  size_t peak() const { return peak_; }

 private:
  struct Block {
    char* base;
    size_t size;
    size_t used;
  };
  std::vector<Block> blocks_;
  size_t peak_ = 0;
  void add_block(size_t bytes);
};

}  // namespace nn
