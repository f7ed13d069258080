// phd_train, phd_data, phd_eval and phd_body on bad input (issue 19; phd_fit's table is
// tests/tools/test_fit_app.cpp): one row per case, each run through the program's main
// with stderr captured. Every row must end with the status it names (2 for usage, else
// 1), a message naming the option or file and the problem, and none of its outputs left
// behind. docs/robustness.md states the rules these check. Beside them, phd_train's
// output folders are made.
#include <catch2/catch.hpp>

#include <cmath>
#include <cstdio>
#include <string>
#include <utility>
#include <vector>

#include <unistd.h>

#include "eval/benchmark.h"
#include "nn/io/io.h"
#include "nn/io/json.h"
#include "nn/io/npz.h"
#include "nn/io/staged.h"
#include "phd/model/pointdit.h"
#include "tools/app/body_app.h"
#include "tools/app/data_app.h"
#include "tools/app/eval_app.h"
#include "tools/app/train_app.h"

namespace {

const std::string kRoot = "build/test_bad_input";
const std::string kBench = "bench/cmu-val";

using Main = int (*)(int, char**);

struct Run {
  int code;
  std::string err;
};

// Runs a program's main on args (args[0] is the program name) with stdout and stderr
// going to files, and returns its status and what it wrote on stderr.
Run run(Main main, std::vector<std::string> args) {
  std::vector<char*> argv;
  for (std::string& a : args) argv.push_back(&a[0]);
  argv.push_back(nullptr);
  const std::string out_path = kRoot + "/stdout.txt", err_path = kRoot + "/stderr.txt";
  std::fflush(stdout);
  std::fflush(stderr);
  FILE* out = std::fopen(out_path.c_str(), "w");
  FILE* err = std::fopen(err_path.c_str(), "w");
  REQUIRE(out);
  REQUIRE(err);
  const int saved_out = dup(1), saved_err = dup(2);
  dup2(fileno(out), 1);
  dup2(fileno(err), 2);
  const int code = main(int(argv.size() - 1), argv.data());
  std::fflush(stdout);
  std::fflush(stderr);
  dup2(saved_out, 1);
  dup2(saved_err, 2);
  close(saved_out);
  close(saved_err);
  std::fclose(out);
  std::fclose(err);
  return {code, nn::read_file(err_path)};
}

struct Case {
  std::string name;
  Main main;
  std::vector<std::string> args;
  int code;
  std::vector<std::string> says;      // substrings of the message
  std::vector<std::string> no_files;  // outputs that must not exist afterwards
};

void check_cases(const std::vector<Case>& cases) {
  for (const Case& c : cases) {
    SECTION(c.name) {
      for (const std::string& f : c.no_files) nn::remove_tree(f);
      const Run r = run(c.main, c.args);
      INFO(c.name << ": status " << r.code << ", stderr: " << r.err);
      CHECK(r.code == c.code);
      CHECK(r.err.find(c.args[0]) != std::string::npos);  // "phd_x [command]: message"
      for (const std::string& s : c.says) CHECK(r.err.find(s) != std::string::npos);
      for (const std::string& f : c.no_files) CHECK_FALSE(nn::file_exists(f));
    }
  }
}

// A copy of the body model with the first value of `key` replaced by NaN.
std::string model_with_nan(const std::string& key) {
  const npz::NpzFile m = npz::NpzFile::load("weights/body/phd_neutral.npz");
  npz::NpzFile out;
  for (const std::string& k : m.keys()) {
    if (k != key) {
      out.set(k, m.at(k));
      continue;
    }
    std::vector<float> v = m.at(k).to_f32();
    v[0] = std::nanf("");
    out.set(k, npz::Array::from_f32(m.at(k).shape, v));
  }
  const std::string path = kRoot + "/nan_" + key + ".npz";
  out.save(path);
  return path;
}

// A one-subject benchmark of the first `frames` frames of the shipped one, its
// benchmark.json saved with a UTF-8 byte-order mark, and truth.json edited by `edit`.
std::string small_bench(const std::string& name, int frames, void (*edit)(json::Value&) = nullptr) {
  const std::string dir = kRoot + "/" + name, src = kBench + "/subject_00", dst = dir + "/subject_00";
  nn::remove_tree(dir);
  nn::make_dirs(dst + "/frames");
  json::Value meta = json::Value::parse(nn::read_file(kBench + "/benchmark.json"));
  json::Value subjects = json::Value::array();
  subjects.push_back(meta.at("subjects")[0]);
  meta.set("subjects", subjects);
  nn::write_file_atomic(dir + "/benchmark.json", "\xEF\xBB\xBF" + meta.dump(2));
  for (const char* f : {"camera.json", "subject.json", "calibration.json"})
    nn::write_file_atomic(dst + "/" + f, nn::read_file(src + "/" + f));
  json::Value truth = json::Value::parse(nn::read_file(src + "/truth.json"));
  json::Value kept = json::Value::array();
  for (int f = 0; f < frames; ++f) {
    kept.push_back(truth.at("frames")[size_t(f)]);
    char fn[32];
    std::snprintf(fn, sizeof fn, "/frames/%06d.json", f);
    nn::write_file_atomic(dst + fn, nn::read_file(src + fn));
  }
  truth.set("frames", kept);
  if (edit) edit(truth);
  nn::write_file_atomic(dst + "/truth.json", truth.dump());
  return dir;
}

void long_beta(json::Value& truth) {
  json::Value beta = json::Value::array();
  for (int b = 0; b < 20; ++b) beta.push_back(0.1);
  truth.set("beta", beta);
}

void drop_beta(json::Value& truth) {
  json::Value t = json::Value::object();
  for (const json::Value::Member& m : truth.members())
    if (m.first != "beta") t.set(m.first, m.second);
  truth = t;
}

}  // namespace

