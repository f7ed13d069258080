// tools/app/eval_app.h — the phd_eval program (tools/phd_eval.cpp is its main): runs fitting
// methods on a benchmark folder and writes the paper-shaped tables (eval/evaluate.h), a
// results JSON and a markdown report.
#pragma once

namespace app {

int eval_main(int argc, char** argv);

}  // namespace app
