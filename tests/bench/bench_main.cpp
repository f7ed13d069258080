#include <cstdio>
#include <cstring>

#include "bench.h"

// Usage: phd_bench [nn|body|synth|pointdit|fitter ...]: the named sections, or all.
int main(int argc, char** argv) {
  auto want = [&](const char* name) {
    if (argc < 2) return true;
    for (int i = 1; i < argc; ++i)
      if (std::strcmp(argv[i], name) == 0) return true;
    return false;
  };
  if (want("nn")) bench::run_nn();
  if (want("body")) bench::run_body();
  if (want("synth")) bench::run_synth();
  if (want("pointdit")) bench::run_pointdit();
  if (want("fitter")) bench::run_fitter();
  return 0;
}