TEST_CASE("phd_train refuses bad options before it trains", "[app]") {
  nn::make_dirs(kRoot);
  const std::string out = kRoot + "/train.safetensors", ckpt = kRoot + "/train.ckpt";
  auto args = [&](std::vector<std::string> extra) {
    std::vector<std::string> a = {"phd_train", "--out", out, "--checkpoint", ckpt, "--steps", "1"};
    a.insert(a.end(), extra.begin(), extra.end());
    return a;
  };
  const std::vector<std::string> none = {out, ckpt};
  std::vector<Case> cases;
  for (const char* opt : {"checkpoint-every", "val-every", "heads", "width", "mlp-ratio", "shape-dims", "depth", "batch", "val-frames"})
    cases.push_back({std::string("--") + opt + " 0",
                     app::train_main,
                     args({std::string("--") + opt, "0"}),
                     2,
                     {std::string("--") + opt, "below the smallest allowed value"},
                     none});
  cases.push_back({"--batch 4294967297", app::train_main, args({"--batch", "4294967297"}), 2, {"--batch", "4294967297", "above"}, none});
  cases.push_back({"--width 4294968256", app::train_main, args({"--width", "4294968256"}), 2, {"--width", "4294968256", "above"}, none});
  cases.push_back({"--steps 1e3", app::train_main, args({"--steps", "1e3"}), 2, {"--steps", "whole number"}, none});
  cases.push_back({"--lr nan", app::train_main, args({"--lr", "nan"}), 2, {"--lr", "expected a number"}, none});
  cases.push_back(
      {"width not divisible by heads", app::train_main, args({"--width", "100", "--heads", "3"}), 2, {"--width", "--heads"}, none});
  cases.push_back({"--out empty", app::train_main, {"phd_train", "--out", "", "--checkpoint", ckpt}, 2, {"--out", "nothing"}, {ckpt}});
  cases.push_back(
      {"--shape-dims above the model's", app::train_main, args({"--shape-dims", "17"}), 2, {"--shape-dims 17", "phd_neutral.npz"}, none});
  const std::string nan_model = model_with_nan("v_template");
  cases.push_back({"NaN in the body model", app::train_main, args({"--body-model", nan_model}), 1, {"nan_v_template.npz"}, none});
  cases.push_back({"--micro-batches above --batch",
                   app::train_main,
                   args({"--batch", "8", "--micro-batches", "9"}),
                   2,
                   {"--micro-batches 9", "--batch 8"},
                   none});
  cases.push_back({"--sigma-shift 0", app::train_main, args({"--sigma-shift", "0"}), 2, {"--sigma-shift", "below"}, none});
  cases.push_back({"--init missing", app::train_main, args({"--init", kRoot + "/none.safetensors"}), 1, {"none.safetensors"}, none});
  cases.push_back({"--out and --checkpoint one file",
                   app::train_main,
                   {"phd_train", "--out", out, "--checkpoint", "./" + out, "--steps", "1"},
                   2,
                   {"--out and --checkpoint name one file"},
                   none});
  check_cases(cases);
}

