// phd_train — trains the PointDiT prior and writes the shipped weights (tools/app/train_app.h).
#include "tools/app/train_app.h"

int main(int argc, char** argv) { return app::train_main(argc, argv); }
