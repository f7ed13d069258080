// phd_body — build, inspect and picture SMPL-layout body models (tools/app/body_app.h).
#include "tools/app/body_app.h"

int main(int argc, char** argv) { return app::body_main(argc, argv); }
