// phd_fit — a video's 2D keypoints in, a personalised 3D body per frame out (tools/app/fit_app.h).
// Without input options it fits the shipped demo (examples/demo).
#include "tools/app/fit_app.h"

int main(int argc, char** argv) { return app::fit_main(argc, argv); }
