// nn/io/safetensors.h — the safetensors weight format (as read and written by PyTorch's
// `safetensors` package): an 8-byte little-endian header length N, N bytes of JSON
//   {"name": {"dtype": "F32", "shape": [..], "data_offsets": [begin, end]}, ...,
//    "__metadata__": {"key": "value", ...}}
// and the tensors' bytes, offsets relative to the end of the header.
// Read: F64, F32, F16, BF16, I64, I32, I16, I8, U8, BOOL (converted on access).
// Write: F32, F16 (round to nearest even), F64. Every inconsistency in a file
// (truncation, offsets outside the data, a size that does not match the shape,
// overlapping tensors, bad JSON) is an error naming the file.
//
// Integrity: every file written here records the CRC-32 of its tensor data in the metadata
// ("crc32", 8 hex digits); a file that records one is checked on load, and a mismatch is an
// error. Files from other tools have none and load unchecked; require_checksum() refuses
// them where only our own files belong (the shipped weights, checkpoints).
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <vector>

namespace nn {

class SafeTensors {
 public:
  struct Entry {
    std::string name;
    std::string dtype;
    std::vector<int64_t> shape;
    size_t begin = 0, end = 0;  // byte range in the data section
    int64_t numel() const;
  };

  static SafeTensors load(const std::string& path);  // throws IoError
  static SafeTensors from_bytes(const std::string& bytes, const std::string& source);
  std::string to_bytes() const;
  void save(const std::string& path) const;  // atomic

  const std::vector<Entry>& entries() const { return entries_; }
  const Entry* find(const std::string& name) const;
  const Entry& at(const std::string& name) const;  // throws IoError "SOURCE: no tensor NAME"

  // The tensor's values converted to float or double.
  std::vector<float> read_f32(const std::string& name) const;
  std::vector<double> read_f64(const std::string& name) const;
  // Same, checking that the shape is `shape` (a clear error otherwise).
  std::vector<float> read_f32(const std::string& name, const std::vector<int64_t>& shape) const;

  void add_f32(const std::string& name, const std::vector<int64_t>& shape, const float* data);
  void add_f16(const std::string& name, const std::vector<int64_t>& shape, const float* data);
  void add_f64(const std::string& name, const std::vector<int64_t>& shape, const double* data);

  std::map<std::string, std::string> metadata;  // "crc32" is set on save, whatever it holds
  static constexpr const char* kChecksumKey = "crc32";
  bool has_checksum() const;      // the file recorded one (and it matched: load checks it)
  void require_checksum() const;  // throws IoError naming the file when it has none
  const std::string& source() const { return source_; }

 private:
  std::vector<Entry> entries_;
  std::string data_;
  std::string source_ = "<memory>";
  void add_raw(const std::string& name, const char* dtype, const std::vector<int64_t>& shape, const void* bytes, size_t n);
  template <typename T>
  std::vector<T> read_as(const std::string& name) const;
};

// IEEE 754 binary16 <-> binary32.
uint16_t float_to_half(float f);
float half_to_float(uint16_t h);

}  // namespace nn
