#include <cstdio>
#include <cstring>

#include "bench.h"

// Usage: phd_bench [summary|nn|body|synth|pointdit|train|fitter|sequence|all|video ...]: the named sections;
// without arguments the summary table (tests/bench/bench_summary.cpp).
int main(int argc, char** argv) {
  auto want = [&](const char* name) {
    if (argc < 2) return std::strcmp(name, "summary") == 0;
    for (int i = 1; i < argc; ++i)
      if (std::strcmp(argv[i], name) == 0 || (std::strcmp(argv[i], "all") == 0 && std::strcmp(name, "summary") != 0)) return true;
    return false;
  };
  if (want("summary")) bench::run_summary();
  if (want("nn")) bench::run_nn();
  if (want("body")) bench::run_body();
  if (want("synth")) bench::run_synth();
  if (want("pointdit")) bench::run_pointdit();
  if (want("train")) bench::run_train();
  if (want("fitter")) bench::run_fitter();
  if (want("sequence")) bench::run_sequence();
  for (int i = 1; i < argc; ++i)
    if (std::strcmp(argv[i], "video") == 0) bench::run_video();
  return 0;
}
