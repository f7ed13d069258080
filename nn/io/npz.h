// nn/io/npz.h — NumPy's .npy arrays and .npz archives, as written by np.save, np.savez
// and np.savez_compressed (SMPL-layout body models ship as .npz).
//
// .npy: "\x93NUMPY", version byte pair (1.0: 2-byte header length; 2.0, 3.0: 4-byte),
// a little-endian header length, then a Python dict literal padded with spaces to end
// in '\n', e.g. {'descr': '<f8', 'fortran_order': False, 'shape': (3, 4), }, then the
// raw elements in C order.
// .npz: a ZIP archive of NAME.npy entries (stored or deflated, ZIP64 or not); the keys
// are the names without ".npy".
//
// Read: little-endian (or byte-order-free) f4 f8 i1 i2 i4 i8 u1 u2 u4 u8 b1, C order.
// Every problem in a file (bad magic or signature, truncation, a malformed header,
// Fortran order, big-endian, string or object dtypes, an unsupported compression
// method, a CRC-32 mismatch) throws nn::IoError whose message starts with the source
// name, and for an .npz entry continues `entry "KEY": ...`. Every offset and size is
// checked against the buffer before use. An .npz entry that is sound but holds an array
// this reader cannot represent (a string, a pickled object, Fortran order, big-endian:
// SMPL files converted from pickles carry such extras) does not stop the load: the
// error is thrown only when that key is asked for. Pickles are never executed.
// Write: .npy version 1.0 (2.0 when the header does not fit), data 64-byte aligned as
// numpy does; .npz entries stored, or deflated when that is smaller; ZIP64 records
// only where a size, offset or count needs them.
#pragma once

#include <cstddef>
#include <cstdint>
#include <map>
#include <string>
#include <vector>

namespace npz {

enum class DType { f4, f8, i1, i2, i4, i8, u1, u2, u4, u8, b1 };

size_t item_size(DType t);   // bytes per element
std::string descr(DType t);  // numpy's descr: "<f4", "|u1", "|b1", ...

struct Array {
  DType dtype = DType::f8;
  std::vector<int64_t> shape;  // C order; () is a 0-d array of one element
  std::vector<uint8_t> data;   // numel() * item_size(dtype) bytes, little-endian

  int64_t numel() const;

  // The elements converted (bools are 0 and 1). to_i64 throws nn::IoError for a
  // float that is not an integer in int64 range and for a u8 above INT64_MAX.
  std::vector<double> to_f64() const;
  std::vector<float> to_f32() const;
  std::vector<int64_t> to_i64() const;

  // Copies `values`, which must hold numel(shape) elements in C order (otherwise
  // std::invalid_argument).
  static Array from_f32(std::vector<int64_t> shape, const std::vector<float>& values);
  static Array from_f64(std::vector<int64_t> shape, const std::vector<double>& values);
  static Array from_i32(std::vector<int64_t> shape, const std::vector<int32_t>& values);
  static Array from_i64(std::vector<int64_t> shape, const std::vector<int64_t>& values);
  static Array from_u8(std::vector<int64_t> shape, const std::vector<uint8_t>& values);
  static Array from_bool(std::vector<int64_t> shape, const std::vector<bool>& values);
};

// One .npy file's bytes -> its array; errors start with `source`.
Array parse_npy(const std::string& bytes, const std::string& source);
// The array as .npy bytes; std::invalid_argument if its data does not match its shape.
std::string write_npy(const Array& a);

class NpzFile {
 public:
  static NpzFile load(const std::string& path);  // throws nn::IoError
  static NpzFile from_bytes(const std::string& bytes, const std::string& source);
  // compress: deflate each entry that deflate makes smaller (like np.savez_compressed).
  std::string to_bytes(bool compress = false) const;
  void save(const std::string& path, bool compress = false) const;  // atomic

  // nullptr for a missing key; throws nn::IoError with the reason for an unreadable one.
  const Array* find(const std::string& key) const;
  const Array& at(const std::string& key) const;  // throws nn::IoError "SOURCE: no array \"KEY\""
  std::vector<std::string> keys() const;          // in archive (or insertion) order, unreadable ones too
  // The reason an entry of the archive cannot be read ("SOURCE: entry \"KEY\": object
  // arrays ..."), or nullptr if it can (or is absent). to_bytes() leaves such entries out.
  const std::string* unreadable(const std::string& key) const;
  // Adds or replaces; std::invalid_argument if the array's data does not match its shape.
  void set(const std::string& key, Array a);
  const std::string& source() const { return source_; }

 private:
  std::map<std::string, Array> arrays_;
  std::map<std::string, std::string> unreadable_;  // key -> the error
  std::vector<std::string> order_;
  std::string source_ = "<memory>";
};

}  // namespace npz
