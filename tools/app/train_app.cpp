// tools/app/train_app.cpp — phd_train: the options, then the training loop with its
// progress line, checkpoints and validation rounds. Built with `make MPI=1` and run under
// mpirun, the ranks share each step's micro-batches (phd/train/distributed.h): rank 0
// prints, validates and writes; every rank reads the checkpoint on --resume.
#include "tools/app/train_app.h"

#include <algorithm>
#include <chrono>
#include <climits>
#include <cmath>
#include <cstdio>
#include <sstream>
#include <string>
#include <vector>

#include "eval/validation.h"
#include "nn/io/io.h"
#include "nn/progress.h"
#include "phd/train/distributed.h"
#include "phd/train/trainer.h"
#include "smpl/render/render.h"
#include "tools/app/cli.h"

namespace app {

namespace {

constexpr long kMaxSteps = 1000000000;
constexpr long kMaxShapeDims = 300;  // SMPL's full shape space; the body model's own count is checked once it is loaded

// The validation curve of a run's history (lines "step val_mpjpe val_pa heldout_mpjpe
// heldout_pa", -1 where absent) as a PNG drawn by the project's renderer: one prior
// sample's MPJPE on the validation frames (blue) and on the held-out motion kinds (orange).
void draw_curve(const std::string& history, const std::string& path) {
  struct Point {
    double step, val, heldout;
  };
  std::vector<Point> pts;
  std::istringstream in(history);
  for (std::string line; std::getline(in, line);) {
    Point p{0, -1, -1};
    double pa = 0, hpa = 0;
    if (std::sscanf(line.c_str(), "%lf %lf %lf %lf %lf", &p.step, &p.val, &pa, &p.heldout, &hpa) >= 2) pts.push_back(p);
  }
  if (pts.empty()) return;
  const int W = 720, H = 420, L = 70, R = 20, T = 40, B = 50;
  render::Image img(W, H, render::Color{255, 255, 255});
  double xmax = 1, ymax = 0;
  for (const Point& p : pts) {
    xmax = std::max(xmax, p.step);
    ymax = std::max({ymax, p.val, p.heldout});
  }
  ymax = 20 * std::ceil(ymax / 20 + 0.25);
  const auto X = [&](double s) { return L + (W - L - R) * s / xmax; };
  const auto Y = [&](double mm) { return H - B - (H - T - B) * mm / ymax; };
  const render::Color grid{225, 225, 225}, ink{40, 40, 40}, blue{40, 90, 200}, orange{230, 120, 20};
  for (double mm = 0; mm <= ymax + 1e-9; mm += 20) {
    draw_line(img, {double(L), Y(mm)}, {double(W - R), Y(mm)}, 1, grid);
    render::draw_text(img, 8, int(Y(mm)) - 4, std::to_string(int(mm)) + " mm", ink);
  }
  for (int k = 0; k <= 4; ++k) {
    const double s = xmax * k / 4;
    draw_line(img, {X(s), double(T)}, {X(s), double(H - B)}, 1, grid);
    render::draw_text(img, int(X(s)) - 12, H - B + 8, std::to_string(long(std::lround(s))), ink);
  }
  render::draw_text(img, W / 2 - 20, H - 22, "step", ink);
  render::draw_text(img, L, 10, "one prior sample, MPJPE: validation (blue), held-out motion kinds (orange)", ink, 1);
  for (int series = 0; series < 2; ++series) {
    const render::Color c = series == 0 ? blue : orange;
    for (size_t i = 0; i < pts.size(); ++i) {
      const double y = series == 0 ? pts[i].val : pts[i].heldout;
      if (y < 0) continue;
      render::fill_circle(img, {X(pts[i].step), Y(y)}, 3, c);
      const double yp = i > 0 ? (series == 0 ? pts[i - 1].val : pts[i - 1].heldout) : -1;
      if (yp >= 0) draw_line(img, {X(pts[i - 1].step), Y(yp)}, {X(pts[i].step), Y(y)}, 2, c);
    }
  }
  img.save_png(path);
}

// The per-part timing of the steps so far (and the validation rounds'), per step and as a
// share; then the op kinds that take the most of the tapes' backward and forward.
void print_profile(const phd::StepProfile& p, const nn::TapeProfile& ops, int batch, double validation) {
  const double steps = double(std::max(1L, p.steps));
  const double sum = p.synthesis + p.noise + p.forward + p.backward + p.gradient_sum + p.optimizer;
  const double all = sum + validation;
  std::fprintf(stderr, "profile over %ld steps (%.1f samples/s in the steps, %.1f with validation), ms per step:\n", p.steps,
               sum > 0 ? double(p.steps) * batch / sum : 0.0, all > 0 ? double(p.steps) * batch / all : 0.0);
  const std::pair<const char*, double> parts[] = {{"synthesis", p.synthesis}, {"noise", p.noise},           {"forward", p.forward},
                                                  {"backward", p.backward},   {"grad sum", p.gradient_sum}, {"optimiser", p.optimizer},
                                                  {"validation", validation}};
  for (const auto& kv : parts)
    std::fprintf(stderr, "  %-10s %9.2f ms %5.1f %%\n", kv.first, 1e3 * kv.second / steps, all > 0 ? 100 * kv.second / all : 0.0);
  std::ostringstream os;
  ops.print(os, 10, steps);
  std::fprintf(stderr, "per op kind, per step (with micro-batches: the parts' threads added up):\n%s", os.str().c_str());
}

// phd_train's options.
Cli train_cli() {
  Cli cli("phd_train", "Train the shape-conditioned point prior (PointDiT) with rectified flow on synthetic samples of real motion.");
  cli.option("poses", "weights/data/cmu_poses.npz", "pose dataset (phd_data poses)")
      .option("body-model", "weights/body/phd_neutral.npz", "body model (.npz)")
      .option("out", "out/train/pointdit.safetensors", "the trained weights (written at the end and at every checkpoint)")
      .option("checkpoint", "out/train/pointdit.ckpt", "checkpoint file (weights, optimizer state, step)")
      .option("steps", "20000", "optimisation steps in all")
      .option("batch", "32", "samples per step")
      .option("lr", "5e-4", "AdamW learning rate")
      .option("weight-decay", "0.01", "AdamW decoupled weight decay")
      .option("warmup", "500", "linear learning-rate warm-up steps")
      .option("decay-steps", "0",
              "the last this many steps take the learning rate to 0 along a half cosine (0: constant after the warm-up)")
      .option("stage1-steps", "2000", "curriculum: steps trained with beta = 0 before the true beta")
      .option("width", "64", "transformer width D (the shipped weights' configuration: width 64, depth 6, heads 2)")
      .option("depth", "6", "transformer blocks")
      .option("heads", "2", "attention heads")
      .option("mlp-ratio", "4", "MLP hidden width / D")
      .option("shape-dims", "10", "shape components the network sees")
      .option("val-every", "500", "validate every this many steps")
      .option("val-frames", "64", "validation frames (fixed)")
      .option("checkpoint-every", "250", "write a checkpoint every this many steps")
      .option("seed", "1", "random seed")
      .option("sigma-shift", "3", "training noise levels shifted like the sampler's schedule (3: the sampler's; 1: plain logit-normal)")
      .option("init", "",
              "start from these weights (network and normaliser; phd_train's output) instead of a fresh network; "
              "weights of fewer blocks (--depth) grow: the new blocks start as the identity")
      .option("micro-batches", "2",
              "the batch cut into this many parts of consecutive samples, trained in parallel on copies of the network, "
              "gradients summed in part order (1: one tape); under mpirun rank r of R takes parts [r M / R, (r + 1) M / R)")
      .option("roll-sigma", "3", "the synthetic cameras' roll about their axis, standard deviation in degrees")
      .option("heldout-frames", "64", "frames of the held-out motion kinds (split 2) validated beside the validation frames (0: none)");
  cli.flag("self-occlusion",
           "the synthetic detections hide the points the body hides (missing, or a poor guess at a low confidence; "
           "phd/data/synth.h DetectorNoise)");
  cli.flag("resume", "continue from --checkpoint (same options: the run continues bit for bit)");
  cli.flag("profile",
           "print the per-part timing of the steps (synthesis, noise, forward, backward, optimiser, validation) and the op kinds "
           "that take the most of the forward and the backward");
  cli.flag("evaluate", "only validate the network the run starts from (--init, or --checkpoint with --resume) and exit");
  return cli;
}

int run_train(int argc, char** argv, phd::ProcessGroup& group) {
  Cli cli = train_cli();
  if (cli.parse_or_help(argc, argv)) return 0;
  phd::TrainOptions o;
  o.model.width = int(cli.integer("width", 1, 4096));
  o.model.depth = int(cli.integer("depth", 1, 64));
  o.model.heads = int(cli.integer("heads", 1, 256));
  o.model.mlp_ratio = int(cli.integer("mlp-ratio", 1, 64));
  o.model.shape_dims = int(cli.integer("shape-dims", 1, kMaxShapeDims));
  o.steps = cli.integer("steps", 1, kMaxSteps);
  o.batch = int(cli.integer("batch", 1, 65536));
  o.lr = cli.num("lr", 0, 1);
  o.weight_decay = cli.num("weight-decay", 0, 1);
  o.warmup = cli.integer("warmup", 0, kMaxSteps);
  o.stage1_steps = cli.integer("stage1-steps", 0, kMaxSteps);
  o.decay_steps = cli.integer("decay-steps", 0, o.steps);
  o.seed = uint64_t(cli.integer("seed", 0, LONG_MAX));
  o.sigma_shift = cli.num("sigma-shift", 0.01, 100);
  o.init = cli.str("init").empty() ? "" : cli.input_path("init");
  const int heldout_frames = int(cli.integer("heldout-frames", 0, 100000));
  o.micro_batches = int(cli.integer("micro-batches", 1, 65536));
  o.self_occlusion = cli.on("self-occlusion");
  o.roll_sigma_deg = cli.num("roll-sigma", 0, 90);
  if (o.micro_batches > o.batch)
    throw UsageError("--micro-batches " + std::to_string(o.micro_batches) + " is more than --batch " + std::to_string(o.batch));
  const long checkpoint_every = cli.integer("checkpoint-every", 1, kMaxSteps), val_every = cli.integer("val-every", 1, kMaxSteps);
  const int val_frames = int(cli.integer("val-frames", 1, 100000));
  const std::string out = cli.output_path("out"), ckpt = cli.output_path("checkpoint");
  if (normal_path(out) == normal_path(ckpt))  // the checkpoint, written after the weights, replaced them: exit 0, no weights
    throw UsageError("--out and --checkpoint name one file (" + out + "): the checkpoint would replace the weights; give each its own");
  if (o.model.width % o.model.heads != 0)
    throw UsageError("--width " + std::to_string(o.model.width) + " is not divisible by --heads " + std::to_string(o.model.heads));
  const smpl::BodyModel model = smpl::BodyModel::load(cli.input_path("body-model"));
  if (o.model.shape_dims > model.B)
    throw UsageError("--shape-dims " + std::to_string(o.model.shape_dims) + " is more than the " + std::to_string(model.B) +
                     " shape components of " + cli.input_path("body-model"));
  const phd::PoseDataset data = phd::PoseDataset::load(cli.input_path("poses"));
  phd::Trainer t(o, data, model);
  t.set_reducer(&group.reducer());
  if (cli.on("resume")) t.load_checkpoint(ckpt);
  if (cli.on("profile")) t.enable_op_profile();
  const bool lead = group.rank() == 0;  // prints, validates and writes
  if (lead) {
    std::fprintf(stderr, "phd_train: %lld parameters, step %ld of %ld, batch %d in %d micro-batches\n",
                 (long long)t.net().parameter_count(), t.steps_done(), o.steps, o.batch, o.micro_batches);
    if (group.ranks() > 1)
      std::fprintf(stderr, "phd_train: %d ranks%s\n", group.ranks(),
                   o.micro_batches % group.ranks() != 0 ? " (the micro-batches do not divide evenly: some ranks wait)" : "");
  }
  const int heldout = t.has_split(2) ? heldout_frames : 0;
  const std::string curve = nn::parent_dir(out) + "/curve.png";
  double val_seconds = 0;
  const auto validate = [&]() {
    const auto t0 = std::chrono::steady_clock::now();
    const eval::Validation v = eval::score_validation(t.validation_samples(val_frames));
    std::fprintf(stderr,
                 "\nstep %ld: one prior sample MPJPE %.1f mm, PA-MPJPE %.1f mm (true beta); %.1f / %.1f mm (beta zero); "
                 "mean pose %.1f / %.1f mm\n",
                 t.steps_done(), v.mpjpe_mm, v.pa_mpjpe_mm, v.mpjpe_no_beta_mm, v.pa_no_beta_mm, v.mean_pose_mpjpe_mm, v.mean_pose_pa_mm);
    std::pair<double, double> hv(-1, -1);
    if (heldout > 0) {
      const eval::Validation h = eval::score_validation(t.validation_samples(heldout, 5, 1.5, 2));
      hv = {h.mpjpe_mm, h.pa_mpjpe_mm};
      std::fprintf(stderr,
                   "step %ld: held-out motion kinds (%d frames): MPJPE %.1f mm, PA-MPJPE %.1f mm (true beta); %.1f / %.1f mm (beta zero)\n",
                   t.steps_done(), heldout, h.mpjpe_mm, h.pa_mpjpe_mm, h.mpjpe_no_beta_mm, h.pa_no_beta_mm);
    }
    val_seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    char line[128];
    std::snprintf(line, sizeof line, "%ld %.2f %.2f %.2f %.2f\n", t.steps_done(), v.mpjpe_mm, v.pa_mpjpe_mm, hv.first, hv.second);
    t.history() += line;
    draw_curve(t.history(), curve);
    return v;
  };
  if (lead) {
    nn::make_parent_dirs(ckpt);
    nn::make_parent_dirs(out);
  }
  if (cli.on("evaluate")) {
    if (lead) validate();
    return 0;
  }
  if (lead && !o.init.empty() && t.steps_done() == 0 && t.history().empty()) validate();  // the curve starts at the given weights
  nn::ProgressBar bar("training", o.steps - t.steps_done(), "steps");
  const long start = t.steps_done();
  double avg = 0, seconds = 0;  // seconds: in the steps alone (the throughput make bench quotes)
  while (t.steps_done() < o.steps) {
    const auto t0 = std::chrono::steady_clock::now();
    const double loss = t.step();
    seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    if (!lead) continue;
    avg = t.steps_done() == start + 1 ? loss : 0.98 * avg + 0.02 * loss;
    char note[96];
    std::snprintf(note, sizeof note, "loss %.4f  %.1f samples/s", avg, (t.steps_done() - start) * o.batch / bar.elapsed());
    bar.update(t.steps_done() - start, note);
    // Validation first: a checkpoint of the same step then carries that round in its history.
    if (t.steps_done() % val_every == 0 || t.steps_done() == o.steps) {
      const eval::Validation v = validate();
      t.save_weights(out, {{"steps", std::to_string(t.steps_done())}, {"val_mpjpe_mm", std::to_string(v.mpjpe_mm)}});
      if (cli.on("profile")) print_profile(t.profile(), t.op_profile(), o.batch, val_seconds);
    }
    if (t.steps_done() % checkpoint_every == 0 || t.steps_done() == o.steps) t.save_checkpoint(ckpt);
  }
  if (!lead) return 0;
  bar.finish();
  const long done = t.steps_done() - start;
  std::fprintf(stderr, "phd_train: %ld steps in %.2f s: %.2f samples/s on %d rank%s; the gradient sum %.1f ms/step, %.2f MB/step sent\n",
               done, seconds, double(done) * o.batch / seconds, group.ranks(), group.ranks() > 1 ? "s" : "",
               1e3 * group.reducer().reduce_seconds() / double(std::max(1L, done)),
               1e-6 * group.reducer().reduce_bytes_sent() / double(std::max(1L, done)));
  if (cli.on("profile")) print_profile(t.profile(), t.op_profile(), o.batch, val_seconds);
  return 0;
}

}  // namespace

int train_main(int argc, char** argv) {
  phd::ProcessGroup group(&argc, &argv);
  const int status = run_main("phd_train", [&] { return run_train(argc, argv, group); });
  group.abort_if_failed(status);
  return status;
}

}  // namespace app
