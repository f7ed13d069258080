// JSON, safetensors, the RNG, the arena, the tape printer and the progress display.
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <sstream>
#include <string>
#include <utility>

#include <sys/stat.h>
#include <unistd.h>
#include <vector>

#include "nn/io/io.h"
#include "nn/io/json.h"
#include "nn/io/safetensors.h"
#include "nn/ops.h"
#include "nn/progress.h"
#include "nn/rng.h"
#include "tests/test_util.h"

using namespace nn;

TEST_CASE("JSON parses and round-trips", "[io][json]") {
  const std::string text = R"({"a": [1, 2.5, -3e2, true, null], "s": "x\"y\\n\u00e9\ud83d\ude00", "o": {}, "e": []})";
  const json::Value v = json::Value::parse(text);
  CHECK(v.at("a").size() == 5);
  CHECK(v.at("a")[2].as_number() == -300.0);
  CHECK(v.at("a")[3].as_bool());
  CHECK(v.at("a")[4].is_null());
  CHECK(v.at("s").as_string() == "x\"y\\n\xc3\xa9\xf0\x9f\x98\x80");
  CHECK(v.find("missing") == nullptr);
  const json::Value again = json::Value::parse(v.dump(2));
  CHECK(again.dump() == v.dump());
  CHECK(json::Value(0.1).dump() == "0.1");  // shortest round trip
  CHECK(json::Value(std::nan("")).dump() == "null");
}

TEST_CASE("JSON numbers below the smallest double read as the nearest one; only those above the largest are refused", "[io][json]") {
  // Each text and the double it reads as (1e-330 was refused as "number out of range").
  const std::string tiny_fraction = "0." + std::string(400, '0') + "1e5";  // 1e-396
  const std::vector<std::pair<std::string, double>> rows = {{"1e-330", 0.0},
                                                            {"-1e-330", -0.0},
                                                            {"4e-320", 4e-320},
                                                            {"2.4703282292062328e-324", 4.9406564584124654e-324},
                                                            {"1e-99999999999999999999", 0.0},
                                                            {tiny_fraction, 0.0},
                                                            {"123.5e-400", 0.0}};
  for (const auto& [text, want] : rows) {
    INFO("input: " << text);
    const double v = json::Value::parse("[" + text + "]", "u.json")[0].as_number();
    CHECK(v == want);
    CHECK(std::signbit(v) == std::signbit(want));
  }
  const std::string huge_integer = "1" + std::string(400, '0') + "e-10";  // 1e390
  for (const std::string& text : {std::string("1e400"), std::string("-1e400"), huge_integer, std::string("0.5e99999999999999999999")})
    CHECK_THROWS_WITH(json::Value::parse("[" + text + "]", "o.json"), Catch::StartsWith("o.json:1:2: number out of range"));
}

TEST_CASE("malformed JSON gives a located message", "[io][json]") {
  const char* bad[] = {"",   "{", "[1,]", "{\"a\" 1}",       "[1 2]",       "\"abc",      "tru",  "01",
                       "1.", "-", "[1]x", "{\"a\":\"\\q\"}", "\"\\ud800\"", "[\"\x01\"]", "1e999"};
  for (const char* t : bad) {
    INFO("input: " << t);
    CHECK_THROWS_AS(json::Value::parse(t, "f.json"), json::Error);
  }
  CHECK_THROWS_WITH(json::Value::parse("{\n  \"a\": [1,\n  2 x]}", "k.json"), Catch::StartsWith("k.json:3:5:"));
  // Not UTF-8 text, or no text at all: said as such.
  const std::string utf16le("\xFF\xFE[\0]\0", 6), utf16_no_bom("[\0]\0", 4), utf16be("\xFE\xFF\0[\0]", 6);
  for (const std::string& t : {utf16le, utf16_no_bom, utf16be})
    CHECK_THROWS_WITH(json::Value::parse(t, "u.json"), Catch::StartsWith("u.json:1:1: the text is UTF-16 or UTF-32, not UTF-8"));
  CHECK_THROWS_WITH(json::Value::parse("", "e.json"), Catch::Contains("e.json:1:1: the file is empty"));
  CHECK_THROWS_WITH(json::Value::parse(" \r\n", "b.json"), Catch::Contains("no JSON value, only blanks"));
  std::string deep(2000, '[');
  CHECK_THROWS_WITH(json::Value::parse(deep), Catch::Contains("nesting"));
  CHECK_THROWS_WITH(json::Value::parse("[1]").at("k"), Catch::Contains("expected an object"));
  // A key twice in one object is refused at the second; the same key in two objects is fine.
  CHECK_THROWS_WITH(json::Value::parse("{\"a\": 1, \"b\": 2, \"a\": 3}", "d.json"), Catch::StartsWith("d.json:1:18: duplicate key \"a\""));
  CHECK(json::Value::parse("{\"a\": {\"a\": 1}, \"b\": [{\"a\": 2}, {\"a\": 3}]}").at("a").at("a").as_number() == 1);
}

