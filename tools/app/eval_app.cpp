// tools/app/eval_app.cpp — phd_eval: the options, the evaluation and its two files.
#include "tools/app/eval_app.h"

#include <algorithm>
#include <climits>
#include <cstdio>
#include <functional>
#include <string>
#include <vector>

#include "eval/evaluate.h"
#include "nn/io/io.h"
#include "nn/io/json.h"
#include "nn/io/staged.h"
#include "nn/progress.h"
#include "tools/app/cli.h"
#include "tools/app/real_app.h"

namespace app {

namespace {

// Each name=value of a comma-separated list into set; its std::invalid_argument becomes a
// UsageError naming the option.
void for_each_assignment(const std::string& list, const char* option, const std::function<void(const std::string&)>& set) {
  for (size_t at = 0; at < list.size();) {
    const size_t comma = std::min(list.find(',', at), list.size());
    try {
      if (comma > at) set(list.substr(at, comma - at));
    } catch (const std::invalid_argument& e) {
      throw UsageError(std::string(option) + ": " + e.what());
    }
    at = comma + 1;
  }
}

// The options of one mode are refused in the other, where they did nothing, silently
// (--real DIR --bench B scored DIR alone).
void refuse_other_mode(const Cli& cli, bool real) {
  const std::vector<const char*> benchmark_only = {"bench", "methods", "subjects", "frames", "fit-set", "seq-set"};
  const std::vector<const char*> real_only = {"height",        "weight",    "rest",          "calibration", "overlays",
                                              "assumed-focal", "per-frame", "previous-init", "keep-labels"};
  for (const char* o : real ? benchmark_only : real_only)
    if (cli.has(o))
      throw UsageError(std::string("--") + o +
                       (real ? " is an option of the benchmark evaluation, which --real replaces" : " is an option of --real"));
}

// --real: the folders, and phd_fit's options from ours.
int run_real(const Cli& cli) {
  refuse_other_mode(cli, true);
  RealEvalJob job;
  const std::string list = cli.str("real");
  for (size_t at = 0; at <= list.size();) {
    const size_t comma = std::min(list.find(',', at), list.size());
    if (comma > at) job.dirs.push_back(list.substr(at, comma - at));
    at = comma + 1;
  }
  if (job.dirs.empty()) throw UsageError("--real needs a folder");
  job.out = cli.output_path("out");  // not "": that wrote to /real
  if (cli.has("height") != cli.has("weight")) throw UsageError("give both --height and --weight, or neither");
  if (cli.has("height")) job.height = cli.height_m("height"), job.weight = cli.num("weight", 10, 400);
  job.rest = cli.str("rest");
  if (cli.has("calibration")) {
    if (cli.str("calibration") != "auto") throw UsageError("--calibration: only auto (the folder's calibration*.json is the other choice)");
    job.calibration = "auto";
  }
  job.assumed_focal = cli.on("assumed-focal");
  job.overlays = cli.on("overlays");
  for (const char* o : {"iterations", "batch", "refresh-every", "guidance", "sampler-steps", "seed", "hypotheses", "body-model", "weights"})
    if (cli.has(o)) job.fit_args.insert(job.fit_args.end(), {std::string("--") + o, cli.str(o)});
  for (const char* f : {"per-frame", "previous-init", "keep-labels"})
    if (cli.on(f)) job.fit_args.push_back(std::string("--") + f);
  return run_real_eval(job);
}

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
      .option("sampler-steps", std::to_string(phd::FitOptions{}.sampler_steps),
              "steps of the prior's sampler from noise; a re-noised round runs the share its level leaves")
      .option("seed", "1", "random seed of the fitting (prior samples, re-noising)")
      .option("hypotheses", std::to_string(phd::FitOptions{}.hypotheses),
              "prior samples per frame, each fitted, the fits averaged (1: one start; hypothesis_mean=0: the best by the "
              "fitting objective after the warm-up); the phd-seq methods' per-frame fits one unless given")
      .option("fit-set", "",
              "other fitting settings, name=value[,name=value...] (lambda_data, lambda_prior, lambda_p, lambda_phi, lambda_theta, "
              "lr_theta, lr_phi, lr_p, lr_final, angle_term, renoise_level, robust_sigma, hypothesis_warmup, min_chain, keypoint_schedule, "
              "resolve_pelvis, resolve_rounds)")
      .option(
          "seq-set", "",
          "the sequence stage's settings (methods phd-seq*), name=value[,name=value...] (window, overlap, iterations, lr_theta, "
          "lr_phi, lr_p, lr_final, lambda_data, robust_sigma, lambda_joints, lambda_theta, lambda_pelvis, lambda_smooth, "
          "smooth_limbs, lambda_smooth_rel, still_boost, still_speed, eps_smooth, lambda_depth, eps_depth, cut_fraction, reject_flagged)")
      .option("body-model", "weights/body/phd_neutral.npz", "body model (.npz)")
      .option("weights", "weights/pointdit.safetensors", "PointDiT weights")
      .option("out", "out/eval", "output folder: results.json and report.md")
      .option("real", "",
              "instead of --bench: real recordings DIR[,DIR...] (keypoints*/, camera.json or a Calib*.toml here or one folder up, "
              "truth_markers_camera.json; "
              "optional calibration*.json, subject.json, frames/): phd_fit on each, scored against the 3D pseudo-truth")
      .option("height", "", "with --real: the person's height in metres")
      .option("weight", "", "with --real: the person's weight in kg")
      .option("rest", "I", "with --real: the calibration frame's pose (T or I)")
      .option("calibration", "",
              "with --real: auto: phd_fit picks the rest-pose frame from the video (the folder's calibration*.json ignored)");
  cli.flag("overlays", "with --real: also draw phd_fit's overlays")
      .flag("assumed-focal", "with --real: phd_fit gets only camera.json's image size, so it assumes the focal length (fit_app.h)")
      .flag("per-frame", "with --real: phd_fit --per-frame (every frame on its own, no sequence stage)")
      .flag("previous-init", "with --real: phd_fit --previous-init")
      .flag("keep-labels", "with --real: phd_fit --keep-labels (the detector's left and right as they are)");
  if (cli.parse_or_help(argc, argv)) return 0;
  if (cli.has("real")) return run_real(cli);
  refuse_other_mode(cli, false);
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
  opt.fit.sampler_steps = int(cli.integer("sampler-steps", 1, 1000));
  for_each_assignment(cli.str("fit-set"), "--fit-set", [&](const std::string& a) { eval::set_fit_option(opt.fit, a); });
  for_each_assignment(cli.str("seq-set"), "--seq-set", [&](const std::string& a) { eval::set_sequence_option(opt.sequence, a); });
  try {
    opt.sequence.check();
  } catch (const std::invalid_argument& e) {
    throw UsageError(std::string("--seq-set: ") + e.what());
  }
  opt.fit.hypotheses = int(cli.integer("hypotheses", 1, 64));
  if (cli.has("hypotheses")) opt.sequence.per_frame_hypotheses = opt.fit.hypotheses;  // the phd-seq methods' too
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
