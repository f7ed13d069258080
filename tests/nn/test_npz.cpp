// .npy / .npz: numpy's own files (tests/data/npz, from tools/scripts/make_npz_fixtures.py),
// the files numpy writes that we refuse, truncation and corruption, our writer.
#include <catch2/catch.hpp>

#include <cstring>
#include <limits>
#include <stdexcept>

#include "nn/io/io.h"
#include "nn/io/npz.h"
#include "nn/rng.h"
#include "tests/test_util.h"

using npz::Array;
using npz::DType;
using npz::NpzFile;

namespace {

std::string fixture(const std::string& name) { return testutil::data_path("npz/" + name); }

// The values tools/scripts/make_npz_fixtures.py writes (its ARRAYS), except u8, checked apart.
struct Expected {
  const char* key;
  DType dtype;
  std::vector<int64_t> shape;
  std::vector<double> values;  // every one exact in a double
};

std::vector<Expected> expected_arrays() {
  std::vector<Expected> e;
  auto range = [](int n, double scale, double offset) {
    std::vector<double> v;
    for (int i = 0; i < n; ++i) v.push_back(i * scale + offset);
    return v;
  };
  e.push_back({"f4", DType::f4, {3, 4}, range(12, 0.5, -2)});
  e.push_back({"f8", DType::f8, {2, 3, 4}, range(24, 1.0 / 8, -1)});
  e.push_back({"i1", DType::i1, {4}, {-128, -1, 0, 127}});
  e.push_back({"i2", DType::i2, {4}, {-32768, -1, 0, 32767}});
  e.push_back({"i4", DType::i4, {6}, range(6, 1000, -3000)});
  e.push_back({"i8", DType::i8, {5}, {-4611686018427387904.0, -1, 0, 1, 1099511627779.0}});
  e.push_back({"u1", DType::u1, {6}, range(6, 1, 250)});
  e.push_back({"u2", DType::u2, {3}, {0, 1, 65535}});
  e.push_back({"u4", DType::u4, {3}, {0, 1, 4294967295.0}});
  e.push_back({"b1", DType::b1, {2, 3}, {1, 0, 1, 0, 0, 1}});
  e.push_back({"scalar", DType::f8, {}, {3.25}});
  e.push_back({"empty", DType::f4, {0, 3}, {}});
  std::vector<double> faces;
  for (int i = 0; i < 300; ++i) faces.push_back(i % 7);
  e.push_back({"faces", DType::i4, {100, 3}, faces});
  return e;
}

void check_array(const Array& a, const Expected& e) {
  INFO("array " << e.key);
  CHECK(a.dtype == e.dtype);
  CHECK(a.shape == e.shape);
  CHECK(a.numel() == int64_t(e.values.size()));
  CHECK(a.to_f64() == e.values);
  std::vector<float> f(e.values.begin(), e.values.end());
  if (e.dtype != DType::i8 && e.dtype != DType::u4) CHECK(a.to_f32() == f);  // exact in a float
  if (e.dtype != DType::f4 && e.dtype != DType::f8) {
    const std::vector<int64_t> i = a.to_i64();
    REQUIRE(i.size() == e.values.size());
    for (size_t k = 0; k < i.size(); ++k) CHECK(i[k] == int64_t(e.values[k]));
  }
}

void check_expected(const NpzFile& f, const std::vector<std::string>& keys) {
  for (const Expected& e : expected_arrays())
    for (const std::string& k : keys)
      if (k == e.key) check_array(f.at(k), e);
}

// An .npy with the given header text (padded as numpy does) and `data_bytes` zero bytes.
std::string npy_with_header(const std::string& dict, size_t data_bytes, int major = 1) {
  std::string h = dict;
  const size_t prefix = major == 1 ? 10 : 12;
  while ((prefix + h.size() + 1) % 64) h += ' ';
  h += '\n';
  std::string out = "\x93NUMPY";
  out += char(major);
  out += char(0);
  for (size_t i = 0; i < prefix - 8; ++i) out += char((h.size() >> (8 * i)) & 0xFF);
  return out + h + std::string(data_bytes, '\0');
}

uint32_t le32(const std::string& s, size_t at) {
  uint32_t v = 0;
  for (int i = 3; i >= 0; --i) v = (v << 8) | static_cast<unsigned char>(s[at + size_t(i)]);
  return v;
}

// A small archive of our writer's: one stored entry, one deflated (when compress).
NpzFile small_archive() {
  NpzFile f;
  f.set("pose", Array::from_f32({2, 3}, {0.5f, -1, 2, 3, 4, 5}));
  std::vector<int32_t> faces(96);
  for (size_t i = 0; i < faces.size(); ++i) faces[i] = int32_t(i % 5);
  f.set("faces", Array::from_i32({32, 3}, faces));
  return f;
}

}  // namespace