// phd_train's defaults train the shipped weights' network (so that its documented command
// reproduces them): its --help against the weights' metadata.
TEST_CASE("phd_train's default network is the shipped weights' configuration", "[app]") {
  nn::make_dirs(kRoot);
  REQUIRE(run(app::train_main, {"phd_train", "--help"}).code == 0);
  const std::string help = nn::read_file(kRoot + "/stdout.txt");
  auto default_of = [&](const std::string& option) {
    const size_t at = help.find("--" + option + " ");
    REQUIRE(at != std::string::npos);
    const size_t d = help.find("(default: ", at);
    REQUIRE(d != std::string::npos);
    return std::stoi(help.substr(d + 10));
  };
  const phd::PointDiTConfig c = phd::PointDiT::load("weights/pointdit.safetensors").config();
  CHECK(default_of("width") == c.width);
  CHECK(default_of("depth") == c.depth);
  CHECK(default_of("heads") == c.heads);
  CHECK(default_of("mlp-ratio") == c.mlp_ratio);
  CHECK(default_of("shape-dims") == c.shape_dims);
}

// Not bad input, but the same program and harness: the folders of --out and --checkpoint
// are made (phd_train's defaults write to out/train/, which a fresh clone does not have).
TEST_CASE("phd_train makes the folders of its outputs", "[app]") {
  const std::string dir = kRoot + "/new_train";
  nn::remove_tree(dir);
  const std::string out = dir + "/w/pointdit.safetensors", ckpt = dir + "/c/pointdit.ckpt";
  // a tiny run: 2 steps of a 16-wide, one-block network, validated and checkpointed once
  std::vector<std::string> argv = {"phd_train", "--out", out, "--checkpoint", ckpt};
  const std::vector<std::pair<const char*, const char*>> options = {
      {"--steps", "2"},      {"--width", "16"},         {"--depth", "1"},           {"--heads", "2"},
      {"--mlp-ratio", "1"},  {"--batch", "4"},          {"--micro-batches", "1"},   {"--val-every", "2"},
      {"--val-frames", "1"}, {"--heldout-frames", "0"}, {"--checkpoint-every", "2"}};
  for (const auto& [name, value] : options) argv.insert(argv.end(), {name, value});
  const Run r = run(app::train_main, argv);
  INFO(r.err);
  CHECK(r.code == 0);
  CHECK(nn::file_exists(out));
  CHECK(nn::file_exists(ckpt));
  CHECK(nn::file_exists(dir + "/w/curve.png"));
}

