// Training smoke tests: a tiny PointDiT's loss falls within 60 steps, and a run resumed
// from a checkpoint repeats the uninterrupted run's losses bit for bit.
#include <catch2/catch.hpp>

#include <cstring>

#include "eval/validation.h"
#include "phd/train/trainer.h"

using namespace phd;

namespace {
const smpl::BodyModel& model() {
  static const smpl::BodyModel m = smpl::BodyModel::load("weights/body/phd_neutral.npz");
  return m;
}
PoseDataset tiny_dataset() {
  PoseDataset d;
  d.clip_names = {"01_01", "16_01"};
  d.clip_subject = {1, 16};
  d.clip_split = {0, 1};
  nn::Rng rng(4);
  for (int i = 0; i < 40; ++i) {
    d.clip.push_back(i < 30 ? 0 : 1);
    for (int k = 0; k < 72; ++k) d.poses.push_back(k < 3 ? 0.f : float(0.15 * rng.normal()));
    d.transl.insert(d.transl.end(), {0.f, 0.f, 0.f});
  }
  return d;
}
TrainOptions tiny_options() {
  TrainOptions o;
  o.model.width = 16;
  o.model.depth = 1;
  o.model.heads = 2;
  o.model.mlp_ratio = 2;
  o.model.freq_dim = 16;
  o.model.shape_dims = 10;
  o.batch = 8;
  o.lr = 1e-2;
  o.warmup = 5;
  o.stage1_steps = 10;
  o.norm_samples = 128;
  return o;
}
}  // namespace

TEST_CASE("a tiny PointDiT learns: its loss falls", "[trainer][slow]") {
  const int kSteps = 160;
  const PoseDataset d = tiny_dataset();
  Trainer t(tiny_options(), d, model());
  double first = 0, last = 0;
  for (int s = 0; s < kSteps; ++s) {
    const double l = t.step();
    if (s < 20) first += l / 20;
    if (s >= kSteps - 20) last += l / 20;
  }
  INFO("mean loss, first 20 steps " << first << ", last 20 " << last);
  CHECK(last < 0.7 * first);
  const eval::Validation v = eval::score_validation(t.validation_samples(4, 3, 1.5));
  CHECK(v.mpjpe_mm > 0);
  CHECK(v.mean_pose_mpjpe_mm > 0);
}

TEST_CASE("resuming from a checkpoint repeats the loss curve bit for bit", "[trainer][determinism]") {
  const PoseDataset d = tiny_dataset();
  Trainer a(tiny_options(), d, model());
  std::vector<double> la;
  for (int s = 0; s < 8; ++s) {
    la.push_back(a.step());
    if (s == 3) a.save_checkpoint("build/test_trainer.ckpt");
  }
  Trainer b(tiny_options(), d, model());
  b.load_checkpoint("build/test_trainer.ckpt");
  CHECK(b.steps_done() == 4);
  for (int s = 4; s < 8; ++s) {
    const double l = b.step();
    CHECK(std::memcmp(&l, &la[size_t(s)], sizeof l) == 0);
  }
  TrainOptions other = tiny_options();
  other.lr = 1e-3;
  Trainer c(other, d, model());
  CHECK_THROWS_WITH(c.load_checkpoint("build/test_trainer.ckpt"), Catch::Contains("other training options"));
}
