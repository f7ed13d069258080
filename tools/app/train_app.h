// tools/app/train_app.h — the phd_train program (tools/phd_train.cpp is its main): trains the
// PointDiT prior (phd/train/trainer.h), with checkpoints and validation, and writes the weights.
#pragma once

namespace app {

int train_main(int argc, char** argv);

}  // namespace app