TEST_CASE("npz: numpy's savez and savez_compressed files load to the exact values", "[npz]") {
  for (const char* name : {"all_dtypes.npz", "all_dtypes_compressed.npz"}) {
    INFO(name);
    const NpzFile f = NpzFile::load(fixture(name));
    CHECK(f.source() == fixture(name));
    const std::vector<std::string> keys = {"f4", "f8", "i1", "i2", "i4", "i8", "u1", "u2", "u4", "u8", "b1", "scalar", "empty", "faces"};
    CHECK(f.keys() == keys);  // archive order
    check_expected(f, keys);
    const Array& u8 = f.at("u8");
    REQUIRE(u8.dtype == DType::u8);
    REQUIRE(u8.data.size() == 32);
    uint64_t raw[4];
    std::memcpy(raw, u8.data.data(), 32);
    CHECK(raw[0] == 0);
    CHECK(raw[1] == 7);
    CHECK(raw[2] == uint64_t(1) << 40);
    CHECK(raw[3] == std::numeric_limits<uint64_t>::max());
    CHECK(u8.to_f64() == std::vector<double>{0, 7, 1099511627776.0, 18446744073709551616.0});
    CHECK_THROWS_WITH(u8.to_i64(), Catch::Contains("above the int64 range"));
    CHECK(f.at("scalar").shape.empty());
    CHECK(f.at("scalar").numel() == 1);
    CHECK(f.at("empty").to_f32().empty());
  }
}

TEST_CASE("npz: archive comment, data descriptors, ZIP64 records", "[npz]") {
  for (const char* name : {"comment.npz", "descriptor.npz"}) {
    INFO(name);
    const NpzFile f = NpzFile::load(fixture(name));
    CHECK(f.keys() == std::vector<std::string>{"f8", "u1"});
    check_expected(f, f.keys());
  }
  const NpzFile z = NpzFile::load(fixture("zip64.npz"));
  CHECK(z.keys() == std::vector<std::string>{"i4", "faces"});
  check_expected(z, z.keys());
}

TEST_CASE("npy: format versions 1.0, 2.0 and 3.0", "[npz]") {
  const Expected f8 = expected_arrays()[1];
  for (const char* name : {"v1.npy", "v2.npy", "v3.npy"}) {
    INFO(name);
    const std::string bytes = nn::read_file(fixture(name));
    CHECK(bytes[6] == name[1] - '0');
    check_array(npz::parse_npy(bytes, name), f8);
  }
  // numpy's 1.0 header for this array is padded to the same 128 bytes as ours.
  const std::string v1 = nn::read_file(fixture("v1.npy"));
  CHECK(npz::write_npy(npz::parse_npy(v1, "v1.npy")) == v1);
}

TEST_CASE("npy: header dicts in any key order and spacing", "[npz]") {
  const Array a = npz::parse_npy(npy_with_header(" { \"shape\" :( 2 ,3 ) ,'fortran_order':False,'descr':'<i4'}", 24), "s");
  CHECK(a.dtype == DType::i4);
  CHECK(a.shape == std::vector<int64_t>{2, 3});
  CHECK(npz::parse_npy(npy_with_header("{'descr': '|u1', 'fortran_order': False, 'shape': (5,), }", 5), "s").shape ==
        std::vector<int64_t>{5});
  CHECK(npz::parse_npy(npy_with_header("{'descr': '<f8', 'fortran_order': False, 'shape': (), }", 8), "s").numel() == 1);
  CHECK(npz::parse_npy(npy_with_header("{'descr': '<u2', 'fortran_order': False, 'shape': (3L, 4L)}", 24), "s").shape ==
        std::vector<int64_t>{3, 4});  // Python 2's longs
  CHECK(npz::parse_npy(npy_with_header("{'descr': '|b1', 'fortran_order': False, 'shape': (7, 0), }", 0), "s").numel() == 0);
  CHECK(npz::parse_npy(npy_with_header("{'descr': '<f4', 'fortran_order': False, 'shape': (1,), }", 4, 2), "s").dtype == DType::f4);
}

