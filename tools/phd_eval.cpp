// phd_eval — runs fitting methods on a benchmark folder and writes the paper-shaped
// tables (tools/app/eval_app.h): a results JSON and a markdown report.
#include "tools/app/eval_app.h"

int main(int argc, char** argv) { return app::eval_main(argc, argv); }