TEST_CASE("phd_data refuses bad options and bad clips, and leaves no folder behind", "[app]") {
  nn::make_dirs(kRoot + "/clips");
  nn::write_file_atomic(
      kRoot + "/clips/slow.bvh",
      "HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 0\n  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n"
      "  End Site\n  {\n    OFFSET 0 1 0\n  }\n}\nMOTION\nFrames: 1\nFrame Time: 1e300\n0 0 0 0 0 0\n");
  const std::string bench = kRoot + "/data_bench", poses = kRoot + "/data_poses.npz";
  const std::string tmp = bench + ".tmp-" + std::to_string(long(getpid()));
  const std::vector<std::string> none = {bench, tmp};
  const std::string nan_model = model_with_nan("shapedirs");
  std::vector<Case> cases = {
      {"poses --fps 0", app::data_main, {"phd_data", "poses", "--fps", "0", "--out", poses}, 2, {"--fps", "0", "below"}, {poses}},
      {"poses --out empty", app::data_main, {"phd_data", "poses", "--out", ""}, 2, {"--out", "nothing"}, {}},
      {"BVH frame time 1e300",
       app::data_main,
       {"phd_data", "poses", "--cmu", kRoot + "/clips", "--out", poses},
       1,
       {"slow.bvh", "frame time 1e+300 s is above 60 s"},
       {poses}},
      {"benchmark --out empty", app::data_main, {"phd_data", "benchmark", "--out", ""}, 2, {"--out", "nothing"}, {}},
      {"benchmark --frames 4294967296",
       app::data_main,
       {"phd_data", "benchmark", "--frames", "4294967296", "--out", bench},
       2,
       {"--frames", "above"},
       none},
      {"benchmark --subjects 0", app::data_main, {"phd_data", "benchmark", "--subjects", "0", "--out", bench}, 2, {"--subjects"}, none},
      {"benchmark --seed -1", app::data_main, {"phd_data", "benchmark", "--seed", "-1", "--out", bench}, 2, {"--seed"}, none},
      {"benchmark --split test",
       app::data_main,
       {"phd_data", "benchmark", "--split", "test", "--out", bench},
       2,
       {"--split", "\"test\""},
       none},
      {"benchmark with a NaN body model",
       app::data_main,
       {"phd_data", "benchmark", "--body-model", nan_model, "--out", bench},
       1,
       {"nan_shapedirs.npz"},
       none},
      {"benchmark with missing poses",
       app::data_main,
       {"phd_data", "benchmark", "--poses", kRoot + "/no_poses.npz", "--out", bench},
       1,
       {"no_poses.npz"},
       none},
      {"demo --frames 0", app::data_main, {"phd_data", "demo", "--frames", "0", "--out", bench}, 2, {"--frames"}, none},
      {"demo --out empty", app::data_main, {"phd_data", "demo", "--out", ""}, 2, {"--out", "nothing"}, {}},
      {"gmm --components 0", app::data_main, {"phd_data", "gmm", "--components", "0", "--out", poses}, 2, {"--components"}, {poses}},
      {"gmm --ridge 0", app::data_main, {"phd_data", "gmm", "--ridge", "0", "--out", poses}, 2, {"--ridge"}, {poses}},
      {"gmm --mirror 2", app::data_main, {"phd_data", "gmm", "--mirror", "2", "--out", poses}, 2, {"--mirror"}, {poses}},
  };
  check_cases(cases);
}

TEST_CASE("phd_data benchmark keeps the old folder when it fails", "[app]") {
  const std::string bench = kRoot + "/kept_bench";
  nn::remove_tree(bench);
  nn::make_dirs(bench);
  nn::write_file_atomic(bench + "/benchmark.json", "{}");
  const Run r = run(app::data_main, {"phd_data", "benchmark", "--poses", kRoot + "/no_poses.npz", "--out", bench});
  CHECK(r.code == 1);
  CHECK(nn::read_file(bench + "/benchmark.json") == "{}");
  CHECK_FALSE(nn::file_exists(bench + ".tmp-" + std::to_string(long(getpid()))));
}

