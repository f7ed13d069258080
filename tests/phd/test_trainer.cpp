// Training smoke tests: a tiny PointDiT's loss falls within 60 steps, and a run resumed
// from a checkpoint repeats the uninterrupted run's losses bit for bit.
#include <catch2/catch.hpp>

#include <cmath>
#include <cstring>
#include <functional>

#include "eval/validation.h"
#include "nn/io/io.h"
#include "nn/io/npz.h"
#include "nn/io/safetensors.h"
#include "nn/parallel.h"
#include "phd/model/prior.h"
#include "phd/train/trainer.h"
#include "tests/phd/train_fixtures.h"

using namespace phd;

namespace {
const smpl::BodyModel& model() { return testutil::neutral_model(); }
using testutil::tiny_dataset;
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
  CHECK_THROWS_WITH(c.load_checkpoint("build/test_trainer.ckpt"), Catch::Contains("other training options: lr "));
  CHECK_THROWS_WITH(c.load_checkpoint("build/test_trainer.ckpt"), Catch::Contains("(this run: 0.001)"));
}

TEST_CASE("a damaged or edited checkpoint is refused with the file and the problem", "[trainer][io]") {
  const PoseDataset d = tiny_dataset();
  Trainer a(tiny_options(), d, model());
  a.step();
  a.save_checkpoint("build/test_trainer_bad.ckpt");
  const nn::SafeTensors good = nn::SafeTensors::load("build/test_trainer_bad.ckpt");
  struct Row {
    const char* name;
    std::function<void(nn::SafeTensors&)> spoil;
    const char* expect;
  };
  // Rebuilds the file from good with one tensor's values replaced.
  const auto with_tensor = [&](const std::string& name, float value, size_t at) {
    return [=, &good](nn::SafeTensors& st) {
      nn::SafeTensors out;
      for (const auto& e : good.entries()) {
        std::vector<float> v = good.read_f32(e.name);
        if (e.name == name) v[at] = value;
        out.add_f32(e.name, e.shape, v.data());
      }
      out.metadata = good.metadata;
      st = out;
    };
  };
  // Rebuilds the file from good with one tensor cut to its first `keep` values.
  const auto cut_tensor = [&](const std::string& name, int64_t keep) {
    return [=, &good](nn::SafeTensors& st) {
      nn::SafeTensors out;
      for (const auto& e : good.entries()) {
        const std::vector<float> v = good.read_f32(e.name);
        out.add_f32(e.name, e.name == name ? std::vector<int64_t>{keep} : e.shape, v.data());
      }
      out.metadata = good.metadata;
      st = out;
    };
  };
  const Row rows[] = {
      {"NaN Adam moment", with_tensor("adam/m", NAN, 3), "\"adam/m\" value 3 is not finite"},
      {"short normaliser", cut_tensor("norm/mean", 3), "tensor \"norm/mean\" has shape [3], expected [849]"},
      {"short normaliser std", cut_tensor("norm/std", 6), "tensor \"norm/std\" has shape [6], expected [849]"},
      {"short Adam moment", cut_tensor("adam/m", 3), "tensor \"adam/m\" has shape [3], expected ["},
      {"short second moment", cut_tensor("adam/v", 3), "tensor \"adam/v\" has shape [3], expected ["},
      {"negative second moment", with_tensor("adam/v", -1.f, 0), "\"adam/v\" value 0 is negative"},
      {"zero normaliser", with_tensor("norm/std", 0.f, 5), "\"norm/std\" value 5 is zero"},
      {"negative step", [](nn::SafeTensors& st) { st.metadata["step"] = "-1"; }, "\"step\": -1 is below"},
      {"fractional step", [](nn::SafeTensors& st) { st.metadata["step"] = "1.5"; }, "\"step\": expected a whole number"},
      {"step past the end", [](nn::SafeTensors& st) { st.metadata["step"] = "999999"; }, "above the largest allowed value"},
      {"non-numeric step", [](nn::SafeTensors& st) { st.metadata["step"] = "x"; }, "\"step\": expected a whole number, got \"x\""},
  };
  for (const Row& r : rows) {
    INFO(r.name);
    nn::SafeTensors st = good;
    r.spoil(st);
    st.save("build/test_trainer_bad2.ckpt");
    Trainer b(tiny_options(), d, model());
    CHECK_THROWS_WITH(b.load_checkpoint("build/test_trainer_bad2.ckpt"),
                      Catch::Contains("test_trainer_bad2.ckpt") && Catch::Contains(r.expect));
  }
  // A flipped bit in the data: the checksum catches it.
  std::string bytes = nn::read_file("build/test_trainer_bad.ckpt");
  bytes[bytes.size() - 10] ^= 0x10;
  nn::write_file_atomic("build/test_trainer_bad3.ckpt", bytes);
  Trainer b(tiny_options(), d, model());
  CHECK_THROWS_WITH(b.load_checkpoint("build/test_trainer_bad3.ckpt"), Catch::Contains("test_trainer_bad3.ckpt: checksum mismatch"));
}

