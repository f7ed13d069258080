#include "nn/io/npz.h"

#include <array>
#include <climits>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <new>
#include <stdexcept>
#include <type_traits>

#include <stb_image.h>

#include "nn/io/inflate.h"
#include "nn/io/io.h"

// stb_image_write.h declares its zlib compressor only inside its implementation
// section (compiled once, in nn/io/stb_impl.cpp, with C linkage). It returns a zlib
// stream (2-byte header, deflate data, 4-byte Adler-32) allocated with malloc.
extern "C" unsigned char* stbi_zlib_compress(unsigned char* data, int data_len, int* out_len, int quality);

// Elements are copied with memcpy, so values are little-endian only on such hosts
// (x86-64 and aarch64, the targets the Makefile knows).
static_assert(__BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__, "npz: little-endian hosts only");

namespace npz {

namespace {

constexpr uint32_t kLocalSig = 0x04034b50, kCentralSig = 0x02014b50, kEndSig = 0x06054b50;
constexpr uint32_t kZip64EndSig = 0x06064b50, kZip64LocatorSig = 0x07064b50;
constexpr uint32_t kMax32 = 0xFFFFFFFFu;  // a 32-bit field holding this is in the ZIP64 extra
constexpr uint16_t kMax16 = 0xFFFF;
constexpr size_t kEndSize = 22, kZip64EndSize = 56, kZip64LocatorSize = 20;
constexpr size_t kCentralSize = 46, kLocalSize = 30;
constexpr uint16_t kDosDate1980 = (0 << 9) | (1 << 5) | 1;  // 1980-01-01: fixed, so output is reproducible

uint64_t get_le(const char* p, int n) {
  uint64_t v = 0;
  for (int i = n - 1; i >= 0; --i) v = (v << 8) | static_cast<unsigned char>(p[i]);
  return v;
}

void put_le(std::string& out, uint64_t v, int n) {
  for (int i = 0; i < n; ++i) out += char((v >> (8 * i)) & 0xFF);
}

uint32_t crc32(const char* p, size_t n) { return nn::crc32(p, n); }

std::string hex32(uint32_t v) {
  char buf[16];
  std::snprintf(buf, sizeof buf, "0x%08x", v);
  return buf;
}

// Header text for an error message: non-printable bytes escaped, long text cut.
std::string printable(const std::string& s) {
  std::string r;
  for (size_t i = 0; i < s.size() && i < 200; ++i) {
    const unsigned char c = static_cast<unsigned char>(s[i]);
    if (c >= 0x20 && c < 0x7F) {
      r += char(c);
    } else {
      char buf[8];
      std::snprintf(buf, sizeof buf, "\\x%02x", c);
      r += buf;
    }
  }
  if (s.size() > 200) r += "...";
  return r;
}

std::string shape_repr(const std::vector<int64_t>& shape) {  // Python's repr of the tuple
  std::string r = "(";
  for (size_t i = 0; i < shape.size(); ++i) r += (i ? ", " : "") + std::to_string(shape[i]);
  return r + (shape.size() == 1 ? ",)" : ")");
}

// Bytes the shape needs, saturating at UINT64_MAX; throws for a negative dimension.
uint64_t bytes_needed(const std::vector<int64_t>& shape, size_t item) {
  for (int64_t d : shape)
    if (d < 0) throw std::invalid_argument("npz: negative dimension in shape " + shape_repr(shape));
  for (int64_t d : shape)
    if (d == 0) return 0;
  uint64_t n = item;
  for (int64_t d : shape) {
    if (uint64_t(d) > UINT64_MAX / n) return UINT64_MAX;
    n *= uint64_t(d);
  }
  return n;
}

void check_consistent(const Array& a, const std::string& who) {
  const uint64_t need = bytes_needed(a.shape, item_size(a.dtype));
  if (need != a.data.size())
    throw std::invalid_argument(who + ": array of shape " + shape_repr(a.shape) + " and dtype " + descr(a.dtype) + " needs " +
                                std::to_string(need) + " bytes, has " + std::to_string(a.data.size()));
}

struct DTypeName {
  DType type;
  const char* code;  // descr without its byte-order character
};
constexpr DTypeName kDTypes[] = {{DType::f4, "f4"}, {DType::f8, "f8"}, {DType::i1, "i1"}, {DType::i2, "i2"},
                                 {DType::i4, "i4"}, {DType::i8, "i8"}, {DType::u1, "u1"}, {DType::u2, "u2"},
                                 {DType::u4, "u4"}, {DType::u8, "u8"}, {DType::b1, "b1"}};

// An array this reader cannot represent (a dtype it does not know, pickled objects,
// Fortran order, big-endian): the file is sound, so an .npz keeps its other arrays.
struct Unsupported : nn::IoError {
  using nn::IoError::IoError;
};

// ---- .npy header: the Python dict literal numpy writes ----

struct Header {
  std::string descr;
  bool fortran_order = false;
  std::vector<int64_t> shape;
};

struct HeaderParser {
  const std::string& s;
  const std::string& source;
  size_t i = 0;

