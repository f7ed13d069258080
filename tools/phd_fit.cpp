// phd_fit — a video's 2D keypoints in, a personalised 3D body per frame out (tools/app/fit_app.h).
// Without arguments it fits the shipped demo (examples/demo).
#include <cstdio>
#include <string>
#include <vector>

#include "tools/app/fit_app.h"

int main(int argc, char** argv) {
  const std::vector<std::string> args(argv + 1, argv + argc);
  const phd::AppResult r = phd::fit_app(args);
  if (r.code != 0) std::fprintf(stderr, "phd_fit: %s\n", r.message.c_str());
  return r.code;
}
