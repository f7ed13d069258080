// The Catch2 main (Debian's catch2 2.x, single header). Run as `phd_tests --as-phd-fit ARGS`
// it is phd_fit instead: the --jobs tests (tests/tools/test_jobs.cpp) run their jobs as child
// processes of this binary, which need not have built ./phd_fit.
#define CATCH_CONFIG_RUNNER
#include <catch2/catch.hpp>

#include <cstring>

#include "tools/app/fit_app.h"

int main(int argc, char** argv) {
  if (argc > 1 && std::strcmp(argv[1], "--as-phd-fit") == 0) return app::fit_main(argc - 1, argv + 1);
  return Catch::Session().run(argc, argv);
}
