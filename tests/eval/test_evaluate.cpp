// eval/evaluate.h: the settings by name (phd_eval --fit-set / --seq-set), and the methods
// that share per-frame fits (phd and the phd-seq ones) giving the same rows together as alone.
#include <catch2/catch.hpp>

#include <stdexcept>
#include <string>

#include "eval/benchmark.h"
#include "eval/evaluate.h"
#include "phd/model/prior.h"
#include "smpl/body_model.h"

TEST_CASE("sequence-stage settings by name: set, range-checked, reported when changed", "[eval]") {
  phd::SequenceOptions so;
  CHECK(eval::sequence_option_changes(so).empty());
  eval::set_sequence_option(so, "lambda_smooth=250");
  eval::set_sequence_option(so, "window=16");
  CHECK(so.lambda_smooth == 250);
  CHECK(so.window == 16);
  CHECK(eval::sequence_option_changes(so) == "window=16, lambda_smooth=250");
  CHECK_THROWS_AS(eval::set_sequence_option(so, "window=2"), std::invalid_argument);       // below 4
  CHECK_THROWS_AS(eval::set_sequence_option(so, "window=8.5"), std::invalid_argument);     // not whole
  CHECK_THROWS_AS(eval::set_sequence_option(so, "eps_depth=0"), std::invalid_argument);    // must be > 0
  CHECK_THROWS_AS(eval::set_sequence_option(so, "lr_final=2"), std::invalid_argument);     // a fraction
  CHECK_THROWS_AS(eval::set_sequence_option(so, "lambda_smooth"), std::invalid_argument);  // no value
  CHECK_THROWS_AS(eval::set_sequence_option(so, "smoothness=1"), std::invalid_argument);   // unknown
  CHECK(so.window == 16);                                                                  // a refused assignment changes nothing
  phd::FitOptions fo;
  eval::set_fit_option(fo, "renoise_level=0.5");
  CHECK(fo.renoise_level == 0.5);
  CHECK_THROWS_AS(eval::set_fit_option(fo, "renoise_level=1"), std::invalid_argument);
  CHECK_THROWS_AS(eval::set_fit_option(fo, "hypotheses=0"), std::invalid_argument);
}

TEST_CASE("phd-seq after phd reuses phd's per-frame fits and scores as when run alone", "[eval][sequence]") {
  const smpl::BodyModel model = smpl::BodyModel::load("weights/body/phd_neutral.npz");
  const phd::PointPrior prior = phd::PointPrior::load("weights/pointdit.safetensors");
  const eval::Benchmark bench = eval::load_benchmark("bench/cmu-val", 1, 6);
  eval::EvalOptions opt;
  opt.iterations = 6;
  opt.refresh_every = 3;
  const eval::Report together = eval::evaluate(bench, model, &prior, eval::parse_methods("phd,phd-seq,phd-seq-no-smooth"), opt);
  const eval::Report alone = eval::evaluate(bench, model, &prior, eval::parse_methods("phd-seq-no-smooth"), opt);
  REQUIRE(together.methods.size() == 3);
  REQUIRE(alone.methods.size() == 1);
  const eval::MethodResult &a = together.methods[2], &b = alone.methods[0];
  CHECK(a.frames == b.frames);
  CHECK(a.mpjpe == b.mpjpe);
  CHECK(a.c_mpjpe == b.c_mpjpe);
  CHECK(a.accel == b.accel);
  CHECK(a.accel_cam == b.accel_cam);
  // The stage changed the per-frame fits (the rows differ), so the reuse is not a copy of phd's row.
  CHECK(together.methods[1].accel != together.methods[0].accel);
}

TEST_CASE("per-subject MPJPE and C-MPJPE average, frame-weighted, to the method's", "[eval]") {
  const smpl::BodyModel model = smpl::BodyModel::load("weights/body/phd_neutral.npz");
  const phd::PointPrior prior = phd::PointPrior::load("weights/pointdit.safetensors");
  const eval::Benchmark bench = eval::load_benchmark("bench/cmu-val", 3, 2);
  const eval::Report r = eval::evaluate(bench, model, &prior, eval::parse_methods("sample"), eval::EvalOptions{});
  REQUIRE(r.methods.size() == 1);
  const eval::MethodResult& m = r.methods[0];
  REQUIRE(m.frames == 6);
  REQUIRE(m.subject_mpjpe.size() == 3);
  REQUIRE(m.subject_c_mpjpe.size() == 3);
  double e = 0, c = 0;
  for (int s = 0; s < 3; ++s) {
    CHECK(m.subject_mpjpe[size_t(s)] > 0);
    e += m.subject_mpjpe[size_t(s)] / 3;  // 2 frames each
    c += m.subject_c_mpjpe[size_t(s)] / 3;
  }
  CHECK(e == Approx(m.mpjpe).epsilon(1e-9));
  CHECK(c == Approx(m.c_mpjpe).epsilon(1e-9));
  CHECK(m.subject_mpjpe[0] != m.subject_mpjpe[1]);  // not one value copied
}
