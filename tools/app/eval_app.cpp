// tools/app/eval_app.cpp — phd_eval: the options, the evaluation and its two files.
#include "tools/app/eval_app.h"

#include <climits>
#include <cstdio>
#include <string>

#include "eval/evaluate.h"
#include "nn/io/io.h"
#include "nn/io/json.h"
#include "nn/io/staged.h"
#include "nn/progress.h"
#include "tools/app/cli.h"

namespace app {

namespace {

int run_eval(int argc, char** argv) {
  std::string methods_help = "comma-separated methods, or all:";
  for (const eval::Method& m : eval::known_methods()) methods_help += "\n      " + m.name + ": " + m.description;
  Cli cli("phd_eval", "Evaluate fitting methods on a benchmark folder (phd_data benchmark) and write the tables of the paper.");
  cli.option("bench", "bench/cmu-val", "benchmark folder")
      .option("methods", "sample,data,phd-no-angle,phd", methods_help)
      .option("subjects", "0", "use the first N subjects (0: all)")
      .option("frames", "0", "use the first N frames of each subject (0: all)")
      .option("iterations", "100", "fitting iterations per frame")
      .option("batch", "32", "frames fitted together")
      .option("refresh-every", std::to_string(phd::FitOptions{}.refresh_every), "iterations between point-distillation rounds")
      .option("guidance", number_text(phd::FitOptions{}.guidance),
              "classifier-free guidance weight of the prior (1: one network pass per step)")
      .option("seed", "1", "random seed of the fitting (prior samples, re-noising)")
      .option("body-model", "weights/body/phd_neutral.npz", "body model (.npz)")
      .option("weights", "weights/pointdit.safetensors", "PointDiT weights")
      .option("out", "out/eval", "output folder: results.json and report.md");
  if (cli.parse_or_help(argc, argv)) return 0;
  std::vector<eval::Method> methods;
  try {
    methods = eval::parse_methods(cli.str("methods"));
  } catch (const std::invalid_argument& e) {
    throw UsageError(std::string("--methods: ") + e.what());
  }
  eval::EvalOptions opt;
  opt.iterations = int(cli.integer("iterations", 0, 1000000));
  opt.batch = int(cli.integer("batch", 1, 4096));
  opt.seed = uint64_t(cli.integer("seed", 0, LONG_MAX));
  opt.refresh_every = int(cli.integer("refresh-every", 1, 1000000));
  opt.guidance = cli.num("guidance", 0, 20);
  const int subjects = int(cli.integer("subjects", 0, 1000000)), frames = int(cli.integer("frames", 0, 1000000));
  const std::string out = cli.output_path("out");
  const smpl::BodyModel model = smpl::BodyModel::load(cli.input_path("body-model"));
  const std::string bench_dir = cli.input_path("bench");
  const eval::Benchmark bench = eval::load_benchmark(bench_dir, subjects, frames);
  if (bench.subjects.empty()) throw nn::IoError(bench_dir + ": no subjects");
  // --frames is a cap, so a benchmark whose sequences differ in length stays usable; a
  // subject shorter than asked for is evaluated whole, and said so.
  for (const eval::BenchSubject& s : bench.subjects)
    if (frames > 0 && int(s.truth.size()) < frames)
      std::fprintf(stderr, "phd_eval: warning: --frames %d, but %s/truth.json has only %zu frames: evaluating %zu\n", frames, s.dir.c_str(),
                   s.truth.size(), s.truth.size());
  const std::string weights = cli.input_path("weights");
  const phd::PointPrior prior = phd::PointPrior::load(weights);
  nn::StagedFolder staged(out);  // results.json and report.md appear together, or the old ones stay
  nn::ProgressBar bar("evaluating", long(methods.size() * bench.subjects.size()), "subject fits");
  eval::Report rep = eval::evaluate(bench, model, &prior, methods, opt, [&](int done, int) { bar.update(done); });
  bar.finish();
  rep.weights = weights;
  std::string command = "./phd_eval";
  for (int i = 1; i < argc; ++i) command += std::string(" ") + argv[i];
  const json::Value results = eval::to_json(rep);
  std::string where;
  if (json::find_nonfinite(results, &where))  // a fit went non-finite: no report that looks complete
    throw nn::IoError(staged.target() + "/results.json: not written: " + where + " is not finite");
  nn::write_file_atomic(staged.path() + "/results.json", results.dump(2) + "\n");
  const std::string md = eval::markdown(rep, command);
  nn::write_file_atomic(staged.path() + "/report.md", md);
  staged.commit();
  std::printf("%s\nwrote %s/results.json and %s/report.md\n", md.c_str(), out.c_str(), out.c_str());
  return 0;
}

}  // namespace

int eval_main(int argc, char** argv) {
  return run_main(
      "phd_eval", [&] { return run_eval(argc, argv); }, " (see --help)");
}

}  // namespace app
