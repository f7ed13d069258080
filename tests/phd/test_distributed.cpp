// Data-parallel training's arithmetic (phd/train/distributed.h): which micro-batches a rank
// computes, the in-order sum, and a micro-batched trainer (its resume, its options). The
// multi-process runs themselves are tests/mpi/run.sh (needs OpenMPI).
#include <catch2/catch.hpp>

#include <cstring>

#include "phd/train/distributed.h"
#include "phd/train/trainer.h"
#include "tests/phd/train_fixtures.h"

using namespace phd;

namespace {
struct FakeRank : GradientReducer {
  int r, n;
  FakeRank(int r_, int n_) : r(r_), n(n_) {}
  int rank() const override { return r; }
  int ranks() const override { return n; }
};
}  // namespace

TEST_CASE("ranks share the micro-batches in contiguous blocks, in index order, each once", "[distributed]") {
  for (int R = 1; R <= 5; ++R)
    for (int M = 1; M <= 9; ++M) {
      int next = 0;
      for (int r = 0; r < R; ++r) {
        const std::pair<int, int> s = FakeRank(r, R).share(M);
        CHECK(s.first == next);
        CHECK(s.second >= s.first);
        CHECK(s.second - s.first <= (M + R - 1) / R);
        next = s.second;
      }
      CHECK(next == M);
    }
  CHECK(FakeRank(1, 3).share(4) == std::make_pair(1, 2));
  CHECK(FakeRank(2, 3).share(4) == std::make_pair(2, 4));
}

TEST_CASE("fold_in_order adds the parts in their order, then scales", "[distributed]") {
  // 1e8 + 1 - 1e8 is 0 in float, 1e8 - 1e8 + 1 is 1: the order shows.
  const std::vector<float> a = {1e8f, 2.f}, b = {1.f, 3.f}, c = {-1e8f, 4.f};
  std::vector<float> out(2);
  fold_in_order({a.data(), b.data(), c.data()}, 0, 2, 0.5f, out.data());
  CHECK(out[0] == 0.f);
  CHECK(out[1] == 4.5f);
  fold_in_order({a.data(), c.data(), b.data()}, 0, 2, 0.5f, out.data());
  CHECK(out[0] == 0.5f);
  GradientReducer one;
  one.reduce(3, {a, b, c}, 2, 1.f, out.data());
  CHECK(out[0] == 0.f);
  CHECK(out[1] == 9.f);
  CHECK_THROWS(one.reduce(2, {a, b, c}, 2, 1.f, out.data()));
}

namespace {
const smpl::BodyModel& model() { return testutil::neutral_model(); }
using testutil::tiny_dataset;
TrainOptions tiny_options(int micro_batches) {
  TrainOptions o;
  o.model.width = 16;
  o.model.depth = 1;
  o.model.heads = 2;
  o.model.mlp_ratio = 2;
  o.model.freq_dim = 16;
  o.batch = 8;
  o.lr = 1e-2;
  o.warmup = 5;
  o.stage1_steps = 2;
  o.norm_samples = 64;
  o.micro_batches = micro_batches;
  return o;
}
}  // namespace

TEST_CASE("a micro-batched trainer resumes bit for bit and refuses a checkpoint of another split", "[distributed][trainer]") {
  const PoseDataset d = tiny_dataset();
  CHECK_THROWS_WITH(Trainer(tiny_options(9), d, model()), Catch::Contains("micro-batches must be between 1 and the batch size"));
  Trainer a(tiny_options(4), d, model());
  std::vector<double> la;
  for (int s = 0; s < 6; ++s) {
    la.push_back(a.step());
    if (s == 2) a.save_checkpoint("build/test_distributed.ckpt");
  }
  Trainer b(tiny_options(4), d, model());
  b.load_checkpoint("build/test_distributed.ckpt");
  for (int s = 3; s < 6; ++s) {
    const double l = b.step();
    CHECK(std::memcmp(&l, &la[size_t(s)], sizeof l) == 0);
  }
  Trainer c(tiny_options(1), d, model());
  CHECK_THROWS_WITH(c.load_checkpoint("build/test_distributed.ckpt"), Catch::Contains("other training options"));
  CHECK(c.step() != la[0]);  // other micro-batches, other samples
}
