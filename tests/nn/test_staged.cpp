// Output folders staged in a temporary sibling and renamed into place (nn/io/staged.h),
// the JSON reader's byte-order mark and file-naming messages, and the JPEG structure
// check that fences off stb_image 2.27 (issue 19); parent_dir and make_parent_dirs.
#include <catch2/catch.hpp>

#include <cmath>
#include <string>
#include <vector>

#include <unistd.h>

#include "nn/io/io.h"
#include "nn/io/json.h"
#include "nn/io/staged.h"
#include "smpl/mocap/readers.h"
#include "smpl/render/render.h"

namespace {

const std::string kRoot = "build/test_staged";

std::string tmp_of(const std::string& out) { return out + ".tmp-" + std::to_string(long(getpid())); }

}  // namespace

TEST_CASE("a staged folder replaces the old one only when committed", "[io][staged]") {
  const std::string out = kRoot + "/out";
  nn::remove_tree(kRoot);
  {
    nn::StagedFolder s(out);
    CHECK(s.path() == tmp_of(out));
    nn::write_file_atomic(s.path() + "/a.txt", "1");
    nn::write_file_atomic(s.path() + "/old_only.txt", "x");
    CHECK_FALSE(nn::file_exists(out));  // nothing at OUT until the commit
    s.commit();
  }
  CHECK(nn::read_file(out + "/a.txt") == "1");
  CHECK(nn::file_exists(out + "/" + nn::StagedFolder::kMarker));
  CHECK_FALSE(nn::file_exists(tmp_of(out)));
  {  // an error mid-way: the old folder stays whole, the temporary goes
    nn::StagedFolder s(out);
    nn::write_file_atomic(s.path() + "/a.txt", "half");
  }
  CHECK(nn::read_file(out + "/a.txt") == "1");
  CHECK_FALSE(nn::file_exists(tmp_of(out)));
  {  // a rerun replaces the old contents, stale files included
    nn::StagedFolder s(out + "/");
    nn::write_file_atomic(s.path() + "/a.txt", "2");
    s.commit();
  }
  CHECK(nn::read_file(out + "/a.txt") == "2");
  CHECK_FALSE(nn::file_exists(out + "/old_only.txt"));
  CHECK_FALSE(nn::file_exists(out + ".old-" + std::to_string(long(getpid()))));
}

TEST_CASE("a staged folder removes dead runs' temporaries and spares foreign folders", "[io][staged]") {
  const std::string out = kRoot + "/out2";
  nn::remove_tree(kRoot);
  nn::make_dirs(out + ".tmp-999999999");  // no such process (above any pid_max)
  nn::make_dirs(out + ".old-999999998/sub");
  nn::make_dirs(out + ".tmp-notapid");
  {
    nn::StagedFolder s(out);
    CHECK_FALSE(nn::file_exists(out + ".tmp-999999999"));
    CHECK_FALSE(nn::file_exists(out + ".old-999999998"));
    CHECK(nn::file_exists(out + ".tmp-notapid"));  // not a staging name: left alone
  }
  // An existing folder without the marker is replaced only when the new one covers it.
  nn::make_dirs(out);
  nn::write_file_atomic(out + "/thesis.tex", "precious");
  {
    nn::StagedFolder s(out);
    nn::write_file_atomic(s.path() + "/results.json", "{}");
    CHECK_THROWS_WITH(s.commit(), Catch::StartsWith(out + ": holds \"thesis.tex\""));
  }
  CHECK(nn::read_file(out + "/thesis.tex") == "precious");
  CHECK_FALSE(nn::file_exists(tmp_of(out)));
  // Unusable names and a file in the way are refused before anything is written.
  CHECK_THROWS_AS(nn::StagedFolder(""), nn::IoError);
  CHECK_THROWS_AS(nn::StagedFolder(kRoot + "/.."), nn::IoError);
  nn::write_file_atomic(kRoot + "/a_file", "x");
  CHECK_THROWS_WITH(nn::StagedFolder(kRoot + "/a_file"), kRoot + "/a_file: exists and is not a folder");
}

TEST_CASE("JSON: a byte-order mark is skipped, typed-access errors name the file", "[io][json]") {
  const json::Value v = json::Value::parse("\xEF\xBB\xBF{\"a\": 1}", "bom.json");
  CHECK(v.at("a").as_number() == 1);
  try {
    v.at("beta");
    FAIL("no throw");
  } catch (const json::Error& e) {
    CHECK(json::in_source("truth.json", e) == "truth.json: missing key \"beta\"");
  }
  try {
    json::Value::parse("{", "x.json");
    FAIL("no throw");
  } catch (const json::Error& e) {
    CHECK(json::in_source("x.json", e) == e.what());  // names its file already
  }
}

TEST_CASE("JSON: the first non-finite number is found by its path", "[io][json]") {
  json::Value v = json::Value::object();
  v.set("ok", 1.5);
  json::Value frames = json::Value::array();
  frames.push_back(json::Value::object()).set("pose", json::Value::array());
  json::Value second = json::Value::object();
  const std::vector<double> pose = {0.0, std::nan("")};
  second.set("pose", json::Value::array(pose.begin(), pose.end()));
  std::string where;
  v.set("frames", frames);
  CHECK_FALSE(json::find_nonfinite(v, &where));
  frames.push_back(second);
  v.set("frames", frames);
  REQUIRE(json::find_nonfinite(v, &where));
  CHECK(where == ".frames[1].pose[1]");
  CHECK(json::find_nonfinite(json::Value(HUGE_VAL), &where));
  CHECK(where.empty());
}