TEST_CASE("micro-batches: the same run with 1 and 2 threads, and the same step as one tape up to rounding", "[trainer][determinism]") {
  const PoseDataset d = tiny_dataset();
  TrainOptions o = tiny_options();
  o.micro_batches = 3;  // parts of 2, 3 and 3 samples
  o.sigma_shift = 3;
  std::vector<std::vector<float>> weights;
  std::vector<double> first_loss;
  for (int threads : {1, 2}) {
    nn::ThreadLimit limit(threads);
    nn::set_threads(threads);
    Trainer t(o, d, model());
    first_loss.push_back(t.step());
    for (int s = 0; s < 3; ++s) t.step();
    const auto& ps = t.net().params();
    weights.emplace_back(ps.values(), ps.values() + ps.size());
  }
  CHECK(std::memcmp(&first_loss[0], &first_loss[1], sizeof(double)) == 0);
  CHECK(weights[0] == weights[1]);
  // One tape over the whole batch: the same loss up to float rounding, and after one step
  // the same weights to a few parts per million of their scale.
  TrainOptions one = o;
  one.micro_batches = 1;
  Trainer a(one, d, model()), b(o, d, model());
  const double la = a.step(), lb = b.step();
  CHECK(la == Approx(lb).epsilon(1e-5));
  double diff = 0, scale = 0;
  for (int64_t i = 0; i < a.net().params().size(); ++i) {
    diff = std::max(diff, double(std::fabs(a.net().params().values()[i] - b.net().params().values()[i])));
    scale = std::max(scale, double(std::fabs(a.net().params().values()[i])));
  }
  CHECK(diff < 1e-4 * scale);
  // The checkpoint records the part count: a run with another count refuses it.
  b.save_checkpoint("build/test_trainer_mb.ckpt");
  Trainer c(one, d, model());
  CHECK_THROWS_WITH(c.load_checkpoint("build/test_trainer_mb.ckpt"), Catch::Contains("other training options: micro_batches "));
  TrainOptions bad = o;
  bad.micro_batches = 9;
  CHECK_THROWS(Trainer(bad, d, model()));
}