TEST_CASE("phd_eval refuses bad options and bad benchmarks", "[app]") {
  const std::string out = kRoot + "/eval_out";
  const std::vector<std::string> none = {out + "/results.json", out + "/report.md"};
  const std::string no_beta = small_bench("no_beta", 2, drop_beta), beta20 = small_bench("beta20", 2, long_beta);
  auto args = [&](std::vector<std::string> extra) {
    std::vector<std::string> a = {"phd_eval", "--out", out, "--iterations", "1", "--methods", "data"};
    a.insert(a.end(), extra.begin(), extra.end());
    return a;
  };
  std::vector<Case> cases = {
      {"--frames -3", app::eval_main, args({"--frames", "-3"}), 2, {"--frames", "-3", "below"}, none},
      {"--iterations 4294967296", app::eval_main, args({"--iterations", "4294967296"}), 2, {"--iterations", "above"}, none},
      {"--batch 4294967297", app::eval_main, args({"--batch", "4294967297"}), 2, {"--batch", "above"}, none},
      {"--guidance 1e400", app::eval_main, args({"--guidance", "1e400"}), 2, {"--guidance", "out of range"}, none},
      {"--subjects x", app::eval_main, args({"--subjects", "x"}), 2, {"--subjects", "whole number"}, none},
      {"--out empty", app::eval_main, {"phd_eval", "--out", ""}, 2, {"--out", "nothing"}, {}},
      // With --real an empty --out was the root: the fits went to /real/NAME.
      {"--real --out empty",
       app::eval_main,
       {"phd_eval", "--real", "examples/pose2sim_cam01", "--iterations", "1", "--out", ""},
       2,
       {"--out", "nothing"},
       {"/real/pose2sim_cam01"}},
      {"truth.json without beta", app::eval_main, args({"--bench", no_beta}), 1, {"subject_00/truth.json", "missing key \"beta\""}, none},
      {"truth.json with more shape components than the body model",
       app::eval_main,
       args({"--bench", beta20}),
       1,
       {"subject_00/truth.json", "the true shape has 20 components, more than the 16 of the body model", "phd_neutral.npz"},
       none},
      {"unknown method", app::eval_main, args({"--methods", "bogus"}), 2, {"--methods", "bogus"}, none},
      {"--seq-set unknown", app::eval_main, args({"--seq-set", "lambda_bogus=1"}), 2, {"--seq-set", "lambda_bogus", "known: window"}, none},
      {"--seq-set negative", app::eval_main, args({"--seq-set", "lambda_smooth=-1"}), 2, {"--seq-set", "lambda_smooth=-1", ">= 0"}, none},
      {"--seq-set eps 0", app::eval_main, args({"--seq-set", "eps_smooth=0"}), 2, {"--seq-set", "eps_smooth=0", "> 0"}, none},
      {"--seq-set window - overlap < 3",
       app::eval_main,
       args({"--seq-set", "window=10,overlap=8"}),
       2,
       {"--seq-set", "window 10, overlap 8"},
       none},
      {"--fit-set renoise 1", app::eval_main, args({"--fit-set", "renoise_level=1"}), 2, {"--fit-set", "(0, 1)"}, none},
  };
  check_cases(cases);
}

// --real: a recording that fails leaves no fit of the others (the first one's stayed in
// OUT/real, without a report); two recordings of one name are refused (they shared
// OUT/real/NAME, the second replacing the first's fit), and so are the benchmark's options.
TEST_CASE("phd_eval --real leaves no fit behind when a recording fails, and refuses what it would ignore", "[app][real]") {
  const std::string out = kRoot + "/real_out", bad = kRoot + "/real_bad/nokp";
  nn::remove_tree(out);
  nn::make_dirs(bad);
  nn::write_file_atomic(bad + "/truth_markers_camera.json", nn::read_file("examples/pose2sim_cam01/truth_markers_camera.json"));
  const std::vector<std::string> none = {out + "/real", out + "/real_report.md"};
  // A failed run left OUT (and the parents it made) behind, empty.
  const std::string malformed = kRoot + "/real_bad/malformed", fresh = kRoot + "/real_fresh";
  nn::make_dirs(malformed);
  nn::write_file_atomic(malformed + "/truth_markers_camera.json", "{\"frames\": [");
  const std::vector<Case> cases = {
      {"a recording without keypoints after a good one",
       app::eval_main,
       {"phd_eval", "--real", "examples/pose2sim_cam01," + bad, "--iterations", "1", "--out", out},
       1,
       {"real_bad/nokp: no keypoints* folder"},
       {out}},
      {"a recording folder that does not exist, --out two folders deep",
       app::eval_main,
       {"phd_eval", "--real", kRoot + "/real_bad/no_such_recording", "--iterations", "1", "--out", fresh + "/a/b"},
       1,
       {"real_bad/no_such_recording/truth_markers_camera.json"},
       {fresh}},
      {"a malformed truth file",
       app::eval_main,
       {"phd_eval", "--real", malformed, "--iterations", "1", "--out", out},
       1,
       {"real_bad/malformed/truth_markers_camera.json"},
       {out}},
      // One mode's options in the other did nothing (--real DIR --bench B scored DIR alone).
      {"--real with --bench",
       app::eval_main,
       {"phd_eval", "--real", "examples/pose2sim_cam01", "--bench", kBench, "--out", out},
       2,
       {"--bench is an option of the benchmark evaluation, which --real replaces"},
       none},
      {"--overlays without --real",
       app::eval_main,
       {"phd_eval", "--overlays", "--out", out},
       2,
       {"--overlays is an option of --real"},
       none},
      {"two recordings of one name",
       app::eval_main,
       {"phd_eval", "--real", "examples/pose2sim_cam01,./examples/pose2sim_cam01/", "--out", out},
       2,
       {"are both named pose2sim_cam01"},
       none},
  };
  check_cases(cases);
  // An --out the user had, even empty, stays.
  nn::make_dirs(out);
  CHECK(run(app::eval_main, {"phd_eval", "--real", malformed, "--iterations", "1", "--out", out}).code == 1);
  CHECK(nn::is_dir(out));
  CHECK(nn::list_dir(out).empty());
}

