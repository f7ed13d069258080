// The programs' shared ending on an exception: a UsageError is status 2, anything else 1.
#include <catch2/catch.hpp>

#include <stdexcept>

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
  try {
    throw std::runtime_error("broken");
  } catch (const std::exception&) {
    const app::Failure f = app::current_failure(" (see phd_test --help)");
    CHECK(f.code == 1);
    CHECK(f.message == "broken");
  }
}
