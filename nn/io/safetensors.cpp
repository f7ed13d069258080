#include "nn/io/safetensors.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>

#include "nn/io/io.h"
#include "nn/io/json.h"

namespace nn {

namespace {

size_t dtype_size(const std::string& d) {
  if (d == "F64" || d == "I64" || d == "U64") return 8;
  if (d == "F32" || d == "I32" || d == "U32") return 4;
  if (d == "F16" || d == "BF16" || d == "I16" || d == "U16") return 2;
  if (d == "I8" || d == "U8" || d == "BOOL") return 1;
  return 0;
}

template <typename T, typename S>
T load_as(const char* p) {
  S v;
  std::memcpy(&v, p, sizeof v);
  return T(v);
}

}  // namespace

int64_t SafeTensors::Entry::numel() const {
  for (int64_t d : shape)
    if (d == 0) return 0;  // (before the product, which could overflow on the way)
  int64_t n = 1;
  for (int64_t d : shape) n *= d;
  return n;
}

uint16_t float_to_half(float f) {
  uint32_t x;
  std::memcpy(&x, &f, 4);
  const uint32_t sign = (x >> 16) & 0x8000u;
  const uint32_t exp = (x >> 23) & 0xFFu;
  uint32_t mant = x & 0x7FFFFFu;
  if (exp == 0xFF) return uint16_t(sign | 0x7C00u | (mant ? 0x200u : 0u));  // inf / nan
  int e = int(exp) - 127 + 15;
  if (e >= 31) return uint16_t(sign | 0x7C00u);  // overflow -> inf
  if (e <= 0) {                                  // subnormal or zero
    if (e < -10) return uint16_t(sign);
    mant |= 0x800000u;
    const int shift = 14 - e;
    uint32_t h = mant >> shift;
    const uint32_t rem = mant & ((1u << shift) - 1), half = 1u << (shift - 1);
    if (rem > half || (rem == half && (h & 1u))) ++h;
    return uint16_t(sign | h);
  }
  uint32_t h = (uint32_t(e) << 10) | (mant >> 13);
  const uint32_t rem = mant & 0x1FFFu;
  if (rem > 0x1000u || (rem == 0x1000u && (h & 1u))) ++h;  // may carry into the exponent: correct
  return uint16_t(sign | h);
}

float half_to_float(uint16_t h) {
  const uint32_t sign = uint32_t(h & 0x8000u) << 16;
  const uint32_t exp = (h >> 10) & 0x1Fu;
  uint32_t mant = h & 0x3FFu;
  uint32_t x;
  if (exp == 0) {
    if (mant == 0) {
      x = sign;
    } else {  // subnormal: normalise
      int e = -1;
      do {
        ++e;
        mant <<= 1;
      } while (!(mant & 0x400u));
      x = sign | (uint32_t(127 - 15 - e) << 23) | ((mant & 0x3FFu) << 13);
    }
  } else if (exp == 31) {
    x = sign | 0x7F800000u | (mant << 13);
  } else {
    x = sign | ((exp + 127 - 15) << 23) | (mant << 13);
  }
  float f;
  std::memcpy(&f, &x, 4);
  return f;
}

SafeTensors SafeTensors::load(const std::string& path) { return from_bytes(read_file(path), path); }

namespace {
// The CRC-32 of the tensor data as 8 hex digits.
std::string crc_text(const std::string& data) {
  char buf[16];
  std::snprintf(buf, sizeof buf, "%08x", unsigned(crc32(data.data(), data.size())));
  return buf;
}
}  // namespace

bool SafeTensors::has_checksum() const { return metadata.count(kChecksumKey) != 0; }

void SafeTensors::require_checksum() const {
  if (!has_checksum())
    throw IoError(source_ + ": no checksum (\"" + kChecksumKey +
                  "\" in the metadata): written by another tool or by an older version; "
                  "re-save it with this version to use it");
}

SafeTensors SafeTensors::from_bytes(const std::string& bytes, const std::string& source) {
  auto bad = [&](const std::string& what) { return IoError(source + ": not a valid safetensors file: " + what); };
  if (bytes.size() < 8) throw bad("shorter than its 8-byte header length");
  uint64_t n = 0;
  for (int i = 7; i >= 0; --i) n = (n << 8) | static_cast<unsigned char>(bytes[size_t(i)]);
  if (n > bytes.size() - 8) throw bad("header length " + std::to_string(n) + " exceeds the file size (truncated?)");
  json::Value header;
  try {
    header = json::Value::parse(bytes.substr(8, size_t(n)), source + " (header)");
  } catch (const json::Error& e) {
    throw IoError(std::string(e.what()));
  }
  if (!header.is_object()) throw bad("the header is not a JSON object");
  SafeTensors st;
  st.source_ = source;
  st.data_ = bytes.substr(8 + size_t(n));
  const size_t data_size = st.data_.size();
  try {
    for (const auto& m : header.members()) {
      if (m.first == "__metadata__") {
        for (const auto& kv : m.second.members()) st.metadata[kv.first] = kv.second.as_string();
        continue;
      }
      Entry e;
      e.name = m.first;
      e.dtype = m.second.at("dtype").as_string();
      const size_t es = dtype_size(e.dtype);
      if (es == 0) throw bad("tensor \"" + e.name + "\" has unsupported dtype " + e.dtype);
      for (const json::Value& d : m.second.at("shape").elements()) {
        const double v = d.as_number();
        // The range first: converting a number beyond int64 to an integer is undefined.
        if (!(v >= 0 && v <= 1e12) || v != std::floor(v)) throw bad("tensor \"" + e.name + "\" has a bad shape");
        e.shape.push_back(int64_t(v));
      }
      const json::Value& off = m.second.at("data_offsets");
      if (off.size() != 2) throw bad("tensor \"" + e.name + "\": data_offsets needs 2 numbers");
      const double b = off[0].as_number(), en = off[1].as_number();
      if (!(b >= 0 && en >= b) || b != std::floor(b) || en != std::floor(en)) throw bad("tensor \"" + e.name + "\" has bad data_offsets");
      if (en > double(data_size)) throw bad("tensor \"" + e.name + "\" lies beyond the end of the file (truncated?)");
      e.begin = size_t(b);
      e.end = size_t(en);
      // The shape's byte count in double (a product of up to 1e12-sized dimensions would
      // overflow int64); any count that matches is below data_size, so numel() is safe after.
      double need = double(es);
      for (int64_t d : e.shape) need *= double(d);
      if (double(e.end - e.begin) != need)
        throw bad("tensor \"" + e.name + "\" has " + std::to_string(e.end - e.begin) + " bytes, its shape needs " + nn::number_text(need));
      st.entries_.push_back(e);
    }
  } catch (const json::Error& e) {
    throw bad(e.what());
  }
  const auto crc = st.metadata.find(kChecksumKey);
  if (crc != st.metadata.end()) {
    const std::string actual = crc_text(st.data_);
    if (crc->second != actual)
      throw IoError(source + ": checksum mismatch: the tensor data's CRC-32 is " + actual + ", the file records " + crc->second +
                    " (the file is damaged or was edited)");
  }
  std::vector<const Entry*> sorted;
  for (const Entry& e : st.entries_) sorted.push_back(&e);
  std::sort(sorted.begin(), sorted.end(), [](const Entry* a, const Entry* b) { return a->begin < b->begin; });
  for (size_t i = 1; i < sorted.size(); ++i)
    if (sorted[i]->begin < sorted[i - 1]->end) throw bad("tensors \"" + sorted[i - 1]->name + "\" and \"" + sorted[i]->name + "\" overlap");
  return st;
}

std::string SafeTensors::to_bytes() const {
  json::Value h = json::Value::object();
  json::Value md = json::Value::object();
  for (const auto& kv : metadata)
    if (kv.first != kChecksumKey) md.set(kv.first, kv.second);
  md.set(kChecksumKey, crc_text(data_));
  h.set("__metadata__", md);
  for (const Entry& e : entries_) {
    json::Value t = json::Value::object();
    t.set("dtype", e.dtype);
    t.set("shape", json::Value::array(e.shape.begin(), e.shape.end()));
    json::Value off = json::Value::array();
    off.push_back(json::Value((unsigned long long)e.begin));
    off.push_back(json::Value((unsigned long long)e.end));
    t.set("data_offsets", off);
    h.set(e.name, t);
  }
  std::string js = h.dump();
  while (js.size() % 8) js += ' ';
  std::string out(8, '\0');
  uint64_t n = js.size();
  for (int i = 0; i < 8; ++i) out[size_t(i)] = char((n >> (8 * i)) & 0xFF);
  return out + js + data_;
}

void SafeTensors::save(const std::string& path) const { write_file_atomic(path, to_bytes()); }

const SafeTensors::Entry* SafeTensors::find(const std::string& name) const {
  for (const Entry& e : entries_)
    if (e.name == name) return &e;
  return nullptr;
}

const SafeTensors::Entry& SafeTensors::at(const std::string& name) const {
  const Entry* e = find(name);
  if (!e) throw IoError(source_ + ": no tensor \"" + name + "\"");
  return *e;
}

template <typename T>
std::vector<T> SafeTensors::read_as(const std::string& name) const {
  const Entry& e = at(name);
  const size_t n = size_t(e.numel());
  std::vector<T> out(n);
  const char* p = data_.data() + e.begin;
  auto convert = [&](size_t width, auto load) {
    for (size_t i = 0; i < n; ++i) out[i] = T(load(p + width * i));
  };
  const std::string& d = e.dtype;
  if (d == "F32")
    convert(4, [](const char* q) { return load_as<float, float>(q); });
  else if (d == "F64")
    convert(8, [](const char* q) { return load_as<double, double>(q); });
  else if (d == "F16")
    convert(2, [](const char* q) { return half_to_float(load_as<uint16_t, uint16_t>(q)); });
  else if (d == "BF16")
    convert(2, [](const char* q) {
      const uint32_t x = uint32_t(load_as<uint16_t, uint16_t>(q)) << 16;
      float f;
      std::memcpy(&f, &x, 4);
      return f;
    });
  else if (d == "I64")
    convert(8, [](const char* q) { return load_as<double, int64_t>(q); });
  else if (d == "U64")
    convert(8, [](const char* q) { return load_as<double, uint64_t>(q); });
  else if (d == "I32")
    convert(4, [](const char* q) { return load_as<double, int32_t>(q); });
  else if (d == "U32")
    convert(4, [](const char* q) { return load_as<double, uint32_t>(q); });
  else if (d == "I16")
    convert(2, [](const char* q) { return load_as<double, int16_t>(q); });
  else if (d == "U16")
    convert(2, [](const char* q) { return load_as<double, uint16_t>(q); });
  else if (d == "I8")
    convert(1, [](const char* q) { return load_as<double, int8_t>(q); });
  else
    convert(1, [](const char* q) { return load_as<double, uint8_t>(q); });  // U8, BOOL
  return out;
}

std::vector<float> SafeTensors::read_f32(const std::string& name) const { return read_as<float>(name); }
std::vector<double> SafeTensors::read_f64(const std::string& name) const { return read_as<double>(name); }

std::vector<float> SafeTensors::read_f32(const std::string& name, const std::vector<int64_t>& shape) const {
  const Entry& e = at(name);
  if (e.shape != shape) {
    auto str = [](const std::vector<int64_t>& s) {
      std::string r = "[";
      for (size_t i = 0; i < s.size(); ++i) r += (i ? ", " : "") + std::to_string(s[i]);
      return r + "]";
    };
    throw IoError(source_ + ": tensor \"" + name + "\" has shape " + str(e.shape) + ", expected " + str(shape));
  }
  return read_as<float>(name);
}

void SafeTensors::add_raw(const std::string& name, const char* dtype, const std::vector<int64_t>& shape, const void* bytes, size_t n) {
  if (find(name)) throw IoError(source_ + ": duplicate tensor \"" + name + "\"");
  Entry e;
  e.name = name;
  e.dtype = dtype;
  e.shape = shape;
  e.begin = data_.size();
  data_.append(static_cast<const char*>(bytes), n);
  e.end = data_.size();
  entries_.push_back(e);
}

void SafeTensors::add_f32(const std::string& name, const std::vector<int64_t>& shape, const float* data) {
  Entry probe;
  probe.shape = shape;
  add_raw(name, "F32", shape, data, size_t(probe.numel()) * 4);
}

void SafeTensors::add_f64(const std::string& name, const std::vector<int64_t>& shape, const double* data) {
  Entry probe;
  probe.shape = shape;
  add_raw(name, "F64", shape, data, size_t(probe.numel()) * 8);
}

void SafeTensors::add_f16(const std::string& name, const std::vector<int64_t>& shape, const float* data) {
  Entry probe;
  probe.shape = shape;
  std::vector<uint16_t> h(size_t(probe.numel()));
  for (size_t i = 0; i < h.size(); ++i) h[i] = float_to_half(data[i]);
  add_raw(name, "F16", shape, h.data(), h.size() * 2);
}

}  // namespace nn