TEST_CASE("a benchmark's seed is read whole, and one beyond 64 bits is refused", "[app]") {
  const std::string bench = small_bench("seed", 1), out = kRoot + "/seed_out";
  json::Value meta = json::Value::parse(nn::read_file(bench + "/benchmark.json"));
  meta.set("seed", 3000000000.0);  // phd_data benchmark --seed takes up to LONG_MAX; an int held -2147483648
  nn::write_file_atomic(bench + "/benchmark.json", meta.dump());
  CHECK(eval::load_benchmark(bench).seed == 3000000000ULL);
  meta.set("seed", 1e300);
  nn::write_file_atomic(bench + "/benchmark.json", meta.dump());
  const Run r = run(app::eval_main, {"phd_eval", "--bench", bench, "--out", out});
  CHECK(r.code == 1);
  CHECK(r.err.find(bench + "/benchmark.json: \"seed\" is 1e+300, not a whole number") != std::string::npos);
}

TEST_CASE("phd_eval says when --frames asks for more frames than a subject has", "[app]") {
  // The warning comes as soon as the benchmark is read; the missing weights then end the run.
  const std::string bench = small_bench("short", 3), out = kRoot + "/short_failed_out";
  nn::remove_tree(out);
  const Run r =
      run(app::eval_main, {"phd_eval", "--bench", bench, "--frames", "10", "--weights", kRoot + "/none.safetensors", "--out", out});
  CHECK(r.code == 1);
  CHECK(r.err.find("warning: --frames 10, but " + bench + "/subject_00/truth.json has only 3 frames: evaluating 3") != std::string::npos);
  CHECK(r.err.find("none.safetensors") != std::string::npos);
  CHECK_FALSE(nn::file_exists(out + "/results.json"));
}

TEST_CASE("phd_eval writes a complete folder, replacing its own earlier one", "[app][slow]") {
  const std::string bench = small_bench("short", 3), out = kRoot + "/short_out";
  nn::remove_tree(out);
  nn::make_dirs(out);
  nn::write_file_atomic(out + "/results.json", "from an earlier run");
  const Run r = run(app::eval_main, {"phd_eval", "--bench", bench, "--iterations", "1", "--methods", "sample", "--out", out});
  INFO(r.err);
  CHECK(r.code == 0);
  CHECK(nn::read_file(out + "/results.json") != "from an earlier run");
  CHECK(nn::file_exists(out + "/report.md"));
  CHECK(nn::file_exists(out + "/" + nn::StagedFolder::kMarker));
}

namespace {

// A phd_fit results.json of one frame with `edit` applied to its values (hand-edited, say;
// a NaN is written as null, as json::Value::dump writes it).
struct Values {
  std::vector<double> phi = {3, 0, 0}, theta = std::vector<double>(69, 0.1), pelvis = {0, 0.1, 3}, beta = {0.5, -0.2};
  double width = 960;
};
std::string edited_results(const std::string& name, void (*edit)(Values&)) {
  Values v;
  edit(v);
  json::Value f = json::Value::object();
  f.set("ok", true);
  f.set("phi", json::Value::array(v.phi.begin(), v.phi.end()));
  f.set("theta", json::Value::array(v.theta.begin(), v.theta.end()));
  f.set("pelvis", json::Value::array(v.pelvis.begin(), v.pelvis.end()));
  json::Value camera = json::Value::parse("{\"height\": 540, \"fx\": 800, \"fy\": 800, \"cx\": 480, \"cy\": 270}");
  camera.set("width", v.width);
  json::Value settings = json::Value::object();
  settings.set("body_model", "weights/body/phd_neutral.npz");
  settings.set("camera", camera);
  json::Value subject = json::Value::object();
  subject.set("beta", json::Value::array(v.beta.begin(), v.beta.end()));
  json::Value r = json::Value::object();
  r.set("settings", settings);
  r.set("subject", subject);
  r.set("frames", json::Value::array()).push_back(f);
  const std::string path = kRoot + "/" + name + ".json";
  nn::make_dirs(kRoot);
  nn::write_file_atomic(path, r.dump(1));
  return path;
}

}  // namespace