TEST_CASE("npy: refused files name the problem", "[npz]") {
  using Catch::Contains;
  auto load_npy = [](const std::string& name) { return npz::parse_npy(nn::read_file(fixture(name)), name); };
  CHECK_THROWS_WITH(load_npy("bad_fortran.npy"), Contains("bad_fortran.npy: Fortran-order arrays are not supported"));
  CHECK_THROWS_WITH(NpzFile::load(fixture("bad_fortran.npz")).at("shapedirs"),
                    Contains("bad_fortran.npz: entry \"shapedirs\": Fortran-order arrays are not supported"));
  CHECK_THROWS_WITH(load_npy("bad_bigendian.npy"), Contains("big-endian dtype '>f8' is not supported"));
  CHECK_THROWS_WITH(load_npy("bad_object.npy"), Contains("object arrays ('|O', pickled Python objects)"));
  CHECK_THROWS_WITH(load_npy("bad_complex.npy"), Contains("unsupported dtype '<c16'"));
  CHECK_THROWS_WITH(load_npy("bad_truncated.npy"),
                    Contains("bad_truncated.npy: truncated: shape (2, 3, 4) of '<f8' needs 192 bytes of data, found 187"));
  CHECK_THROWS_WITH(NpzFile::load(fixture("bad_truncated.npz")), Contains("bad_truncated.npz: not a ZIP archive"));
  CHECK_THROWS_WITH(NpzFile::load(fixture("v1.npy")), Contains("not a ZIP archive"));
  CHECK_THROWS_WITH(NpzFile::load("/nonexistent/m.npz"), Contains("/nonexistent/m.npz: cannot open"));

  std::string magic = nn::read_file(fixture("v1.npy"));
  magic[1] = 'X';
  CHECK_THROWS_WITH(npz::parse_npy(magic, "m.npy"), Contains("m.npy: not an npy array (bad magic"));
  std::string version = nn::read_file(fixture("v1.npy"));
  version[6] = 4;
  CHECK_THROWS_WITH(npz::parse_npy(version, "m.npy"), Contains("unsupported npy format version 4.0"));
  const std::string v1 = nn::read_file(fixture("v1.npy"));
  CHECK_THROWS_WITH(npz::parse_npy(v1 + "xyz", "m.npy"), Contains("3 bytes after the data"));
  for (size_t n = 0; n < v1.size(); ++n) CHECK_THROWS_AS(npz::parse_npy(v1.substr(0, n), "m.npy"), nn::IoError);

  const std::pair<const char*, const char*> malformed[] = {
      {"{'descr' '<f8', 'fortran_order': False, 'shape': (2,)}", "expected ':' after the key"},
      {"{'descr': '<f8', 'fortran_order': False, 'shape': (2)}", "needs a trailing comma"},
      {"{'descr': '<f8', 'fortran_order': False, 'shape': (-2,)}", "expected a non-negative integer dimension"},
      {"{'descr': '<f8', 'fortran_order': False, 'shape': (2 3)}", "expected ',' or ')'"},
      {"{'descr': '<f8', 'fortran_order': false, 'shape': (2,)}", "expected True or False"},
      {"{'descr': '<f8', 'fortran_order': False}", "missing key 'shape'"},
      {"{'descr': '<f8', 'fortran_order': False, 'shape': (2,), 'extra': 1}", "unexpected key 'extra'"},
      {"{'descr': '<f8', 'descr': '<f8', 'fortran_order': False, 'shape': (2,)}", "duplicate key 'descr'"},
      {"{'descr': '<f8, 'fortran_order': False, 'shape': (2,)}", "expected ',' or '}'"},
      {"{'descr': '<f8', 'fortran_order': False, 'shape': (2,)} x", "unexpected text after the dict"},
      {"{'descr': '<f8', 'fortran_order': False, 'shape': (2,)", "expected ',' or '}'"},
      {"'descr': '<f8'", "expected '{'"},
      {"{'descr': '<f8', 'fortran_order': False, 'shape': (1234567890123456789,)}", "dimension too large"},
  };
  for (const auto& m : malformed) {
    INFO(m.first);
    CHECK_THROWS_WITH(npz::parse_npy(npy_with_header(m.first, 16), "h.npy"), Contains("h.npy: malformed npy header") && Contains(m.second));
  }
  CHECK_THROWS_WITH(npz::parse_npy(npy_with_header("{'descr': [('a', '<f4')], 'fortran_order': False, 'shape': (1,)}", 4), "h"),
                    Contains("structured dtypes"));
  CHECK_THROWS_WITH(npz::parse_npy(npy_with_header("{'descr': '<U3', 'fortran_order': False, 'shape': (1,)}", 12), "h"),
                    Contains("unsupported dtype '<U3'"));
  CHECK_THROWS_WITH(
      npz::parse_npy(npy_with_header("{'descr': '<f8', 'fortran_order': False, 'shape': (99999999999, 99999999999, 99999999999)}", 0), "h"),
      Contains("impossibly large"));
}

