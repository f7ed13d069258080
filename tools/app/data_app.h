// tools/app/data_app.h — the phd_data program (tools/phd_data.cpp is its main): motion data.
//
//   phd_data poses      --cmu DIR --fps 30 --out FILE
//   phd_data crosscheck --cmu DIR
//   phd_data benchmark  --poses FILE --split val --subjects 8 --frames 60 --seed 1 --out DIR
//   phd_data demo       --frames 48 --seed 7 --out examples/demo
//   phd_data gmm        --poses FILE --components 8 --iterations 100 --seed 1 --out weights/gmm_pose.npz
#pragma once

namespace app {

int data_main(int argc, char** argv);

}  // namespace app
