// tools/app/body_app.h — the phd_body program (tools/phd_body.cpp is its main): build, inspect
// and picture SMPL-layout body models.
//
//   phd_body make   --makehuman DIR --out DIR     build phd_{neutral,female,male}.npz
//   phd_body info   FILE                          sizes, mean height and weight, ranges
//   phd_body render [FILE] --out PNG              mean shape and beta_0, beta_1 = +-2
#pragma once

namespace app {

int body_main(int argc, char** argv);

}  // namespace app