TEST_CASE("the per-op-kind profile counts every part's ops and changes no result", "[trainer][determinism]") {
  const PoseDataset d = tiny_dataset();
  TrainOptions o = tiny_options();
  o.micro_batches = 2;
  Trainer plain(o, d, model()), timed(o, d, model());
  timed.enable_op_profile();
  CHECK(plain.op_profile().sorted(true).empty());
  for (int s = 0; s < 3; ++s) {
    const double a = plain.step(), b = timed.step();
    CHECK(std::memcmp(&a, &b, sizeof a) == 0);
  }
  const auto& pa = plain.net().params();
  const auto& pb = timed.net().params();
  CHECK(std::memcmp(pa.values(), pb.values(), sizeof(float) * size_t(pa.size())) == 0);
  // Per forward of the tiny network (depth 1): 6 linears of the conditioning and tokens, 5 in
  // the block (adaLN, qkv, proj, fc1, fc2), 2 in the read-out; 3 steps of 2 parts.
  long linear_fwd = -1, linear_bwd = -1, attention_bwd = -1;
  for (const nn::OpTime& t : timed.op_profile().sorted(true)) {
    if (std::string(t.op->name) == "linear") linear_fwd = t.forward_calls, linear_bwd = t.backward_calls;
    if (std::string(t.op->name) == "attention") attention_bwd = t.backward_calls;
  }
  CHECK(linear_fwd == 3 * 2 * 13);
  CHECK(linear_bwd == linear_fwd);
  CHECK(attention_bwd == 3 * 2);
  CHECK(timed.op_profile().backward_seconds() > 0);
}

TEST_CASE("a warm start takes the given weights and their normaliser", "[trainer][io]") {
  const PoseDataset d = tiny_dataset();
  Trainer a(tiny_options(), d, model());
  a.step();
  a.save_weights("build/test_trainer_init.safetensors", {});
  TrainOptions o = tiny_options();
  o.init = "build/test_trainer_init.safetensors";
  Trainer b(o, d, model());
  const auto& pa = a.net().params();
  const auto& pb = b.net().params();
  CHECK(std::vector<float>(pa.values(), pa.values() + pa.size()) == std::vector<float>(pb.values(), pb.values() + pb.size()));
  CHECK(a.normalizer().mean == b.normalizer().mean);
  CHECK(b.steps_done() == 0);
  TrainOptions wider = o;
  wider.model.width = 32;
  CHECK_THROWS_WITH(Trainer(wider, d, model()),
                    Catch::Contains("test_trainer_init.safetensors") && Catch::Contains("nor the same with fewer blocks"));
  TrainOptions deeper = o;  // more blocks: grown (PointDiT::grow_from), the normaliser taken
  deeper.model.depth = o.model.depth + 1;
  Trainer c(deeper, d, model());
  CHECK(c.net().parameter_count() > a.net().parameter_count());
  CHECK(a.normalizer().mean == c.normalizer().mean);
  c.save_weights("build/test_trainer_init_deeper.safetensors", {});  // and never the other way round
  TrainOptions shallower = o;
  shallower.init = "build/test_trainer_init_deeper.safetensors";
  CHECK_THROWS_AS(Trainer(shallower, d, model()), nn::IoError);
}

TEST_CASE("the learning-rate factor: linear warm-up, constant, half-cosine decay to 0 at the last step", "[trainer]") {
  TrainOptions o;
  o.steps = 100;
  o.warmup = 10;
  CHECK(lr_factor(o, 0) == Approx(0.1));
  CHECK(lr_factor(o, 9) == 1.0);
  CHECK(lr_factor(o, 99) == 1.0);  // no decay asked: constant to the end
  o.decay_steps = 40;
  CHECK(lr_factor(o, 59) == 1.0);  // the last step before the decay
  CHECK(lr_factor(o, 60) == Approx(0.5 * (1 + std::cos(M_PI / 40))));
  CHECK(lr_factor(o, 79) == Approx(0.5));  // half way down
  CHECK(lr_factor(o, 99) == Approx(0.0).margin(1e-12));
  for (long s = 60; s < 99; ++s) CHECK(lr_factor(o, s + 1) < lr_factor(o, s));
  o.decay_steps = 100;  // the decay over the whole run, the warm-up's factor taken too
  CHECK(lr_factor(o, 0) == Approx(0.1 * 0.5 * (1 + std::cos(M_PI / 100))));
}

