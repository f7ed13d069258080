#include "nn/tensor.h"

#include <cstdlib>
#include <new>
#include <stdexcept>

namespace nn {

Shape::Shape(std::initializer_list<int> dims) {
  if (dims.size() > size_t(kMaxDims)) throw std::invalid_argument("Shape: more than 4 dims");
  for (int v : dims) {
    if (v < 0) throw std::invalid_argument("Shape: negative dimension");
    d[ndim++] = v;
  }
}

Shape Shape::of(const int* dims, int n) {
  if (n > kMaxDims || n < 0) throw std::invalid_argument("Shape: more than 4 dims");
  Shape s;
  for (int i = 0; i < n; ++i) {
    if (dims[i] < 0) throw std::invalid_argument("Shape: negative dimension");
    s.d[i] = dims[i];
  }
  s.ndim = n;
  return s;
}

Shape Shape::padded4() const {
  Shape s;
  s.ndim = kMaxDims;
  const int pad = kMaxDims - ndim;
  for (int i = 0; i < kMaxDims; ++i) s.d[i] = i < pad ? 1 : d[i - pad];
  return s;
}

bool Shape::operator==(const Shape& o) const {
  if (ndim != o.ndim) return false;
  for (int i = 0; i < ndim; ++i)
    if (d[i] != o.d[i]) return false;
  return true;
}

std::string Shape::str() const {
  std::string s = "[";
  for (int i = 0; i < ndim; ++i) {
    if (i) s += ", ";
    s += std::to_string(d[i]);
  }
  return s + "]";
}

// ---------------------------------------------------------------------------
// Arena

static constexpr size_t kAlign = 64;

Arena::Arena(size_t initial_bytes) { add_block(initial_bytes); }

Arena::~Arena() {
  for (Block& b : blocks_) std::free(b.base);
}

void Arena::add_block(size_t bytes) {
  bytes = (bytes + kAlign - 1) / kAlign * kAlign;
  if (bytes == 0) bytes = kAlign;
  void* p = std::aligned_alloc(kAlign, bytes);
  if (!p) throw std::bad_alloc();
  blocks_.push_back({static_cast<char*>(p), bytes, 0});
}

void* Arena::alloc_bytes(size_t bytes) {
  bytes = (bytes + kAlign - 1) / kAlign * kAlign;
  if (bytes == 0) bytes = kAlign;
  Block* b = &blocks_.back();
  if (b->used + bytes > b->size) {
    add_block(bytes > b->size ? bytes : b->size);
    b = &blocks_.back();
  }
  void* p = b->base + b->used;
  b->used += bytes;
  const size_t u = used();
  if (u > peak_) peak_ = u;
  return p;
}

size_t Arena::used() const {
  size_t u = 0;
  for (const Block& b : blocks_) u += b.used;
  return u;
}

size_t Arena::capacity() const {
  size_t c = 0;
  for (const Block& b : blocks_) c += b.size;
  return c;
}

void Arena::reset() {
  if (blocks_.size() > 1) {
    const size_t total = capacity();
    for (Block& b : blocks_) std::free(b.base);
    blocks_.clear();
    add_block(total);
  }
  blocks_.back().used = 0;
}

}  // namespace nn