TEST_CASE("half precision conversion", "[io][safetensors]") {
  CHECK(float_to_half(1.0f) == 0x3C00);
  CHECK(float_to_half(-2.0f) == 0xC000);
  CHECK(float_to_half(65504.0f) == 0x7BFF);
  CHECK(float_to_half(1e6f) == 0x7C00);
  CHECK(half_to_float(0x0001) == Approx(5.960464477539063e-08));
  CHECK(std::isnan(half_to_float(float_to_half(std::nanf("")))));
  for (uint32_t h = 0; h < 0x7C00; ++h) CHECK(float_to_half(half_to_float(uint16_t(h))) == h);
  CHECK(float_to_half(1.0f + 1.0f / 2048) == 0x3C00);  // a tie rounds to even
}

TEST_CASE("safetensors round trip and errors", "[io][safetensors]") {
  SafeTensors st;
  const float a[] = {1, 2, 3, 4, 5, 6};
  const double b[] = {0.125, -7};
  st.add_f32("a", {2, 3}, a);
  st.add_f16("h", {6}, a);
  st.add_f64("b", {2}, b);
  st.metadata["config"] = "{\"width\": 256}";
  const std::string bytes = st.to_bytes();
  const SafeTensors r = SafeTensors::from_bytes(bytes, "w.safetensors");
  CHECK(r.read_f32("a", {2, 3}) == std::vector<float>(a, a + 6));
  CHECK(r.read_f32("h") == std::vector<float>(a, a + 6));
  CHECK(r.read_f64("b")[0] == 0.125);
  CHECK(r.metadata.at("config") == "{\"width\": 256}");
  CHECK_THROWS_WITH(r.read_f32("a", {3, 2}), Catch::Contains("has shape [2, 3], expected [3, 2]"));
  CHECK_THROWS_WITH(r.at("nope"), Catch::Contains("w.safetensors: no tensor \"nope\""));
  // Every truncation is an error, never a crash.
  for (size_t n = 0; n < bytes.size(); ++n) CHECK_THROWS_AS(SafeTensors::from_bytes(bytes.substr(0, n), "t"), IoError);
  std::string wrong = bytes;
  const size_t at = wrong.find("\"F64\"");
  wrong.replace(at, 5, "\"F32\"");  // size no longer matches the shape
  CHECK_THROWS_WITH(SafeTensors::from_bytes(wrong, "x"), Catch::Contains("bytes, its shape needs"));
  CHECK_THROWS_WITH(SafeTensors::load("/nonexistent/w.safetensors"), Catch::Contains("/nonexistent/w.safetensors: cannot open"));
  // A tensor named twice: refused (the second entry had replaced the first, its bytes read
  // from wherever the second's offsets pointed).
  std::string twice =
      "{\"a\":{\"dtype\":\"F32\",\"shape\":[1],\"data_offsets\":[0,4]},"
      "\"a\":{\"dtype\":\"F32\",\"shape\":[1],\"data_offsets\":[4,8]}}";
  twice = std::string(1, char(twice.size())) + std::string(7, '\0') + twice + std::string(8, '\0');
  CHECK_THROWS_WITH(SafeTensors::from_bytes(twice, "d.safetensors"),
                    Catch::Contains("d.safetensors") && Catch::Contains("duplicate key \"a\""));
}

TEST_CASE("atomic writes leave no temporary file", "[io]") {
  const std::string p = "build/test_atomic.txt";
  write_file_atomic(p, "hello");
  CHECK(read_file(p) == "hello");
  CHECK_THROWS_AS(write_file_atomic("/nonexistent-dir/x.txt", "x"), IoError);
  std::remove(p.c_str());
}

