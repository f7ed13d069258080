// phd_data — motion data: the pose dataset, the BVH/AMC agreement check, benchmark sets, the
// demo, the GMM pose prior (tools/app/data_app.h).
#include "tools/app/data_app.h"

int main(int argc, char** argv) { return app::data_main(argc, argv); }