TEST_CASE("phd_body export refuses a results.json whose values are absurd, naming the field", "[app]") {
  const std::string bvh = kRoot + "/edited.bvh", glb = kRoot + "/edited.glb";
  auto args = [&](const std::string& results) {
    return std::vector<std::string>{"phd_body", "export", results, "--bvh", bvh, "--gltf", glb};
  };
  REQUIRE(run(app::body_main, args(edited_results("results_good", [](Values&) {}))).code == 0);  // the unedited file exports
  const std::string no_frame_ok = kRoot + "/results_none_ok.json";
  std::string text = nn::read_file(kRoot + "/results_good.json");
  REQUIRE(text.find("\"ok\": true") != std::string::npos);
  nn::write_file_atomic(no_frame_ok, text.replace(text.find("\"ok\": true"), 10, "\"ok\": false"));
  nn::remove_tree(bvh);
  nn::remove_tree(glb);
  const std::vector<Case> cases = {
      {"pelvis 1e308",
       app::body_main,
       args(edited_results("results_pelvis", [](Values& v) { v.pelvis[2] = 1e308; })),
       1,
       {"results_pelvis.json: frames[0].pelvis[2] = 1e+308 is outside [-10000, 10000] (metres)"},
       {bvh, glb}},
      {"theta null",
       app::body_main,
       args(edited_results("results_theta", [](Values& v) { v.theta[5] = NAN; })),
       1,
       {"results_theta.json: frames[0].theta[5] is not a finite number"},
       {bvh, glb}},
      {"phi 1e9",
       app::body_main,
       args(edited_results("results_phi", [](Values& v) { v.phi[1] = 1e9; })),
       1,
       {"results_phi.json: frames[0].phi[1] = 1e+09 is outside [-100, 100] (radians)"},
       {bvh, glb}},
      {"beta 1681",
       app::body_main,
       args(edited_results("results_beta", [](Values& v) { v.beta[1] = 1681; })),
       1,
       {"results_beta.json: subject.beta[1] = 1681 is outside [-10, 10]"},
       {bvh, glb}},
      {"camera width 1e300",
       app::body_main,
       args(edited_results("results_camera", [](Values& v) { v.width = 1e300; })),
       1,
       {"results_camera.json: settings.camera.width = 1e+300 is not a whole number"},
       {bvh, glb}},
      // Said of the results read (the exporters' messages named the file they would write).
      {"beta longer than the body model's",
       app::body_main,
       args(edited_results("results_beta17", [](Values& v) { v.beta.assign(17, 0.1); })),
       1,
       {"results_beta17.json: subject.beta has 17 components, more than the 16 of the body model"},
       {bvh, glb}},
      {"no frame ok", app::body_main, args(no_frame_ok), 1, {"results_none_ok.json: no frame has \"ok\": true"}, {bvh, glb}},
  };
  check_cases(cases);
}

TEST_CASE("phd_body export writes both of its files or neither", "[app]") {
  const std::string results = edited_results("results_both", [](Values&) {}), bvh = kRoot + "/both.bvh";
  const std::string folder = kRoot + "/a_folder";
  nn::make_dirs(folder);
  const std::vector<Case> cases = {
      {"--gltf in a missing folder",
       app::body_main,
       {"phd_body", "export", results, "--bvh", bvh, "--gltf", kRoot + "/no_such_folder/x.glb"},
       1,
       {"no_such_folder/x.glb: cannot write"},
       {bvh, bvh + ".tmp." + std::to_string(long(getpid()))}},
      {"--gltf a folder",
       app::body_main,
       {"phd_body", "export", results, "--bvh", bvh, "--gltf", folder},
       1,
       {"a_folder: is a folder"},
       {bvh, bvh + ".tmp." + std::to_string(long(getpid()))}},
      // A frame longer than 60 s: a BVH that readers (ours included) refuse.
      {"--fps 0.001",
       app::body_main,
       {"phd_body", "export", results, "--bvh", bvh, "--fps", "0.001"},
       2,
       {"--fps", "0.001", "below the smallest allowed value"},
       {bvh}},
  };
  check_cases(cases);
  CHECK(nn::is_dir(folder));
}