// --bvh /dev/null (or /dev/full, /dev/stdout) renamed a file over the device node: as root
// /dev/null became a regular file. A FIFO here stands for the device (replacing it harms nothing).
TEST_CASE("atomic writes refuse to replace what is no regular file: a device, a pipe, a link to one", "[io]") {
  const std::string fifo = "build/test_atomic.fifo", link = "build/test_atomic_link.fifo";
  std::remove(fifo.c_str());
  std::remove(link.c_str());
  std::remove("build/test_atomic_first.txt");
  REQUIRE(mkfifo(fifo.c_str(), 0600) == 0);
  REQUIRE(symlink("test_atomic.fifo", link.c_str()) == 0);
  for (const std::string& p : {fifo, link}) {
    INFO(p);
    CHECK_THROWS_WITH(write_file_atomic(p, "x"),
                      p + ": not a regular file (a device, pipe or socket), which is not replaced: give the path of a file");
    CHECK_THROWS_WITH(write_files_atomic({{"build/test_atomic_first.txt", "a"}, {p, "x"}}), Catch::Contains("not a regular file"));
    CHECK_FALSE(file_exists(p + ".tmp." + std::to_string(long(getpid()))));
  }
  struct stat st;
  CHECK((lstat(fifo.c_str(), &st) == 0 && S_ISFIFO(st.st_mode)));
  CHECK((lstat(link.c_str(), &st) == 0 && S_ISLNK(st.st_mode)));
  CHECK_FALSE(file_exists("build/test_atomic_first.txt"));
  std::remove(fifo.c_str());
  std::remove(link.c_str());
}

TEST_CASE("list_dir names a folder's entries sorted; is_dir tells folders from files", "[io]") {
  const std::string d = "build/test_list_dir";
  make_dirs(d + "/sub");
  for (const char* n : {"b.json", "a.json", "c.png"}) write_file_atomic(d + "/" + n, "x");
  CHECK(list_dir(d) == std::vector<std::string>{"a.json", "b.json", "c.png", "sub"});
  CHECK(is_dir(d + "/sub"));
  CHECK_FALSE(is_dir(d + "/a.json"));
  CHECK_FALSE(is_dir(d + "/none"));
  CHECK_THROWS_WITH(list_dir(d + "/none"), Catch::Contains(d + "/none: cannot open folder"));
  CHECK_THROWS_AS(list_dir(d + "/a.json"), IoError);
  for (const char* n : {"a.json", "b.json", "c.png"}) std::remove((d + "/" + n).c_str());
  rmdir((d + "/sub").c_str());
  rmdir(d.c_str());
}

TEST_CASE("shipped files are found from any working directory", "[io]") {
  const std::string rel = "weights/pointdit.safetensors";
  REQUIRE(file_exists(rel));  // the suite runs from the repository root
  CHECK(resource_path(rel) == rel);
  CHECK(resource_path("/nonexistent/x") == "/nonexistent/x");
  char cwd[4096];
  REQUIRE(getcwd(cwd, sizeof cwd) != nullptr);
  REQUIRE(chdir("/") == 0);
  const std::string found = resource_path(rel), missing = resource_path("no/such/resource");
  REQUIRE(chdir(cwd) == 0);
  CHECK(found == std::string(cwd) + "/" + rel);
  CHECK(missing == "no/such/resource");  // unchanged, so that the error names it
}

TEST_CASE("the RNG is reproducible and has the right moments", "[nn][rng]") {
  Rng a(123), b(123);
  for (int i = 0; i < 100; ++i) CHECK(a.next_u64() == b.next_u64());
  Rng r(5);
  const int n = 200000;
  double s = 0, s2 = 0, u = 0;
  int below = 0;
  for (int i = 0; i < n; ++i) {
    const double x = r.normal();
    s += x;
    s2 += x * x;
    u += r.uniform();
    below += r.below(10) < 3;
  }
  CHECK(std::fabs(s / n) < 0.01);
  CHECK(std::fabs(s2 / n - 1) < 0.01);
  CHECK(std::fabs(u / n - 0.5) < 0.005);
  CHECK(std::fabs(double(below) / n - 0.3) < 0.005);
  Rng c(1);
  const Rng::State st = c.state();
  const double x1 = c.normal();
  c.set_state(st);
  CHECK(c.normal() == x1);
}