TEST_CASE("a decaying run resumes bit for bit inside the decay, and its checkpoint keeps its length", "[trainer][determinism]") {
  const PoseDataset d = tiny_dataset();
  TrainOptions o = tiny_options();
  o.steps = 12;
  o.decay_steps = 6;
  const char* path = "build/test_trainer_decay.ckpt";
  Trainer a(o, d, model());
  std::vector<double> la;
  for (int s = 0; s < 12; ++s) {
    la.push_back(a.step());
    if (s == 7) a.save_checkpoint(path);  // two steps into the decay
  }
  Trainer b(o, d, model());
  b.load_checkpoint(path);
  CHECK(b.steps_done() == 8);
  for (int s = 8; s < 12; ++s) {
    const double l = b.step();
    CHECK(std::memcmp(&l, &la[size_t(s)], sizeof l) == 0);
  }
  TrainOptions longer = o;
  longer.steps = 20;  // the decay would start elsewhere: refused
  Trainer c(longer, d, model());
  CHECK_THROWS_WITH(c.load_checkpoint(path), Catch::Contains("other training options"));
}

TEST_CASE("a pose dataset with bad values is refused naming the file and the array", "[trainer][io]") {
  nn::make_dirs("build/test_trainer_poses");
  const std::string good = "build/test_trainer_poses/good.npz", bad = "build/test_trainer_poses/bad.npz";
  tiny_dataset().save(good);
  CHECK(PoseDataset::load(good).frames() == 40);
  struct Row {
    const char* key;
    npz::Array value;
    const char* expect;
  };
  std::vector<float> nan_poses(40 * 72, 0.f), inf_transl(40 * 3, 0.f);
  nan_poses[100] = NAN;
  inf_transl[7] = INFINITY;
  std::vector<int64_t> wrapped_clip(40, 0);
  wrapped_clip[3] = int64_t(1) << 32;  // an int would hold 0, a valid clip
  const Row rows[] = {
      {"poses", npz::Array::from_f32({40, 72}, nan_poses), "\"poses\" value 100 is not finite"},
      {"transl", npz::Array::from_f32({40, 3}, inf_transl), "\"transl\" value 7 is not finite"},
      {"clip", npz::Array::from_i64({40}, wrapped_clip), "\"clip\" holds 4294967296, outside [0, 2147483647]"},
      {"clip_split", npz::Array::from_i64({2}, {0, 3}), "\"clip_split\" holds 3, outside [0, 2]"},
      {"fps", npz::Array::from_f64({0}, {}), "\"fps\" must be one frame rate in (0, 1000], it holds 0 numbers"},  // read [0]: a crash
      {"fps", npz::Array::from_f64({}, {0}), "\"fps\" must be one frame rate in (0, 1000], it holds 0"},
      {"fps", npz::Array::from_f64({}, {NAN}), "\"fps\" must be one frame rate in (0, 1000], it holds nan"},
  };
  for (const Row& r : rows) {
    INFO(r.key << ": " << r.expect);
    npz::NpzFile f = npz::NpzFile::load(good);
    f.set(r.key, r.value);
    f.save(bad);
    CHECK_THROWS_WITH(PoseDataset::load(bad), Catch::Contains(bad + ": " + r.expect));
  }
}

TEST_CASE("a checkpoint given where weights go is named as one", "[trainer][io]") {
  Trainer a(tiny_options(), tiny_dataset(), model());
  a.save_checkpoint("build/test_trainer_as_weights.ckpt");
  // was: "no tensor \"point_in.weight\"" (the checkpoint's names start net/)
  CHECK_THROWS_WITH(
      PointPrior::load("build/test_trainer_as_weights.ckpt"),
      Catch::Contains("build/test_trainer_as_weights.ckpt: a phd_train checkpoint, not weights") && Catch::Contains("--resume"));
  TrainOptions o = tiny_options();
  o.init = "build/test_trainer_as_weights.ckpt";
  CHECK_THROWS_WITH(Trainer(o, tiny_dataset(), model()), Catch::Contains("a phd_train checkpoint, not weights"));
}