TEST_CASE("npz: arrays the reader cannot represent fail only when asked for", "[npz]") {
  using Catch::Contains;
  // extras.npz: betas beside a string, a pickled dict, a Fortran-order and a big-endian array.
  const NpzFile f = NpzFile::load(fixture("extras.npz"));
  CHECK(f.keys() == std::vector<std::string>{"betas", "bs_style", "pose_training_info", "shapedirs", "big"});
  CHECK(f.at("betas").to_f64() == std::vector<double>{0, 1, 2});
  CHECK(f.unreadable("betas") == nullptr);
  CHECK(f.unreadable("absent") == nullptr);
  CHECK(f.find("absent") == nullptr);
  REQUIRE(f.unreadable("bs_style") != nullptr);
  CHECK_THAT(*f.unreadable("bs_style"), Contains("extras.npz: entry \"bs_style\": unsupported dtype '<U3'"));
  CHECK_THROWS_WITH(f.at("bs_style"), Contains("unsupported dtype '<U3'"));
  CHECK_THROWS_WITH(f.find("pose_training_info"), Contains("entry \"pose_training_info\": object arrays"));
  CHECK_THROWS_WITH(f.at("shapedirs"), Contains("Fortran-order arrays are not supported"));
  CHECK_THROWS_WITH(f.at("big"), Contains("big-endian dtype '>f8'"));
  // Saved again: the readable arrays only; a replaced entry becomes readable.
  NpzFile g = f;
  g.set("shapedirs", Array::from_f64({2}, {1, 2}));
  CHECK(g.unreadable("shapedirs") == nullptr);
  const NpzFile h = NpzFile::from_bytes(g.to_bytes(), "h.npz");
  CHECK(h.keys() == std::vector<std::string>{"betas", "shapedirs"});
  CHECK(h.at("shapedirs").to_f64() == std::vector<double>{1, 2});
}

TEST_CASE("npz: every truncation is an error, never a crash", "[npz]") {
  for (const char* name : {"all_dtypes.npz", "all_dtypes_compressed.npz", "zip64.npz", "descriptor.npz"}) {
    INFO(name);
    const std::string bytes = nn::read_file(fixture(name));
    for (size_t n = 0; n < bytes.size(); ++n) CHECK_THROWS_AS(NpzFile::from_bytes(bytes.substr(0, n), "t.npz"), nn::IoError);
  }
}