TEST_CASE("BVH: an absurd frame time is refused and printed as a number", "[mocap]") {
  const std::string bvh =
      "HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 0\n  CHANNELS 3 Zrotation Xrotation Yrotation\n  End Site\n  {\n    OFFSET 0 1 0\n  }\n}\n"
      "MOTION\nFrames: 1\nFrame Time: 1e300\n0 0 0\n";
  CHECK_THROWS_WITH(mocap::parse_bvh(bvh, "slow.bvh"), "slow.bvh:13: the frame time 1e+300 s is above 60 s");
  const mocap::Clip c = mocap::parse_bvh(bvh.substr(0, bvh.find("1e300")) + "0.5\n0 0 0\n", "ok.bvh");
  CHECK_THROWS_WITH(c.resampled(0), "ok.bvh: resampled: bad frame rate 0 (must be positive)");
}

// The 613-byte baseline JPEG of tests/fuzz/regressions (stb_image_write, 16 x 16 grey;
// its SOF0 patched to 9000 x 7000, here patched back), with segments removed or altered.
TEST_CASE("JPEG: scans using undefined tables and bad frame headers are refused before stb", "[render][fuzz]") {
  std::string jpeg = nn::read_file("tests/fuzz/regressions/jpeg_9000x7000_in_613_bytes.jpg");
  const size_t sof = jpeg.find("\xFF\xC0");
  jpeg[sof + 5] = 0, jpeg[sof + 6] = 16, jpeg[sof + 7] = 0, jpeg[sof + 8] = 16;
  REQUIRE(render::Image::decode(jpeg, "ok.jpg").width == 16);
  auto without = [&](unsigned char marker) {  // every segment with this marker removed
    std::string s = jpeg;
    for (size_t at; (at = s.find(std::string("\xFF") + char(marker))) != std::string::npos && at < s.find("\xFF\xDA");)
      s.erase(at, 2 + (size_t(uint8_t(s[at + 2])) << 8 | uint8_t(s[at + 3])));
    return s;
  };
  CHECK_THROWS_WITH(render::Image::decode(without(0xC4), "no_dht.jpg"),
                    Catch::StartsWith("no_dht.jpg: corrupt JPEG: scan at byte") && Catch::Contains("DC Huffman table 0, which no DHT"));
  CHECK_THROWS_WITH(render::Image::decode(without(0xDB), "no_dqt.jpg"), Catch::Contains("quantisation table 0, which no DQT"));
  std::string zero = jpeg;
  zero[sof + 7] = 0, zero[sof + 8] = 0;
  CHECK_THROWS_WITH(render::Image::decode(zero, "zero.jpg"), "zero.jpg: corrupt JPEG: frame of 0x16 pixels");
  std::string two = jpeg;  // 2 components: stb reads 1, 3 or 4
  two[sof + 9] = 2;
  CHECK_THROWS_WITH(render::Image::decode(two, "two.jpg"), "two.jpg: corrupt JPEG: 2 components (1, 3 or 4 are read)");
  // A DHT whose 1-bit codes outnumber the two a bit can hold.
  const std::string dht("\xFF\xC4\x00\x16\x00\x03\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\x01\x02\x03", 24);
  CHECK_THROWS_WITH(render::Image::decode(jpeg.substr(0, 2) + dht + jpeg.substr(2), "kraft.jpg"),
                    "kraft.jpg: corrupt JPEG: Huffman table at byte 6 has more codes of 1 bits than fit");
}

TEST_CASE("parent_dir names the folder holding a path", "[io]") {
  CHECK(nn::parent_dir("a/b/c.json") == "a/b");
  CHECK(nn::parent_dir("c.json") == ".");
  CHECK(nn::parent_dir("/c.json") == "/");
  CHECK(nn::parent_dir("out/") == "out");
}

TEST_CASE("make_parent_dirs makes the folder holding a file, and nothing for a bare name", "[io]") {
  const std::string dir = kRoot + "/parents";
  nn::remove_tree(dir);
  nn::make_parent_dirs(dir + "/a/b/file.json");
  CHECK(nn::file_exists(dir + "/a/b"));
  CHECK_FALSE(nn::file_exists(dir + "/a/b/file.json"));
  nn::make_parent_dirs("bare_name.json");  // the working folder: nothing to make
  CHECK_FALSE(nn::file_exists("bare_name.json"));
  nn::write_file_atomic(dir + "/plain", "x");
  CHECK_THROWS_WITH(nn::make_parent_dirs(dir + "/plain/file.json"), Catch::Contains("exists and is not a folder"));
}

TEST_CASE("an output folder that cannot be made is named as the output, not by its temporary", "[nn][staged]") {
  if (!nn::file_exists("/proc/self")) {
    WARN("skipped: no /proc (a folder where nothing can be created, even as root)");
    return;
  }
  CHECK_THROWS_WITH(nn::StagedFolder("/proc/phd_test_out"),
                    Catch::StartsWith("/proc/phd_test_out: cannot write the output folder (its temporary sibling /proc/phd_test_out.tmp-"));
}
