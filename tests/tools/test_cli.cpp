// The programs' shared ending on an exception (a UsageError is status 2, anything else 1)
// and the strict option parsing.
#include <catch2/catch.hpp>

#include <stdexcept>
#include <string>
#include <vector>

#include "tools/app/cli.h"

TEST_CASE("an exception becomes the program's exit status and one message", "[app]") {
  CHECK(app::run_main("phd_test", [] { return 0; }) == 0);
  CHECK(app::run_main("phd_test", [] { return 3; }) == 3);
  CHECK(app::run_main("phd_test", []() -> int { throw app::UsageError("--x is bad"); }) == 2);
  CHECK(app::run_main("phd_test", []() -> int { throw nn::IoError("f.json: cannot open"); }) == 1);
  try {
    throw app::UsageError("--x is bad");
  } catch (const std::exception&) {
    const app::Failure f = app::current_failure(" (see phd_test --help)");
    CHECK(f.code == 2);
    CHECK(f.message == "--x is bad (see phd_test --help)");
  }
  // Cli's unknown-option message points at --help already: the hint is not added twice.
  try {
    app::Cli cli("phd_test", "test");
    std::vector<char*> argv = {const_cast<char*>("phd_test"), const_cast<char*>("--#")};
    cli.parse(int(argv.size()), argv.data());
    FAIL("no UsageError");
  } catch (const std::exception&) {
    const app::Failure f = app::current_failure(" (see phd_test --help)");
    CHECK(f.code == 2);
    CHECK(f.message == "unknown option --# (see phd_test --help)");
  }
  try {
    throw std::runtime_error("broken");
  } catch (const std::exception&) {
    const app::Failure f = app::current_failure(" (see phd_test --help)");
    CHECK(f.code == 1);
    CHECK(f.message == "broken");
  }
}

TEST_CASE("options are parsed strictly, with ranges, and overflow is an error", "[app]") {
  auto parsed = [](std::vector<std::string> args) {
    app::Cli cli("phd_test", "test");
    cli.option("n", "5", "count").option("x", "0.5", "number").option("out", "o", "output");
    std::vector<char*> argv = {const_cast<char*>("phd_test")};
    for (std::string& a : args) argv.push_back(&a[0]);
    cli.parse(int(argv.size()), argv.data());
    return cli;
  };
  CHECK(parsed({}).integer("n", 0, 10) == 5);
  CHECK(parsed({"--n", "+7"}).integer("n", 0, 10) == 7);
  CHECK(parsed({"--x", "1e-3"}).num("x", 0, 1) == 0.001);
  CHECK_THROWS_WITH(parsed({"--n", "4294967296"}).integer("n", 0, 1000000), "--n: 4294967296 is above the largest allowed value, 1000000");
  CHECK_THROWS_WITH(parsed({"--n", "4294967297"}).integer("n"), "--n: 4294967297 is above the largest allowed value, 2147483647");
  CHECK_THROWS_WITH(parsed({"--n", "0"}).integer("n", 1, 10), "--n: 0 is below the smallest allowed value, 1");
  CHECK_THROWS_WITH(parsed({"--n", "99999999999999999999"}).integer("n", 0, 10),
                    Catch::StartsWith("--n: 99999999999999999999 is out of range"));
  for (const char* bad : {"", "1.5", "1e3", "0x10", " 3", "3 ", "-"})
    CHECK_THROWS_AS(parsed({"--n", bad}).integer("n", -10, 10), app::UsageError);
  for (const char* bad : {"", "nan", "inf", "1e400", "1,5", "0.5x"}) CHECK_THROWS_AS(parsed({"--x", bad}).num("x"), app::UsageError);
  CHECK_THROWS_WITH(parsed({"--x", "2"}).num("x", 0, 1), "--x: 2 is above the largest allowed value, 1");
  CHECK(parsed({}).output_path("out") == "o");
  CHECK_THROWS_WITH(parsed({"--out", ""}).output_path("out"), "--out: needs a path, got nothing");
}

TEST_CASE("a height given in centimetres is refused with the value in metres", "[app]") {
  auto height = [](const char* v) {
    app::Cli cli("phd_test", "test");
    cli.option("height", "", "metres");
    std::vector<char*> argv = {const_cast<char*>("phd_test"), const_cast<char*>("--height"), const_cast<char*>(v)};
    cli.parse(int(argv.size()), argv.data());
    return cli.height_m("height");
  };
  CHECK(height("1.80") == 1.80);
  CHECK_THROWS_WITH(height("180"), "--height 180: the height is in metres (180 cm is --height 1.80)");
  CHECK_THROWS_AS(height("180"), app::UsageError);
  CHECK_THROWS_WITH(height("3"), Catch::Contains("above the largest allowed value, 2.6"));
  CHECK_THROWS_WITH(height("0.2"), Catch::Contains("below the smallest allowed value, 0.5"));
}