TEST_CASE("npz: our writer round-trips, stored and deflated", "[npz]") {
  NpzFile f;
  f.set("f4", Array::from_f32({2, 2}, {1.5f, -2, 3e-8f, 1e30f}));
  f.set("f8", Array::from_f64({3}, {0.1, -0.0, 1e300}));
  f.set("i4", Array::from_i32({1, 3}, {-7, 0, std::numeric_limits<int32_t>::max()}));
  f.set("i8", Array::from_i64({2}, {std::numeric_limits<int64_t>::min(), 42}));
  f.set("u1", Array::from_u8({4}, {0, 1, 254, 255}));
  f.set("b1", Array::from_bool({3}, {true, false, true}));
  f.set("scalar", Array::from_f64({}, {2.75}));
  f.set("empty", Array::from_f32({0}, {}));
  std::vector<double> big(4096);
  for (size_t i = 0; i < big.size(); ++i) big[i] = double(i % 64) / 4;
  f.set("shapedirs", Array::from_f64({64, 4, 16}, big));
  f.set("u1", Array::from_u8({2, 2}, {0, 1, 254, 255}));  // replaces, keeps the position
  const std::vector<std::string> keys = {"f4", "f8", "i4", "i8", "u1", "b1", "scalar", "empty", "shapedirs"};
  CHECK(f.keys() == keys);

  const std::string stored = f.to_bytes(), deflated = f.to_bytes(true);
  CHECK(deflated.size() < stored.size() / 4);
  CHECK(f.to_bytes() == stored);        // reproducible (fixed timestamps)
  f.save("build/npz_test_stored.npz");  // numpy loads both (checked by hand)
  f.save("build/npz_test_deflated.npz", true);
  for (const std::string& bytes :
       {stored, deflated, nn::read_file("build/npz_test_stored.npz"), nn::read_file("build/npz_test_deflated.npz")}) {
    const NpzFile r = NpzFile::from_bytes(bytes, "w.npz");
    CHECK(r.keys() == keys);
    for (const std::string& k : keys) {
      INFO(k);
      CHECK(r.at(k).dtype == f.at(k).dtype);
      CHECK(r.at(k).shape == f.at(k).shape);
      CHECK(r.at(k).data == f.at(k).data);
    }
  }
  const NpzFile r = NpzFile::from_bytes(deflated, "w.npz");
  CHECK(r.at("i8").to_i64() == std::vector<int64_t>{std::numeric_limits<int64_t>::min(), 42});
  CHECK(r.at("b1").to_f64() == std::vector<double>{1, 0, 1});
  CHECK(r.at("f4").to_f64()[2] == double(3e-8f));
  CHECK(r.find("nope") == nullptr);
  CHECK_THROWS_WITH(r.at("nope"), Catch::Equals("w.npz: no array \"nope\""));
  CHECK_THROWS_WITH(r.at("f8").to_i64(), Catch::Contains("element 0 of a '<f8' array is 0.100000, not an int64"));
  CHECK(Array::from_f64({2}, {-3, 5}).to_i64() == std::vector<int64_t>{-3, 5});

  // The data is 64-byte aligned; a header too long for version 1.0 makes a 2.0 file.
  for (const std::string& k : keys) {
    const std::string npy = npz::write_npy(f.at(k));
    const size_t hlen = size_t(uint8_t(npy[8])) | size_t(uint8_t(npy[9])) << 8;
    CHECK((10 + hlen) % 64 == 0);
    CHECK(npy[10 + hlen - 1] == '\n');
  }
  const Array many_dims = Array::from_u8(std::vector<int64_t>(30000, 1), {9});
  const std::string v2 = npz::write_npy(many_dims);
  CHECK(v2[6] == 2);
  CHECK(le32(v2, 8) % 64 == 52);  // 12 + hlen is a multiple of 64
  CHECK(npz::parse_npy(v2, "v2").shape == many_dims.shape);

  CHECK_THROWS_AS(Array::from_f32({2, 2}, {1, 2, 3}), std::invalid_argument);
  CHECK_THROWS_AS(Array::from_f32({-1}, {}), std::invalid_argument);
  Array broken = Array::from_f32({2}, {1, 2});
  broken.shape = {3};
  NpzFile g;
  CHECK_THROWS_AS(g.set("x", broken), std::invalid_argument);
  CHECK_THROWS_AS(npz::write_npy(broken), std::invalid_argument);
  CHECK_THROWS_AS(broken.to_f64(), std::invalid_argument);
}