TEST_CASE("the arena merges its blocks at reset", "[nn][tape]") {
  Arena ar(1024);
  for (int i = 0; i < 10; ++i) ar.alloc<float>(1000);
  const size_t cap = ar.capacity();
  CHECK(cap >= 40000);
  ar.reset();
  CHECK(ar.used() == 0);
  CHECK(ar.capacity() == cap);
  const char* p0 = static_cast<char*>(ar.alloc_bytes(40000));
  CHECK(reinterpret_cast<uintptr_t>(p0) % 64 == 0);
}

TEST_CASE("the tape prints every op with shapes and FLOPs", "[nn][tape]") {
  Tape<float> tp;
  Tensor<float> x = tp.leaf(Shape{2, 8, 12}, true);
  Tensor<float> w = tp.leaf(Shape{36, 12}, true);
  Tensor<float> y = attention(tp, linear(tp, layer_norm(tp, x), w, nullptr), 2);
  tp.backward(mean_all(tp, y));
  std::ostringstream os;
  tp.print(os);
  const std::string s = os.str();
  CHECK(s.find("layer_norm") != std::string::npos);
  CHECK(s.find("[2, 8, 12] [36, 12]") != std::string::npos);
  CHECK(s.find("attention") != std::string::npos);
  CHECK(s.find("total") != std::string::npos);
  CHECK(tp.nodes()[1].flops == Approx(2.0 * 16 * 12 * 36));
}

TEST_CASE("gradient buffers are zeroed late: every gradient is right after backward, read or not", "[nn][tape]") {
  Tape<double> tp;
  for (int pass = 0; pass < 2; ++pass) {  // the second pass reuses the arena's dirty memory
    tp.reset();
    Tensor<double> x = tp.leaf(Shape{3});
    for (int i = 0; i < 3; ++i) x.data[i] = i + 1.0;
    const Tensor<double> y = scale(tp, x, 2.0);
    const Tensor<double> z = mul(tp, y, y);
    const Tensor<double> unread = exp(tp, y);
    const Tensor<double> w = sum_all(tp, z);
    tp.backward(w);
    for (int i = 0; i < 3; ++i) {
      CHECK(z.grad[i] == 1.0);
      CHECK(y.grad[i] == 2 * y.data[i]);
      CHECK(x.grad[i] == 4 * y.data[i]);
      CHECK(unread.grad[i] == 0.0);
    }
    // A second backward zeroes nothing: it adds to every gradient the first left (w's 1
    // becomes 2, z's 1 + 2, y's 4 + 2 * 2 * 3, x's 8 + 2 * 16).
    tp.backward(w);
    CHECK(x.grad[0] == 40.0);
    for (int i = 0; i < 3; ++i) y.grad[i] = unread.grad[i] = -7;  // dirty the arena for the next pass
  }
  // Seeded at an intermediate output that a later node reads: the seed is kept.
  tp.reset();
  Tensor<double> x = tp.leaf(Shape{3});
  for (int i = 0; i < 3; ++i) x.data[i] = i + 1.0;
  const Tensor<double> y = scale(tp, x, 2.0);
  const Tensor<double> z = mul(tp, y, y);
  (void)z;
  const double seed[3] = {1, 0, 0};
  tp.backward(y, seed);
  CHECK(x.grad[0] == 2.0);
  CHECK(x.grad[1] == 0.0);
}

TEST_CASE("ops that assign a fresh input gradient give the gradients of adding into zeros", "[nn][tape]") {
  // h1 -> attention, h2 -> linear, h3 -> gelu, h4 -> linear: each intermediate's last reader
  // assigns its gradient. With `extra`, a weight-zero reader after each takes that role:
  // the buffers are zeroed and added into.
  Rng rng(31);
  std::vector<float> xv(2 * 5 * 12), w1(36 * 12), w2(12 * 12), w3(12 * 12);
  for (auto* v : {&xv, &w1, &w2, &w3})
    for (float& e : *v) e = float(rng.normal() * 0.3);
  for (const bool reference : {false, true}) {
    std::vector<float> grads[2];
    for (const bool extra : {false, true}) {
      Tape<float> tp;
      tp.reference_kernels = reference;
      const Tensor<float> dirt = tp.empty(Shape{1 << 16});  // the arena's memory not zero, as in a reused tape
      std::fill(dirt.data, dirt.data + dirt.numel(), NAN);
      tp.reset();
      Tensor<float> x = tp.leaf(Shape{2, 5, 12}), W1 = tp.leaf(Shape{36, 12}), W2 = tp.leaf(Shape{12, 12}), W3 = tp.leaf(Shape{12, 12});
      std::copy(xv.begin(), xv.end(), x.data);
      std::copy(w1.begin(), w1.end(), W1.data);
      std::copy(w2.begin(), w2.end(), W2.data);
      std::copy(w3.begin(), w3.end(), W3.data);
      const Tensor<float> h1 = linear(tp, x, W1, nullptr);
      const Tensor<float> h2 = attention(tp, h1, 2);
      const Tensor<float> h3 = linear(tp, h2, W2, nullptr);
      const Tensor<float> h4 = gelu(tp, h3);
      Tensor<float> loss = mean_all(tp, square(tp, linear(tp, h4, W3, nullptr)));
      if (extra)
        for (const Tensor<float>* h : {&h1, &h2, &h3, &h4}) loss = add(tp, loss, scale(tp, sum_all(tp, *h), 0.0));
      tp.backward(loss);
      for (const Tensor<float>& t : {x, W1, W2, W3}) grads[extra].insert(grads[extra].end(), t.grad, t.grad + t.numel());
    }
    INFO((reference ? "reference kernels" : "fast kernels"));
    CHECK(grads[0] == grads[1]);
  }
}