TEST_CASE("phd_body refuses bad options and bad body models", "[app]") {
  const std::string png = kRoot + "/body.png";
  const std::string nan_model = model_with_nan("J_regressor");
  std::vector<Case> cases = {
      {"render --size 0", app::body_main, {"phd_body", "render", "--size", "0", "--out", png}, 2, {"--size", "below"}, {png}},
      {"render --size 4294967296",
       app::body_main,
       {"phd_body", "render", "--size", "4294967296", "--out", png},
       2,
       {"--size", "above"},
       {png}},
      {"render --out empty", app::body_main, {"phd_body", "render", "--out", ""}, 2, {"--out", "nothing"}, {}},
      {"render --out a .jpg",
       app::body_main,
       {"phd_body", "render", "--out", kRoot + "/body.jpg"},
       2,
       {"body.jpg: the picture is written as PNG"},
       {kRoot + "/body.jpg"}},
      {"render a NaN model", app::body_main, {"phd_body", "render", nan_model, "--out", png}, 1, {"nan_J_regressor.npz"}, {png}},
      {"info on a missing file", app::body_main, {"phd_body", "info", kRoot + "/no_model.npz"}, 1, {"no_model.npz"}, {}},
      {"export --bvh over the results read",
       app::body_main,
       {"phd_body", "export", kRoot + "/fit/results.json", "--bvh", "./" + kRoot + "/fit/../fit/results.json"},
       2,
       {"--bvh", "that is the results.json read"},
       {}},
      {"export --bvh and --gltf one file",
       app::body_main,
       {"phd_body", "export", kRoot + "/fit/results.json", "--bvh", kRoot + "/anim", "--gltf", kRoot + "//anim"},
       2,
       {"--bvh and --gltf name one file"},
       {kRoot + "/anim"}},
      {"export --npz over the results read",
       app::body_main,
       {"phd_body", "export", kRoot + "/fit/results.json", "--npz", "./" + kRoot + "/fit/results.json"},
       2,
       {"--npz", "that is the results.json read"},
       {}},
      {"export --gltf and --npz one file",
       app::body_main,
       {"phd_body", "export", kRoot + "/fit/results.json", "--gltf", kRoot + "/anim2", "--npz", kRoot + "/./anim2"},
       2,
       {"--gltf and --npz name one file"},
       {kRoot + "/anim2"}},
      {"make --samples 0",
       app::body_main,
       {"phd_body", "make", "--samples", "0", "--out", kRoot + "/made"},
       2,
       {"--samples"},
       {kRoot + "/made"}},
      {"make --components 99999999999",
       app::body_main,
       {"phd_body", "make", "--components", "99999999999", "--out", kRoot + "/made"},
       2,
       {"--components"},
       {kRoot + "/made"}},
      // The names are checked before any model is built (the data folder is not even read):
      // a bad second name used to come after the first model was written.
      {"make --genders neutral,bogus",
       app::body_main,
       {"phd_body", "make", "--genders", "neutral,bogus", "--makehuman", kRoot + "/no_makehuman", "--out", kRoot + "/made"},
       2,
       {"--genders", "\"bogus\" is not neutral, female or male"},
       {kRoot + "/made"}},
      {"make --genders twice",
       app::body_main,
       {"phd_body", "make", "--genders", "male,male", "--makehuman", kRoot + "/no_makehuman", "--out", kRoot + "/made"},
       2,
       {"--genders", "\"male\" is named twice"},
       {kRoot + "/made"}},
      {"make --genders empty",
       app::body_main,
       {"phd_body", "make", "--genders", ",", "--out", kRoot + "/made"},
       2,
       {"--genders", "no model named"},
       {kRoot + "/made"}},
  };
  check_cases(cases);
}
