// The TOML subset of calibration files (nn/io/toml.h): tables, the value kinds, arrays over
// several lines, comments; what it does not read is refused with the line.
#include <catch2/catch.hpp>

#include "nn/io/toml.h"

TEST_CASE("the TOML subset reads a calibration file's tables", "[io][toml]") {
  const std::string text =
      "\xEF\xBB\xBF# a calibration\n"
      "version = 2\n"
      "[cam_01]\n"
      "name = \"cam_01\"   # the camera's name\n"
      "size = [ 1088.0, 1920.0]\n"
      "matrix = [ [ 1681.2, 0.0, 532.9], [ 0.0, 1681.0, 948.1],\n"
      "           [ 0.0, 0.0, 1.0]]\n"
      "fisheye = false\n"
      "\n"
      "[\"cam 02\"]\n"
      "label = 'C:\\\\lab'\n"
      "count = +1_000\n"
      "distortions = [-0.0007, 2.1e-3]\n";
  const json::Value v = nn::parse_toml(text, "Calib.toml");
  CHECK(v.at("version").as_number() == 2);
  const json::Value& c1 = v.at("cam_01");
  CHECK(c1.at("name").as_string() == "cam_01");
  CHECK(c1.at("size")[1].as_number() == 1920);
  REQUIRE(c1.at("matrix").size() == 3);
  CHECK(c1.at("matrix")[2][2].as_number() == 1);
  CHECK(c1.at("matrix")[0][2].as_number() == Approx(532.9));
  CHECK_FALSE(c1.at("fisheye").as_bool());
  const json::Value& c2 = v.at("cam 02");
  CHECK(c2.at("label").as_string() == "C:\\\\lab");
  CHECK(c2.at("count").as_number() == 1000);
  CHECK(c2.at("distortions")[1].as_number() == Approx(2.1e-3));
  CHECK(v.members().size() == 3);  // version, cam_01, cam 02 in file order
  CHECK(v.members()[1].first == "cam_01");
}

TEST_CASE("TOML arrays may end with a comma, as Python's toml package writes them (Anipose)", "[io][toml]") {
  const std::string text =
      "[cam_0]\n"
      "name = \"A,]\"\n"
      "size = [ 1920, 1080,]\n"
      "matrix = [ [ 1400.0, 0.0, 960.0,], [ 0.0, 1400.0, 540.0,],\n"
      "  [ 0.0, 0.0, 1.0,],\n"
      "]\n";
  const json::Value v = nn::parse_toml(text, "calibration.toml");
  const json::Value& c = v.at("cam_0");
  CHECK(c.at("name").as_string() == "A,]");
  REQUIRE(c.at("size").size() == 2);
  CHECK(c.at("size")[1].as_number() == 1080);
  REQUIRE(c.at("matrix").size() == 3);
  CHECK(c.at("matrix")[2].size() == 3);
  CHECK(c.at("matrix")[1][2].as_number() == 540);
  CHECK_THROWS_WITH(nn::parse_toml("x = [,]\n", "t.toml"), Catch::Contains("the value of \"x\" is not read"));
  CHECK_THROWS_WITH(nn::parse_toml("x = [1,,]\n", "t.toml"), Catch::Contains("the value of \"x\" is not read"));
}

TEST_CASE("TOML the subset does not read is refused, naming the line", "[io][toml]") {
  const std::pair<const char*, const char*> rows[] = {
      {"a = 1\nb = {x = 1}\n", "t.toml:2: inline tables"},
      {"[[cams]]\n", "t.toml:1: arrays of tables"},
      {"[a]\nx = 1\n[a]\n", "t.toml:3: table [a] is given twice"},
      {"x = 1\nx = 2\n", "t.toml:2: \"x\" is given twice"},
      {"x = [1, 2,\n3\n", "t.toml:1: the array of \"x\" is not closed"},
      {"just words\n", "t.toml:1: expected 'key = value'"},
      {"x = inf\n", "t.toml:1: the value of \"x\" is not read"},
      {"x = \"a\\tb\"\n", "t.toml:1: escapes"},
      {"x = \"open\n", "t.toml:1: unterminated string"},
      {"bad key = 1\n", "t.toml:1: 'bad key' is not a bare name"},
      {"[a] junk\n", "t.toml:1: text after the table header"},
      {"x = 1]\n", "t.toml:1: ']' without '['"},
  };
  for (const auto& r : rows) {
    INFO(r.first);
    CHECK_THROWS_WITH(nn::parse_toml(r.first, "t.toml"), Catch::Contains(r.second));
  }
}