TEST_CASE("a tape profile counts each op kind's forward and backward calls; without one nothing is timed", "[nn][tape]") {
  Tape<float> tp;
  Tensor<float> x = tp.leaf(Shape{2, 8, 12}, true);
  Tensor<float> w = tp.leaf(Shape{12, 12}, true);
  auto run = [&] {
    tp.reset();
    Tensor<float> h = linear(tp, layer_norm(tp, x), w, nullptr);
    h = linear(tp, gelu(tp, h), w, nullptr);
    tp.backward(mean_all(tp, h));
  };
  run();
  for (const auto& n : tp.nodes()) CHECK((n.fwd_seconds == 0 && n.bwd_seconds == 0));
  TapeProfile prof;
  tp.set_profile(&prof);
  run();
  run();
  tp.set_profile(nullptr);
  run();  // not counted
  const std::vector<OpTime> v = prof.sorted(true);
  auto find = [&](const char* name) {
    for (const OpTime& t : v)
      if (std::string(t.op->name) == name) return t;
    return OpTime{};
  };
  CHECK(find("linear").forward_calls == 4);
  CHECK(find("linear").backward_calls == 4);
  CHECK(find("layer_norm").backward_calls == 2);
  CHECK(find("gelu").forward_calls == 2);
  CHECK(find("reshape").forward_calls == 2);  // mean_all's view
  CHECK(find("mean").backward_calls == 2);
  CHECK(find("softmax").op == nullptr);
  CHECK(find("(grad zeroing)").backward_calls > 0);  // the late zeroing of gradient buffers (nn/tape.h)
  CHECK(v.size() == 6);
  for (size_t i = 1; i < v.size(); ++i) CHECK(v[i - 1].backward_seconds >= v[i].backward_seconds);
  TapeProfile twice;
  twice.merge(prof);
  twice.merge(prof);
  CHECK(twice.sorted(false).size() == 6);
  CHECK(twice.backward_seconds() == Approx(2 * prof.backward_seconds()));
  std::ostringstream os;
  prof.print(os, 3, 2);
  const std::string s = os.str();
  CHECK(s.find("backward by op kind") != std::string::npos);
  CHECK(s.find("forward by op kind") < s.size());
  CHECK(s.find("linear") != std::string::npos);
}

TEST_CASE("off a terminal the progress display prints its end once, with the last note", "[io][progress]") {
  // stderr into a file for the bar's lifetime (a file is no terminal).
  char path[] = "/tmp/phd_progress_XXXXXX";
  const int fd = mkstemp(path);
  REQUIRE(fd >= 0);
  std::fflush(stderr);
  const int saved = dup(2);
  dup2(fd, 2);
  {
    nn::ProgressBar bar("work", 3, "items");
    for (long i = 1; i <= 3; ++i) bar.update(i, "loss " + std::to_string(i));
    bar.finish();
    bar.finish();  // a second finish prints nothing
  }
  std::fflush(stderr);
  dup2(saved, 2);
  close(saved);
  close(fd);
  const std::string out = nn::read_file(path);
  std::remove(path);
  INFO(out);
  CHECK(std::count(out.begin(), out.end(), '\n') == 1);  // updates within 5 s draw nothing; the end once
  CHECK(out.find("work [########################] 100% 3/3") == 0);
  CHECK(out.find("loss 3") != std::string::npos);
}
