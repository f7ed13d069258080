// make bench (train) — phd_train's step at the shipped weights' configuration (bench::shipped_config;
// batch 32) on the shipped pose dataset and body model: samples per second and
// the per-part split (synthesis, noise, forward, backward, gradient sum, optimiser), with
// the batch on one tape and in 2 micro-batches, at 2 threads and 1, and the op kinds that
// take the most of the forward and the backward (nn::TapeProfile). The validation round
// (64 + 64 frames, 5 guided steps) is timed once per configuration.
#include <sys/stat.h>

#include <chrono>
#include <cstdio>
#include <sstream>

#include "bench.h"
#include "eval/validation.h"
#include "nn/parallel.h"
#include "phd/train/trainer.h"

namespace {

bool have(const char* p) {
  struct stat st;
  return stat(p, &st) == 0;
}

void print_parts(const phd::StepProfile& a, const phd::StepProfile& b, double val_s) {
  const double n = double(b.steps - a.steps);
  const std::pair<const char*, double> parts[] = {{"synthesis", b.synthesis - a.synthesis},
                                                  {"noise", b.noise - a.noise},
                                                  {"forward", b.forward - a.forward},
                                                  {"backward", b.backward - a.backward},
                                                  {"grad sum", b.gradient_sum - a.gradient_sum},
                                                  {"optimiser", b.optimizer - a.optimizer}};
  for (const auto& kv : parts) std::printf("    %-10s %9.2f ms per step\n", kv.first, 1e3 * kv.second / n);
  std::printf("    %-10s %9.1f ms per round (64 validation + 64 held-out frames)\n", "validation", 1e3 * val_s);
}

}  // namespace

// Seconds per training step (median over `steps` after two warm-up steps), with the profile
// of the timed steps. For the summary table too.
double bench::train_step_seconds(int micro_batches, int steps, double* validation_seconds, bool print) {
  if (!have("weights/data/cmu_poses.npz") || !have("weights/body/phd_neutral.npz")) return -1;
  static const smpl::BodyModel model = smpl::BodyModel::load("weights/body/phd_neutral.npz");
  static const phd::PoseDataset data = phd::PoseDataset::load("weights/data/cmu_poses.npz");
  phd::TrainOptions o;
  o.model = bench::shipped_config();
  o.batch = 32;
  o.lr = 5e-4;
  o.sigma_shift = 3;
  o.micro_batches = micro_batches;
  o.norm_samples = 256;
  phd::Trainer t(o, data, model);
  t.step();
  t.step();
  if (print) t.enable_op_profile();  // the timed steps alone
  const phd::StepProfile before = t.profile();
  const double s = bench::median_seconds([&] { t.step(); }, steps, 2.0);
  if (validation_seconds) {
    const auto t0 = std::chrono::steady_clock::now();
    eval::score_validation(t.validation_samples(64));
    if (t.has_split(2)) eval::score_validation(t.validation_samples(64, 5, 1.5, 2));
    *validation_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  }
  if (print) {
    print_parts(before, t.profile(), validation_seconds ? *validation_seconds : 0);
    std::ostringstream os;
    t.op_profile().print(os, 8, double(t.profile().steps - before.steps));
    std::printf("    per op kind (the parts' threads added up), per step:\n%s", os.str().c_str());
  }
  return s;
}

void bench::run_train() {
  const phd::PointDiTConfig c = bench::shipped_config();
  std::printf("\ntrain: phd_train's step, width %d depth %d heads %d (the shipped weights'), batch 32 (median over repeated steps)\n",
              c.width, c.depth, c.heads);
  if (!have("weights/data/cmu_poses.npz")) {
    std::printf("  skipped: no weights/data/cmu_poses.npz\n");
    return;
  }
  const int threads = nn::max_threads();
  for (int th : {2, 1}) {
    nn::set_threads(th);
    for (int mb : {2, 1}) {
      double val = 0;
      std::printf("  %d thread(s), %d micro-batch(es):\n", th, mb);
      const double s = bench::train_step_seconds(mb, 5, &val, true);
      std::printf("    step %.1f ms: %.1f samples/s (%.1f with a validation round every 500 steps)\n", 1e3 * s, 32 / s,
                  32 * 500 / (500 * s + val));
    }
  }
  nn::set_threads(threads);
}
