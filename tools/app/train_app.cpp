// tools/app/train_app.cpp — phd_train: the options, then the training loop with its
// progress line, checkpoints and validation rounds. Built with `make MPI=1` and run under
// mpirun, the ranks share each step's micro-batches (phd/train/distributed.h): rank 0
// prints, validates and writes; every rank reads the checkpoint on --resume.
#include "tools/app/train_app.h"

#include <algorithm>
#include <chrono>
#include <climits>
#include <cstdio>
#include <string>

#include "eval/validation.h"
#include "nn/io/io.h"
#include "nn/progress.h"
#include "phd/train/distributed.h"
#include "phd/train/trainer.h"
#include "tools/app/cli.h"

namespace app {

namespace {

constexpr long kMaxSteps = 1000000000;
constexpr long kMaxShapeDims = 300;  // SMPL's full shape space; the body model's own count is checked once it is loaded

int run_train(int argc, char** argv, phd::ProcessGroup& group) {
  Cli cli("phd_train", "Train the shape-conditioned point prior (PointDiT) with rectified flow on synthetic samples of real motion.");
  cli.option("poses", "weights/data/cmu_poses.npz", "pose dataset (phd_data poses)")
      .option("body-model", "weights/body/phd_neutral.npz", "body model (.npz)")
      .option("out", "weights/pointdit.safetensors", "the trained weights (written at the end and at every checkpoint)")
      .option("checkpoint", "build/pointdit.ckpt", "checkpoint file (weights, optimizer state, step)")
      .option("steps", "20000", "optimisation steps in all")
      .option("batch", "32", "samples per step")
      .option("micro-batches", "1",
              "the batch in this many equal micro-batches, each from its own sample stream, gradients summed in index order: "
              "the unit of data parallelism (under mpirun, rank r of R computes micro-batches [r M / R, (r + 1) M / R); "
              "any number of ranks gives the weights of one process)")
      .option("lr", "3e-4", "AdamW learning rate")
      .option("weight-decay", "0.01", "AdamW decoupled weight decay")
      .option("warmup", "500", "linear learning-rate warm-up steps")
      .option("stage1-steps", "2000", "curriculum: steps trained with beta = 0 before the true beta")
      .option("width", "128", "transformer width D")
      .option("depth", "4", "transformer blocks")
      .option("heads", "4", "attention heads")
      .option("mlp-ratio", "4", "MLP hidden width / D")
      .option("shape-dims", "10", "shape components the network sees")
      .option("val-every", "500", "validate every this many steps")
      .option("val-frames", "64", "validation frames (fixed)")
      .option("checkpoint-every", "250", "write a checkpoint every this many steps")
      .option("seed", "1", "random seed");
  cli.flag("resume", "continue from --checkpoint (same options: the run continues bit for bit)");
  if (cli.parse_or_help(argc, argv)) return 0;
  phd::TrainOptions o;
  o.model.width = int(cli.integer("width", 1, 4096));
  o.model.depth = int(cli.integer("depth", 1, 64));
  o.model.heads = int(cli.integer("heads", 1, 256));
  o.model.mlp_ratio = int(cli.integer("mlp-ratio", 1, 64));
  o.model.shape_dims = int(cli.integer("shape-dims", 1, kMaxShapeDims));
  o.steps = cli.integer("steps", 1, kMaxSteps);
  o.batch = int(cli.integer("batch", 1, 65536));
  o.micro_batches = int(cli.integer("micro-batches", 1, 65536));
  if (o.batch % o.micro_batches != 0)
    throw UsageError("--micro-batches " + std::to_string(o.micro_batches) + " does not divide --batch " + std::to_string(o.batch));
  o.lr = cli.num("lr", 0, 1);
  o.weight_decay = cli.num("weight-decay", 0, 1);
  o.warmup = cli.integer("warmup", 0, kMaxSteps);
  o.stage1_steps = cli.integer("stage1-steps", 0, kMaxSteps);
  o.seed = uint64_t(cli.integer("seed", 0, LONG_MAX));
  const long checkpoint_every = cli.integer("checkpoint-every", 1, kMaxSteps), val_every = cli.integer("val-every", 1, kMaxSteps);
  const int val_frames = int(cli.integer("val-frames", 1, 100000));
  const std::string out = cli.output_path("out"), ckpt = cli.output_path("checkpoint");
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
  const bool lead = group.rank() == 0;  // prints, validates and writes
  if (lead) {
    std::fprintf(stderr, "phd_train: %lld parameters, step %ld of %ld, batch %d in %d micro-batches\n",
                 (long long)t.net().parameter_count(), t.steps_done(), o.steps, o.batch, o.micro_batches);
    if (group.ranks() > 1)
      std::fprintf(stderr, "phd_train: %d ranks%s\n", group.ranks(),
                   o.micro_batches % group.ranks() != 0 ? " (the micro-batches do not divide evenly: some ranks wait)" : "");
  }
  if (lead && ckpt.find('/') != std::string::npos) nn::make_dirs(ckpt.substr(0, ckpt.rfind('/')));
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
    if (t.steps_done() % checkpoint_every == 0 || t.steps_done() == o.steps) t.save_checkpoint(ckpt);
    if (t.steps_done() % val_every == 0 || t.steps_done() == o.steps) {
      const eval::Validation v = eval::score_validation(t.validation_samples(val_frames));
      std::fprintf(stderr,
                   "\nstep %ld: one prior sample MPJPE %.1f mm, PA-MPJPE %.1f mm (true beta); %.1f / %.1f mm (beta zero); "
                   "mean pose %.1f / %.1f mm\n",
                   t.steps_done(), v.mpjpe_mm, v.pa_mpjpe_mm, v.mpjpe_no_beta_mm, v.pa_no_beta_mm, v.mean_pose_mpjpe_mm, v.mean_pose_pa_mm);
      t.save_weights(out, {{"steps", std::to_string(t.steps_done())}, {"val_mpjpe_mm", std::to_string(v.mpjpe_mm)}});
    }
  }
  if (!lead) return 0;
  bar.finish();
  const long done = t.steps_done() - start;
  std::fprintf(stderr, "phd_train: %ld steps in %.2f s: %.2f samples/s on %d rank%s; the gradient sum %.1f ms/step, %.2f MB/step sent\n",
               done, seconds, double(done) * o.batch / seconds, group.ranks(), group.ranks() > 1 ? "s" : "",
               1e3 * group.reducer().reduce_seconds() / double(std::max(1L, done)),
               1e-6 * group.reducer().reduce_bytes_sent() / double(std::max(1L, done)));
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