TEST_CASE("npz: corruption is detected", "[npz]") {
  using Catch::Contains;
  const std::string stored = small_archive().to_bytes();
  const size_t cd = le32(stored, stored.size() - 22 + 16);  // no comment: the EOCD is the last 22 bytes
  REQUIRE(NpzFile::from_bytes(stored, "ok.npz").keys().size() == 2);

  std::string data = stored;
  data[30 + 8 + 130] ^= 1;  // inside the first entry's array data (after "pose.npy" and the npy header)
  CHECK_THROWS_WITH(NpzFile::from_bytes(data, "c.npz"), Contains("c.npz: entry \"pose\": CRC-32 mismatch"));
  std::string crc = stored;
  crc[cd + 16] ^= 0x80;
  CHECK_THROWS_WITH(NpzFile::from_bytes(crc, "c.npz"), Contains("CRC-32 mismatch"));
  std::string method = stored;
  method[cd + 10] = 12;  // bzip2
  CHECK_THROWS_WITH(NpzFile::from_bytes(method, "c.npz"), Contains("entry \"pose\": unsupported compression method 12"));
  std::string central = stored;
  central[cd] = 'X';
  CHECK_THROWS_WITH(NpzFile::from_bytes(central, "c.npz"), Contains("bad signature in central directory entry 0"));
  std::string local = stored;
  local[0] = 'X';
  CHECK_THROWS_WITH(NpzFile::from_bytes(local, "c.npz"), Contains("entry \"pose\": bad local header signature"));
  std::string offset = stored;
  offset[cd + 42 + 1] = 0x7F;  // the local header offset, far beyond the file
  CHECK_THROWS_WITH(NpzFile::from_bytes(offset, "c.npz"), Contains("local header lies outside the file"));

  // An archive comment, holding an end-record signature of its own.
  std::string commented = stored;
  const std::string comment = std::string("PK\x05\x06", 4) + std::string(30, 'x');
  commented[commented.size() - 2] = char(comment.size());
  commented += comment;
  CHECK(NpzFile::from_bytes(commented, "k.npz").keys() == std::vector<std::string>{"pose", "faces"});

  // Deflated: flips in the compressed stream fail inflation or the CRC.
  const std::string deflated = small_archive().to_bytes(true);
  const size_t dcd = le32(deflated, deflated.size() - 22 + 16);
  REQUIRE(deflated.size() < stored.size());
  const size_t second = deflated.find("PK\x03\x04", 4);  // the next local header
  REQUIRE(second < dcd);
  int detected = 0, flips = 0;
  for (size_t at = 30 + 8; at + 1 < second; ++at, ++flips) {  // the last byte may hold only padding
    std::string d = deflated;
    d[at] ^= 0x5A;
    try {
      NpzFile::from_bytes(d, "d.npz");
    } catch (const nn::IoError&) {
      ++detected;
    }
  }
  CHECK(detected == flips);
}

TEST_CASE("npz: random byte damage gives IoError or a valid archive, never a crash", "[npz]") {
  const std::string files[] = {small_archive().to_bytes(), small_archive().to_bytes(true), nn::read_file(fixture("zip64.npz")),
                               nn::read_file(fixture("descriptor.npz"))};
  nn::Rng rng(2024);
  int refused = 0, trials = 0;
  for (const std::string& bytes : files) {
    for (size_t at = 0; at < bytes.size(); ++at) {
      std::string d = bytes;
      d[at] = char(rng.next_u64() & 0xFF);
      if (rng.below(4) == 0) d[rng.below(d.size())] = char(0xFF);
      ++trials;
      try {
        const NpzFile f = NpzFile::from_bytes(d, "r.npz");
        for (const std::string& k : f.keys()) CHECK(f.at(k).data.size() == uint64_t(f.at(k).numel()) * npz::item_size(f.at(k).dtype));
      } catch (const nn::IoError&) {
        ++refused;
      }
    }
  }
  CHECK(refused > trials / 2);
}
