#include "nn/io/inflate.h"

#include <cstring>

#include "nn/io/io.h"

namespace nn {

namespace {

struct Bits {
  const uint8_t* p;
  size_t n, pos = 0;  // pos: next byte
  uint32_t buf = 0;
  int count = 0;
  const std::string* source;

  [[noreturn]] void fail(const char* what) const { throw IoError(*source + ": corrupt deflate data: " + what); }
  uint32_t get(int need) {  // need <= 24
    while (count < need) {
      if (pos >= n) fail("unexpected end of data");
      buf |= uint32_t(p[pos++]) << count;
      count += 8;
    }
    const uint32_t v = buf & ((1u << need) - 1);
    buf >>= need;
    count -= need;
    return v;
  }
  void align() {
    buf = 0;
    count = 0;
  }
};

// A canonical Huffman code as counts per length and symbols in code order.
struct Huffman {
  uint16_t count[16];
  uint16_t symbol[320];
  // Returns false when the lengths over-subscribe the code (incomplete codes are valid).
  bool build(const uint8_t* lengths, int n) {
    std::memset(count, 0, sizeof count);
    for (int s = 0; s < n; ++s) ++count[lengths[s]];
    count[0] = 0;
    int left = 1;
    for (int len = 1; len < 16; ++len) {
      left = 2 * left - count[len];
      if (left < 0) return false;
    }
    uint16_t offs[16];
    offs[1] = 0;
    for (int len = 1; len < 15; ++len) offs[len + 1] = uint16_t(offs[len] + count[len]);
    for (int s = 0; s < n; ++s)
      if (lengths[s]) symbol[offs[lengths[s]]++] = uint16_t(s);
    return true;
  }
  int decode(Bits& b) const {
    int code = 0, first = 0, index = 0;
    for (int len = 1; len < 16; ++len) {
      code |= int(b.get(1));
      const int c = count[len];
      if (code - first < c) return symbol[index + code - first];
      index += c;
      first = (first + c) << 1;
      code <<= 1;
    }
    b.fail("invalid Huffman code");
  }
};

const uint16_t kLenBase[29] = {3,  4,  5,  6,  7,  8,  9,  10, 11,  13,  15,  17,  19,  23, 27,
                               31, 35, 43, 51, 59, 67, 83, 99, 115, 131, 163, 195, 227, 258};
const uint8_t kLenExtra[29] = {0, 0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1, 2, 2, 2, 2, 3, 3, 3, 3, 4, 4, 4, 4, 5, 5, 5, 5, 0};
const uint16_t kDistBase[30] = {1,   2,   3,   4,   5,   7,    9,    13,   17,   25,   33,   49,   65,    97,    129,
                                193, 257, 385, 513, 769, 1025, 1537, 2049, 3073, 4097, 6145, 8193, 12289, 16385, 24577};
const uint8_t kDistExtra[30] = {0, 0, 0, 0, 1, 1, 2, 2, 3, 3, 4, 4, 5, 5, 6, 6, 7, 7, 8, 8, 9, 9, 10, 10, 11, 11, 12, 12, 13, 13};

void codes(Bits& b, std::string& out, const Huffman& lit, const Huffman& dist, size_t max_size) {
  for (;;) {
    if (out.size() > max_size) b.fail("output larger than expected");
    const int s = lit.decode(b);
    if (s < 256) {
      out += char(s);
    } else if (s == 256) {
      return;
    } else {
      if (s > 285) b.fail("bad length symbol");
      const size_t len = kLenBase[s - 257] + b.get(kLenExtra[s - 257]);
      const int ds = dist.decode(b);
      if (ds > 29) b.fail("bad distance symbol");
      const size_t d = kDistBase[ds] + b.get(kDistExtra[ds]);
      if (d > out.size()) b.fail("distance beyond the start of the output");
      const size_t from = out.size() - d;
      for (size_t k = 0; k < len; ++k) out += out[from + k];  // may overlap: byte by byte
    }
  }
}

}  // namespace

std::string inflate_raw(const uint8_t* data, size_t n, size_t size_hint, const std::string& source, size_t* consumed, size_t max_size) {
  Bits b{data, n, 0, 0, 0, &source};
  std::string out;
  out.reserve(size_hint);
  int last = 0;
  while (!last) {
    last = int(b.get(1));
    const int type = int(b.get(2));
    if (type == 0) {
      b.align();
      if (b.pos + 4 > n) b.fail("truncated stored block");
      const unsigned len = data[b.pos] | (data[b.pos + 1] << 8), nlen = data[b.pos + 2] | (data[b.pos + 3] << 8);
      b.pos += 4;
      if ((len ^ 0xFFFFu) != nlen) b.fail("stored block length check");
      if (b.pos + len > n) b.fail("truncated stored block");
      out.append(reinterpret_cast<const char*>(data + b.pos), len);
      b.pos += len;
      if (out.size() > max_size) b.fail("output larger than expected");
    } else if (type == 1) {
      static Huffman lit, dist;
      static const bool ready = [] {
        uint8_t l[288];
        for (int i = 0; i < 288; ++i) l[i] = i < 144 ? 8 : i < 256 ? 9 : i < 280 ? 7 : 8;
        lit.build(l, 288);
        uint8_t d[30];
        std::memset(d, 5, sizeof d);
        dist.build(d, 30);
        return true;
      }();
      (void)ready;
      codes(b, out, lit, dist, max_size);
    } else if (type == 2) {
      const int nlen = int(b.get(5)) + 257, ndist = int(b.get(5)) + 1, ncode = int(b.get(4)) + 4;
      if (nlen > 286 || ndist > 30) b.fail("bad code counts");
      static const uint8_t order[19] = {16, 17, 18, 0, 8, 7, 9, 6, 10, 5, 11, 4, 12, 3, 13, 2, 14, 1, 15};
      uint8_t lengths[320] = {0};
      for (int i = 0; i < ncode; ++i) lengths[order[i]] = uint8_t(b.get(3));
      Huffman lencode;
      if (!lencode.build(lengths, 19)) b.fail("bad code-length code");
      int i = 0;
      std::memset(lengths, 0, sizeof lengths);
      while (i < nlen + ndist) {
        const int s = lencode.decode(b);
        if (s < 16) {
          lengths[i++] = uint8_t(s);
          continue;
        }
        int rep, val = 0;
        if (s == 16) {
          if (i == 0) b.fail("repeat with no previous length");
          val = lengths[i - 1];
          rep = 3 + int(b.get(2));
        } else if (s == 17) {
          rep = 3 + int(b.get(3));
        } else {
          rep = 11 + int(b.get(7));
        }
        if (i + rep > nlen + ndist) b.fail("too many code lengths");
        while (rep--) lengths[i++] = uint8_t(val);
      }
      if (lengths[256] == 0) b.fail("no end-of-block code");
      Huffman lit, dist;
      if (!lit.build(lengths, nlen) || !dist.build(lengths + nlen, ndist)) b.fail("over-subscribed code");
      codes(b, out, lit, dist, max_size);
    } else {
      b.fail("invalid block type");
    }
  }
  if (consumed) *consumed = b.pos;
  return out;
}

}  // namespace nn