  [[noreturn]] void fail(const std::string& what) const {
    throw nn::IoError(source + ": malformed npy header (" + what + " at character " + std::to_string(i) + "): " + printable(s));
  }
  void skip_ws() {
    while (i < s.size() && (s[i] == ' ' || s[i] == '\t' || s[i] == '\n' || s[i] == '\r')) ++i;
  }
  bool eat(char c) {
    skip_ws();
    if (i < s.size() && s[i] == c) {
      ++i;
      return true;
    }
    return false;
  }
  void expect(char c, const char* what) {
    if (!eat(c)) fail(std::string("expected ") + what);
  }
  std::string quoted() {
    skip_ws();
    if (i >= s.size() || (s[i] != '\'' && s[i] != '"')) fail("expected a quoted string");
    const char q = s[i++];
    const size_t begin = i;
    while (i < s.size() && s[i] != q) {
      if (s[i] == '\\') fail("escape sequences are not supported");
      ++i;
    }
    if (i >= s.size()) fail("unterminated string");
    return s.substr(begin, i++ - begin);
  }
  bool boolean() {
    skip_ws();
    if (s.compare(i, 4, "True") == 0) {
      i += 4;
      return true;
    }
    if (s.compare(i, 5, "False") == 0) {
      i += 5;
      return false;
    }
    fail("expected True or False");
  }
  int64_t dimension() {
    skip_ws();
    const size_t begin = i;
    int64_t v = 0;
    while (i < s.size() && s[i] >= '0' && s[i] <= '9') {
      if (i - begin == 18) fail("dimension too large");
      v = v * 10 + (s[i++] - '0');
    }
    if (i == begin) fail("expected a non-negative integer dimension");
    if (i < s.size() && s[i] == 'L') ++i;  // Python 2's long literal, in old files
    return v;
  }
  std::vector<int64_t> tuple() {
    expect('(', "'(' to start the shape");
    std::vector<int64_t> dims;
    bool comma = false;
    while (!eat(')')) {
      if (!dims.empty() && !comma) fail("expected ',' or ')' in the shape");
      dims.push_back(dimension());
      comma = eat(',');
    }
    if (dims.size() == 1 && !comma) fail("a one-dimensional shape needs a trailing comma, (N,)");
    return dims;
  }

