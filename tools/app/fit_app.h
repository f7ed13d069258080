// tools/app/fit_app.h — the phd_fit program as a function (tools/phd_fit.cpp is its main), so
// the tests can run it on bad inputs. Everything is read and checked, and every frame
// fitted, before the first output is written; each output file is written atomically.
#pragma once

#include <string>
#include <vector>

namespace phd {

struct AppResult {
  int code = 0;         // 0 ok, 1 bad input or failure, 2 bad usage
  std::string message;  // the one-line error (empty when ok)
  std::vector<std::string> warnings;  // e.g. skipped frames
  std::string out_dir;
};

// args without the program name. Progress goes to stderr unless quiet.
AppResult fit_app(const std::vector<std::string>& args, bool quiet = false);

}  // namespace phd