  Header parse() {
    Header h;
    bool have_descr = false, have_order = false, have_shape = false;
    auto once = [&](bool& seen, const std::string& key) {
      if (seen) fail("duplicate key '" + key + "'");
      seen = true;
    };
    expect('{', "'{'");
    while (!eat('}')) {
      const std::string key = quoted();
      expect(':', "':' after the key");
      if (key == "descr") {
        once(have_descr, key);
        skip_ws();
        if (i < s.size() && s[i] == '[')
          throw Unsupported(source + ": structured dtypes (a list of fields) are not supported: " + printable(s));
        h.descr = quoted();
      } else if (key == "fortran_order") {
        once(have_order, key);
        h.fortran_order = boolean();
      } else if (key == "shape") {
        once(have_shape, key);
        h.shape = tuple();
      } else {
        fail("unexpected key '" + printable(key) + "'");
      }
      if (!eat(',')) {
        expect('}', "',' or '}'");
        break;
      }
    }
    skip_ws();
    if (i != s.size()) fail("unexpected text after the dict");
    if (!have_descr) fail("missing key 'descr'");
    if (!have_order) fail("missing key 'fortran_order'");
    if (!have_shape) fail("missing key 'shape'");
    return h;
  }
};

DType parse_descr(const std::string& d, const std::string& source) {
  const char order = d.empty() ? '\0' : d[0];
  const bool has_order = order == '<' || order == '>' || order == '|' || order == '=';
  const std::string code = has_order ? d.substr(1) : d;
  if (!code.empty() && code[0] == 'O')
    throw Unsupported(source + ": object arrays ('" + printable(d) + "', pickled Python objects) are not supported");
  for (const DTypeName& t : kDTypes) {
    if (code != t.code) continue;
    if (order == '>' && item_size(t.type) > 1)
      throw Unsupported(source + ": big-endian dtype '" + printable(d) + "' is not supported (save with a '<' dtype)");
    return t.type;
  }
  throw Unsupported(source + ": unsupported dtype '" + printable(d) + "' (supported: f4 f8 i1 i2 i4 i8 u1 u2 u4 u8 b1, little-endian)");
}

Array parse_npy_bytes(const char* p, size_t n, const std::string& source) {
  auto fail = [&](const std::string& what) { return nn::IoError(source + ": " + what); };
  if (n < 6 || std::memcmp(p, "\x93NUMPY", 6) != 0) throw fail("not an npy array (bad magic, expected \"\\x93NUMPY\")");
  if (n < 8) throw fail("truncated: the file ends inside the npy version");
  const int major = static_cast<unsigned char>(p[6]), minor = static_cast<unsigned char>(p[7]);
  int len_bytes = 0;  // 1.0: 2-byte header length; 2.0 and 3.0 (UTF-8 header): 4-byte
  if (major == 1 && minor == 0)
    len_bytes = 2;
  else if ((major == 2 || major == 3) && minor == 0)
    len_bytes = 4;
  else
    throw fail("unsupported npy format version " + std::to_string(major) + "." + std::to_string(minor));
  const size_t prefix = 8 + size_t(len_bytes);
  if (n < prefix) throw fail("truncated: the file ends inside the npy header length");
  const uint64_t hlen = get_le(p + 8, len_bytes);
  if (hlen > n - prefix)
    throw fail("truncated: the npy header is " + std::to_string(hlen) + " bytes, only " + std::to_string(n - prefix) + " follow");
  const std::string text(p + prefix, size_t(hlen));
  const Header h = HeaderParser{text, source}.parse();
  Array a;
  a.dtype = parse_descr(h.descr, source);
  if (h.fortran_order) throw Unsupported(source + ": Fortran-order arrays are not supported (save np.ascontiguousarray(a) instead)");
  a.shape = h.shape;
  const uint64_t need = bytes_needed(a.shape, item_size(a.dtype));
  const size_t have = n - prefix - size_t(hlen);
  const std::string what = "shape " + shape_repr(a.shape) + " of '" + h.descr + "'";
  if (need == UINT64_MAX) throw fail(what + " is impossibly large (truncated or corrupt)");
  if (have < need) throw fail("truncated: " + what + " needs " + std::to_string(need) + " bytes of data, found " + std::to_string(have));
  if (have > need) throw fail(std::to_string(have - need) + " bytes after the data " + what + " needs (not an npy array?)");
  const unsigned char* data = reinterpret_cast<const unsigned char*>(p + prefix + hlen);
  a.data.assign(data, data + need);
  return a;
}

// Calls f(i, value) for every element, value in its C++ type (bools as 0 / 1).
template <typename F>
void for_each_element(const Array& a, F&& f) {
  const uint8_t* p = a.data.data();
  auto run = [&](auto zero) {
    using T = decltype(zero);
    const size_t n = a.data.size() / sizeof(T);
    for (size_t i = 0; i < n; ++i) {
      T v;
      std::memcpy(&v, p + i * sizeof(T), sizeof(T));
      f(i, v);
    }
  };
  switch (a.dtype) {
    case DType::f4: run(float()); break;
    case DType::f8: run(double()); break;
    case DType::i1: run(int8_t()); break;
    case DType::i2: run(int16_t()); break;
    case DType::i4: run(int32_t()); break;
    case DType::i8: run(int64_t()); break;
    case DType::u1: run(uint8_t()); break;
    case DType::u2: run(uint16_t()); break;
    case DType::u4: run(uint32_t()); break;
    case DType::u8: run(uint64_t()); break;
    case DType::b1:
      for (size_t i = 0; i < a.data.size(); ++i) f(i, uint8_t(p[i] != 0));
      break;
  }
}

// The elements as Out; cast(i, value) converts one.
template <typename Out, typename Cast>
std::vector<Out> convert(const Array& a, Cast cast) {
  check_consistent(a, "npz: conversion");
  std::vector<Out> out(a.data.size() / item_size(a.dtype));
  for_each_element(a, [&](size_t i, auto v) { out[i] = cast(i, v); });
  return out;
}

template <typename T>
Array make(DType t, std::vector<int64_t> shape, const std::vector<T>& values) {
  Array a;
  a.dtype = t;
  a.shape = std::move(shape);
  const uint64_t need = bytes_needed(a.shape, sizeof(T));
  if (need != values.size() * sizeof(T))
    throw std::invalid_argument("npz: shape " + shape_repr(a.shape) + " needs " + std::to_string(need / sizeof(T)) + " values, got " +
                                std::to_string(values.size()));
  a.data.resize(need);
  if (need) std::memcpy(a.data.data(), values.data(), need);
  return a;
}

// Raw deflate (no zlib header or trailer) of `in`, which must be under 2 GiB.
std::string deflate_raw(const std::string& in) {
  int len = 0;
  unsigned char* z = stbi_zlib_compress(reinterpret_cast<unsigned char*>(const_cast<char*>(in.data())), int(in.size()), &len, 8);
  if (!z) throw std::bad_alloc();
  const std::string raw = len >= 6 ? std::string(reinterpret_cast<char*>(z) + 2, size_t(len) - 6) : std::string();
  std::free(z);
  return raw;
}

}  // namespace

size_t item_size(DType t) {
  switch (t) {
    case DType::f8:
    case DType::i8:
    case DType::u8: return 8;
    case DType::f4:
    case DType::i4:
    case DType::u4: return 4;
    case DType::i2:
    case DType::u2: return 2;
    case DType::i1:
    case DType::u1:
    case DType::b1: return 1;
  }
  return 1;
}

std::string descr(DType t) {
  for (const DTypeName& d : kDTypes)
    if (d.type == t) return (item_size(t) == 1 ? "|" : "<") + std::string(d.code);
  return "?";
}

int64_t Array::numel() const {
  int64_t n = 1;
  for (int64_t d : shape) n *= d;
  return n;
}

std::vector<double> Array::to_f64() const {
  return convert<double>(*this, [](size_t, auto v) { return double(v); });
}

std::vector<float> Array::to_f32() const {
  return convert<float>(*this, [](size_t, auto v) { return float(v); });
}

std::vector<int64_t> Array::to_i64() const {
  return convert<int64_t>(*this, [&](size_t i, auto v) {
    using T = decltype(v);
    if constexpr (std::is_floating_point_v<T>) {
      // [-2^63, 2^63) holds exactly the doubles that fit in int64.
      if (!(v == std::trunc(v) && v >= -9223372036854775808.0 && v < 9223372036854775808.0))
        throw nn::IoError("npz: element " + std::to_string(i) + " of a '" + descr(dtype) + "' array is " + std::to_string(v) +
                          ", not an int64");
    } else if constexpr (std::is_same_v<T, uint64_t>) {
      if (v > uint64_t(INT64_MAX))
        throw nn::IoError("npz: element " + std::to_string(i) + " of a '<u8' array is " + std::to_string(v) + ", above the int64 range");
    }
    return int64_t(v);
  });
}

Array Array::from_f32(std::vector<int64_t> shape, const std::vector<float>& v) { return make(DType::f4, std::move(shape), v); }
Array Array::from_f64(std::vector<int64_t> shape, const std::vector<double>& v) { return make(DType::f8, std::move(shape), v); }
Array Array::from_i32(std::vector<int64_t> shape, const std::vector<int32_t>& v) { return make(DType::i4, std::move(shape), v); }
Array Array::from_i64(std::vector<int64_t> shape, const std::vector<int64_t>& v) { return make(DType::i8, std::move(shape), v); }
Array Array::from_u8(std::vector<int64_t> shape, const std::vector<uint8_t>& v) { return make(DType::u1, std::move(shape), v); }
Array Array::from_bool(std::vector<int64_t> shape, const std::vector<bool>& v) {
  return make(DType::b1, std::move(shape), std::vector<uint8_t>(v.begin(), v.end()));
}

Array parse_npy(const std::string& bytes, const std::string& source) { return parse_npy_bytes(bytes.data(), bytes.size(), source); }

std::string write_npy(const Array& a) {
  check_consistent(a, "npz::write_npy");
  const std::string dict = "{'descr': '" + descr(a.dtype) + "', 'fortran_order': False, 'shape': " + shape_repr(a.shape) + ", }";
  // Spaces and a final '\n' make magic + version + length + header a multiple of 64,
  // so the data is aligned (numpy's ARRAY_ALIGN).
  auto padded_length = [&](size_t prefix) { return dict.size() + 1 + (64 - (prefix + dict.size() + 1) % 64) % 64; };
  int len_bytes = 2;
  size_t hlen = padded_length(10);
  if (hlen > 0xFFFF) {
    len_bytes = 4;
    hlen = padded_length(12);
  }
  std::string out = "\x93NUMPY";
  out.reserve(8 + size_t(len_bytes) + hlen + a.data.size());
  out += char(len_bytes == 2 ? 1 : 2);
  out += char(0);
  put_le(out, hlen, len_bytes);
  out += dict;
  out.append(hlen - dict.size() - 1, ' ');
  out += '\n';
  out.append(reinterpret_cast<const char*>(a.data.data()), a.data.size());
  return out;
}

namespace {

// The central directory's place and entry count, from the end-of-central-directory record
// (or its ZIP64 version), checked against the file's size.
struct Directory {
  uint64_t count, size, offset;
};

Directory find_directory(const char* b, size_t n, const std::string& source) {
  auto fail = [&](const std::string& what) { return nn::IoError(source + ": " + what); };
  // The end-of-central-directory record: the last 22 bytes, or earlier when an archive
  // comment (up to 65535 bytes) follows it; its comment length must reach the end.
  size_t end = SIZE_MAX;
  if (n >= kEndSize) {
    const size_t lowest = n - kEndSize > 0xFFFF ? n - kEndSize - 0xFFFF : 0;
    for (size_t p = n - kEndSize + 1; p-- > lowest;)
      if (get_le(b + p, 4) == kEndSig && p + kEndSize + get_le(b + p + 20, 2) == n) {
        end = p;
        break;
      }
  }
  if (end == SIZE_MAX) throw fail("not a ZIP archive (no end-of-central-directory record; truncated?)");
  uint64_t disk = get_le(b + end + 4, 2), cd_disk = get_le(b + end + 6, 2);
  uint64_t count_here = get_le(b + end + 8, 2), count = get_le(b + end + 10, 2);
  uint64_t cd_size = get_le(b + end + 12, 4), cd_offset = get_le(b + end + 16, 4);
  size_t cd_limit = end;  // the central directory ends before this
  if (end >= kZip64LocatorSize && get_le(b + end - kZip64LocatorSize, 4) == kZip64LocatorSig) {
    const char* loc = b + end - kZip64LocatorSize;
    const uint64_t z_disk = get_le(loc + 4, 4), z_offset = get_le(loc + 8, 8), disks = get_le(loc + 16, 4);
    const size_t loc_at = end - kZip64LocatorSize;
    if (z_offset > loc_at || loc_at - z_offset < kZip64EndSize)
      throw fail("the ZIP64 end-of-central-directory record lies outside the file (truncated?)");
    const char* z = b + z_offset;
    if (get_le(z, 4) != kZip64EndSig) throw fail("bad ZIP64 end-of-central-directory signature");
    if (z_disk != 0 || disks > 1) throw fail("multi-disk ZIP archives are not supported");
    disk = get_le(z + 16, 4);
    cd_disk = get_le(z + 20, 4);
    count_here = get_le(z + 24, 8);
    count = get_le(z + 32, 8);
    cd_size = get_le(z + 40, 8);
    cd_offset = get_le(z + 48, 8);
    cd_limit = size_t(z_offset);
  }
  if (disk != 0 || cd_disk != 0 || count_here != count) throw fail("multi-disk ZIP archives are not supported");
  if (cd_offset > cd_limit || cd_size > cd_limit - cd_offset) throw fail("the central directory lies outside the file (truncated?)");
  if (count > cd_size / kCentralSize)
    throw fail("the central directory claims " + std::to_string(count) + " entries in " + std::to_string(cd_size) + " bytes");
  return Directory{count, cd_size, cd_offset};
}

// The central directory's entries, their 64-bit sizes and offsets read from ZIP64 extra fields.
struct Entry {
  std::string name;
  uint64_t flags, method, crc, csize, usize, offset;
};

std::vector<Entry> read_directory(const char* b, const Directory& d, const std::string& source) {
  auto fail = [&](const std::string& what) { return nn::IoError(source + ": " + what); };
  const uint64_t count = d.count, cd_size = d.size, cd_offset = d.offset;
  std::vector<Entry> entries;
  size_t p = size_t(cd_offset);
  const size_t cd_end = size_t(cd_offset + cd_size);
  for (uint64_t k = 0; k < count; ++k) {
    const std::string which = "central directory entry " + std::to_string(k);
    if (cd_end - p < kCentralSize) throw fail(which + " is truncated");
    const char* c = b + p;
    if (get_le(c, 4) != kCentralSig) throw fail("bad signature in " + which);
    Entry e;
    e.flags = get_le(c + 8, 2);
    e.method = get_le(c + 10, 2);
    e.crc = get_le(c + 16, 4);
    e.csize = get_le(c + 20, 4);
    e.usize = get_le(c + 24, 4);
    const size_t name_len = get_le(c + 28, 2), extra_len = get_le(c + 30, 2), comment_len = get_le(c + 32, 2);
    uint64_t disk_start = get_le(c + 34, 2);
    e.offset = get_le(c + 42, 4);
    if (cd_end - p - kCentralSize < name_len + extra_len + comment_len) throw fail(which + " is truncated");
    e.name.assign(c + kCentralSize, name_len);
    // Extra fields: (id, size, data)*. ZIP64 (id 1) holds, in this order, the 64-bit
    // values of the fields above that read 0xFFFFFFFF (0xFFFF for the disk).
    size_t x = p + kCentralSize + name_len;
    const size_t x_end = x + extra_len;
    while (x_end - x >= 4) {
      const uint64_t id = get_le(b + x, 2), size = get_le(b + x + 2, 2);
      x += 4;
      if (size > x_end - x) throw fail("entry \"" + printable(e.name) + "\": malformed extra field");
      if (id == 1) {
        size_t q = x;
        auto take = [&](uint64_t& field, uint64_t marker, int width) {
          if (field != marker) return;
          if (x + size - q < size_t(width)) throw fail("entry \"" + printable(e.name) + "\": ZIP64 extra field is too short");
          field = get_le(b + q, width);
          q += size_t(width);
        };
        take(e.usize, kMax32, 8);
        take(e.csize, kMax32, 8);
        take(e.offset, kMax32, 8);
        take(disk_start, kMax16, 4);
      }
      x += size;
    }
    if (disk_start != 0) throw fail("multi-disk ZIP archives are not supported");
    p = x_end + comment_len;
    entries.push_back(e);
  }
  return entries;
}

}  // namespace

NpzFile NpzFile::load(const std::string& path) { return from_bytes(nn::read_file(path), path); }

NpzFile NpzFile::from_bytes(const std::string& bytes, const std::string& source) {
  const char* b = bytes.data();
  const Directory dir = find_directory(b, bytes.size(), source);
  const uint64_t cd_offset = dir.offset;
  const std::vector<Entry> entries = read_directory(b, dir, source);

  NpzFile f;
  f.source_ = source;
  std::string inflated;
  for (const Entry& e : entries) {
    if (!e.name.empty() && e.name.back() == '/' && e.usize == 0) continue;  // a folder
    const bool npy = e.name.size() >= 4 && e.name.compare(e.name.size() - 4, 4, ".npy") == 0;
    const std::string key = npy ? e.name.substr(0, e.name.size() - 4) : e.name;
    const std::string entry = source + ": entry \"" + printable(key) + "\"";
    auto bad = [&](const std::string& what) { return nn::IoError(entry + ": " + what); };
    if (e.flags & 1) throw bad("encrypted entries are not supported");
    if (e.offset > cd_offset || cd_offset - e.offset < kLocalSize) throw bad("local header lies outside the file (truncated?)");
    const char* local = b + e.offset;
    if (get_le(local, 4) != kLocalSig) throw bad("bad local header signature");
    // Sizes come from the central directory: numpy's local headers may say 0xFFFFFFFF.
    const uint64_t name_len = get_le(local + 26, 2), extra_len = get_le(local + 28, 2);
    if (cd_offset - e.offset - kLocalSize < name_len + extra_len) throw bad("local header is truncated");
    if (std::string(local + kLocalSize, name_len) != e.name) throw bad("local header names a different entry");
    const uint64_t data_at = e.offset + kLocalSize + name_len + extra_len;
    if (e.csize > cd_offset - data_at) throw bad("data extends past the central directory (truncated?)");
    const char* data = b + data_at;
    size_t size = size_t(e.csize);
    if (e.method == 0) {
      if (e.csize != e.usize)
        throw bad("stored entry has compressed size " + std::to_string(e.csize) + " but size " + std::to_string(e.usize));
    } else if (e.method == 8) {
      // Deflate cannot expand more than 1032:1, so a bigger claim is corrupt; refuse it
      // before allocating.
      if (e.usize / 1032 > e.csize)
        throw bad("claims " + std::to_string(e.usize) + " bytes from " + std::to_string(e.csize) + " deflated (corrupt)");
      if (e.usize > uint64_t(INT_MAX) || e.csize > uint64_t(INT_MAX) - 8) throw bad("deflated entries over 2 GiB are not supported");
      inflated = nn::inflate_raw(reinterpret_cast<const uint8_t*>(data), size_t(e.csize), size_t(e.usize), entry, nullptr, size_t(e.usize));
      if (uint64_t(inflated.size()) != e.usize)
        throw bad("inflates to " + std::to_string(inflated.size()) + " bytes, the directory says " + std::to_string(e.usize));
      data = inflated.data();
      size = inflated.size();
    } else {
      throw bad("unsupported compression method " + std::to_string(e.method) + " (only 0, stored, and 8, deflate)");
    }
    const uint32_t crc = crc32(data, size);
    if (crc != e.crc) throw bad("CRC-32 mismatch (directory " + hex32(uint32_t(e.crc)) + ", data " + hex32(crc) + "; corrupt file)");
    if (f.arrays_.count(key) || f.unreadable_.count(key)) throw bad("appears twice");
    try {
      f.arrays_.emplace(key, parse_npy_bytes(data, size, entry));
    } catch (const Unsupported& u) {
      f.unreadable_.emplace(key, u.what());  // an error only if asked for
    }
    f.order_.push_back(key);
  }
  return f;
}

std::string NpzFile::to_bytes(bool compress) const {
  struct Written {
    std::string name;
    uint16_t method, flags;
    uint32_t crc;
    uint64_t csize, usize, offset;
  };
  std::vector<Written> dir;
  std::string out;
  for (const std::string& key : order_) {
    if (!arrays_.count(key)) continue;  // an unreadable entry of a loaded file
    const std::string npy = write_npy(arrays_.at(key));
    Written w{key + ".npy", 0, 0, crc32(npy.data(), npy.size()), npy.size(), npy.size(), out.size()};
    for (char ch : w.name)
      if (static_cast<unsigned char>(ch) >= 0x80) w.flags = 1 << 11;  // the name is UTF-8
    std::string deflated;
    if (compress && npy.size() <= size_t(INT_MAX)) {  // stb's compressor takes an int size
      deflated = deflate_raw(npy);
      if (deflated.size() < npy.size()) {
        w.method = 8;
        w.csize = deflated.size();
      }
    }
    const bool zip64 = w.usize >= kMax32;  // then both sizes go in the local ZIP64 extra
    put_le(out, kLocalSig, 4);
    put_le(out, zip64 ? 45 : 20, 2);  // version needed: 4.5 for ZIP64, 2.0 for deflate
    put_le(out, w.flags, 2);
    put_le(out, w.method, 2);
    put_le(out, 0, 2);  // time 00:00
    put_le(out, kDosDate1980, 2);
    put_le(out, w.crc, 4);
    put_le(out, zip64 ? kMax32 : w.csize, 4);
    put_le(out, zip64 ? kMax32 : w.usize, 4);
    put_le(out, w.name.size(), 2);
    put_le(out, zip64 ? 20 : 0, 2);
    out += w.name;
    if (zip64) {
      put_le(out, 1, 2);
      put_le(out, 16, 2);
      put_le(out, w.usize, 8);
      put_le(out, w.csize, 8);
    }
    if (w.method == 8)
      out += deflated;
    else
      out += npy;
    dir.push_back(w);
  }

  const uint64_t cd_offset = out.size();
  for (const Written& w : dir) {
    std::string zip64;  // only the fields that do not fit, in the order the format fixes
    if (w.usize >= kMax32) put_le(zip64, w.usize, 8);
    if (w.csize >= kMax32) put_le(zip64, w.csize, 8);
    if (w.offset >= kMax32) put_le(zip64, w.offset, 8);
    auto field32 = [](uint64_t v) { return v >= kMax32 ? kMax32 : v; };
    put_le(out, kCentralSig, 4);
    put_le(out, zip64.empty() ? 20 : 45, 2);  // made by: MS-DOS attributes, version 2.0 / 4.5
    put_le(out, zip64.empty() ? 20 : 45, 2);
    put_le(out, w.flags, 2);
    put_le(out, w.method, 2);
    put_le(out, 0, 2);
    put_le(out, kDosDate1980, 2);
    put_le(out, w.crc, 4);
    put_le(out, field32(w.csize), 4);
    put_le(out, field32(w.usize), 4);
    put_le(out, w.name.size(), 2);
    put_le(out, zip64.empty() ? 0 : 4 + zip64.size(), 2);
    put_le(out, 0, 2);  // comment length
    put_le(out, 0, 2);  // disk
    put_le(out, 0, 2);  // internal attributes
    put_le(out, 0, 4);  // external attributes
    put_le(out, field32(w.offset), 4);
    out += w.name;
    if (!zip64.empty()) {
      put_le(out, 1, 2);
      put_le(out, zip64.size(), 2);
      out += zip64;
    }
  }
  const uint64_t cd_size = out.size() - cd_offset, count = dir.size();
  if (count >= kMax16 || cd_offset >= kMax32 || cd_size >= kMax32) {
    const uint64_t z_offset = out.size();
    put_le(out, kZip64EndSig, 4);
    put_le(out, kZip64EndSize - 12, 8);  // size of the rest of the record
    put_le(out, 45, 2);
    put_le(out, 45, 2);
    put_le(out, 0, 4);  // this disk
    put_le(out, 0, 4);  // the central directory's disk
    put_le(out, count, 8);
    put_le(out, count, 8);
    put_le(out, cd_size, 8);
    put_le(out, cd_offset, 8);
    put_le(out, kZip64LocatorSig, 4);
    put_le(out, 0, 4);
    put_le(out, z_offset, 8);
    put_le(out, 1, 4);  // disks in total
  }
  put_le(out, kEndSig, 4);
  put_le(out, 0, 2);
  put_le(out, 0, 2);
  put_le(out, count >= kMax16 ? kMax16 : count, 2);
  put_le(out, count >= kMax16 ? kMax16 : count, 2);
  put_le(out, cd_size >= kMax32 ? kMax32 : cd_size, 4);
  put_le(out, cd_offset >= kMax32 ? kMax32 : cd_offset, 4);
  put_le(out, 0, 2);  // comment length
  return out;
}

void NpzFile::save(const std::string& path, bool compress) const { nn::write_file_atomic(path, to_bytes(compress)); }

const Array* NpzFile::find(const std::string& key) const {
  if (const std::string* why = unreadable(key)) throw nn::IoError(*why);
  const auto it = arrays_.find(key);
  return it == arrays_.end() ? nullptr : &it->second;
}

const Array& NpzFile::at(const std::string& key) const {
  const Array* a = find(key);
  if (!a) throw nn::IoError(source_ + ": no array \"" + key + "\"");
  return *a;
}

std::vector<std::string> NpzFile::keys() const { return order_; }

const std::string* NpzFile::unreadable(const std::string& key) const {
  const auto it = unreadable_.find(key);
  return it == unreadable_.end() ? nullptr : &it->second;
}

void NpzFile::set(const std::string& key, Array a) {
  check_consistent(a, "npz: array \"" + key + "\"");
  if (!arrays_.count(key) && !unreadable_.erase(key)) order_.push_back(key);
  arrays_[key] = std::move(a);
}

}  // namespace npz
