// phd_fit on bad input (a table of cases): each gets a one-line message naming the file
// and the problem and a non-zero exit, or for a bad frame a warning; no case crashes or
// leaves a results file behind. And one good run on two demo frames.
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <functional>
#include <string>
#include <tuple>
#include <vector>

#include <sys/stat.h>

#include "nn/io/io.h"
#include "nn/io/json.h"
#include "nn/io/npz.h"
#include "nn/io/staged.h"
#include "phd/data/keypoints_io.h"
#include "smpl/render/render.h"
#include "tests/test_util.h"
#include "tools/app/cli.h"
#include "tools/app/export_app.h"
#include "tools/app/fit_app.h"

namespace {

const std::string kRoot = "build/test_fit_app";
const std::string kDemo = "examples/demo/subject_00";

std::string demo_frame(int i) {
  char b[64];
  std::snprintf(b, sizeof b, "/frames/%06d.json", i);
  return kDemo + b;
}

// A folder of the first two demo frames with `second` replacing the second one's text.
std::string frames_dir(const std::string& name, const std::string& second = "") {
  const std::string d = kRoot + "/" + name + "_frames";
  nn::make_dirs(d);
  nn::write_file_atomic(d + "/000000.json", nn::read_file(demo_frame(0)));
  nn::write_file_atomic(d + "/000001.json", second.empty() ? nn::read_file(demo_frame(1)) : second);
  return d;
}

// A folder of demo frames 0..n-1, each rewritten as one person's "keypoints" list after
// spoil(frame, its 51 numbers).
std::string spoiled_demo_frames(const std::string& name, int n, const std::function<void(int, std::vector<double>&)>& spoil) {
  const std::string d = kRoot + "/" + name + "_frames";
  nn::make_dirs(d);
  for (int i = 0; i < n; ++i) {
    const json::Value v = json::Value::parse(nn::read_file(demo_frame(i)));
    std::vector<double> k;
    for (const json::Value& x : v[0].at("keypoints").elements()) k.push_back(x.as_number());
    spoil(i, k);
    json::Value person = json::Value::object(), file = json::Value::array();
    person.set("keypoints", json::Value::array(k.begin(), k.end()));
    file.push_back(person);
    char fname[32];
    std::snprintf(fname, sizeof fname, "/%06d.json", i);
    nn::write_file_atomic(d + fname, file.dump());
  }
  return d;
}

// The demo's calibration frame rewritten as one person's "keypoints" list after spoil(its
// 51 numbers); returns the file.
std::string spoiled_demo_calibration(const std::string& name, const std::function<void(std::vector<double>&)>& spoil) {
  const json::Value cal = json::Value::parse(nn::read_file(kDemo + "/calibration.json"));
  std::vector<double> k;
  for (const json::Value& x : cal[0].at("keypoints").elements()) k.push_back(x.as_number());
  spoil(k);
  json::Value person = json::Value::object(), file = json::Value::array();
  person.set("keypoints", json::Value::array(k.begin(), k.end()));
  file.push_back(person);
  const std::string path = kRoot + "/" + name + "_calibration.json";
  nn::make_dirs(kRoot);
  nn::write_file_atomic(path, file.dump());
  return path;
}

std::vector<std::string> base_args(const std::string& name, const std::string& keypoints) {
  return {"--keypoints",   keypoints,
          "--camera",      kDemo + "/camera.json",
          "--calibration", kDemo + "/calibration.json",
          "--subject",     kDemo + "/subject.json",
          "--out",         kRoot + "/" + name + "_out",
          "--iterations",  "2",
          "--no-images"};
}

void set_arg(std::vector<std::string>& a, const std::string& key, const std::string& value) {
  for (size_t i = 0; i + 1 < a.size(); ++i)
    if (a[i] == key) {
      a[i + 1] = value;
      return;
    }
  a.push_back(key);
  a.push_back(value);
}

// base_args with the overlays drawn on the video frames in `frames`.
std::vector<std::string> args_with_frames(const std::string& name, const std::string& keypoints, const std::string& frames) {
  std::vector<std::string> a = base_args(name, keypoints);
  a.erase(std::find(a.begin(), a.end(), "--no-images"));
  set_arg(a, "--frames", frames);
  return a;
}

// A run's warnings, one a line.
std::string joined(const std::vector<std::string>& lines) {
  std::string t;
  for (const std::string& l : lines) t += l + "\n";
  return t;
}

// The job parse_fit_job makes of `extra` followed by `rest`.
app::FitJob job_with(const std::vector<std::string>& rest, std::vector<std::string> extra) {
  extra.insert(extra.end(), rest.begin(), rest.end());
  app::FitJob job;
  REQUIRE(app::parse_fit_job(extra, job));
  return job;
}

struct Case {
  std::string name;
  std::vector<std::string> args;
  int code;
  std::vector<std::string> says;  // substrings of the message
};

}  // namespace

TEST_CASE("phd_fit reports every bad input clearly and writes nothing", "[app]") {
  nn::make_dirs(kRoot);
  const std::string good = frames_dir("good");
  std::vector<Case> cases;
  {
    Case c{"missing keypoints", base_args("missing", kRoot + "/no_such_dir"), 1, {"no_such_dir"}};
    cases.push_back(c);
  }
  // One file given as the keypoints (in a folder of frames, one such file is a frame with
  // nobody: tests/phd/test_keypoints_io.cpp).
  cases.push_back({"malformed JSON",
                   base_args("malformed", frames_dir("malformed", "{\"keypoints\": [1, 2,") + "/000001.json"),
                   1,
                   {"000001.json", "JSON"}});
  {
    std::string ten = "[{\"keypoints\": [";
    for (int i = 0; i < 30; ++i) ten += std::to_string(i + 1) + (i + 1 < 30 ? "," : "");
    ten += "]}]";
    cases.push_back({"wrong number of points", base_args("count", frames_dir("count", ten)), 1, {"000001.json", "30 numbers"}});
  }
  {
    std::string text = nn::read_file(demo_frame(1));
    const size_t p = text.find('[', text.find("keypoints"));
    // (NaN or null is a point not found, as exporters write it: absent, not an error.)
    text = text.substr(0, p + 1) + "Infinity" + text.substr(text.find(',', p));
    cases.push_back({"infinite coordinate", base_args("inf", frames_dir("inf", text)), 1, {"000001.json", "non-finite (infinity)"}});
  }
  {
    std::string text = nn::read_file(demo_frame(1));
    const size_t p = text.find('[', text.find("keypoints"));
    // Finite, and a float holds it, but no image reaches it (it used to throw the body's box
    // and a 75-number file's layout vote anywhere).
    text = text.substr(0, p + 1) + "1e30" + text.substr(text.find(',', p));
    cases.push_back(
        {"coordinate far beyond any image", base_args("far", frames_dir("far", text)), 1, {"000001.json", "point 0", "beyond 1e7"}});
  }
  {
    nn::write_file_atomic(kRoot + "/zero_focal.json", "{\"width\": 960, \"height\": 540, \"fx\": 0, \"fy\": 0, \"cx\": 480, \"cy\": 270}");
    std::vector<std::string> a = base_args("focal", good);
    set_arg(a, "--camera", kRoot + "/zero_focal.json");
    cases.push_back({"zero focal", a, 1, {"zero_focal.json", "focal"}});
  }
  {
    const std::string w = nn::read_file("weights/pointdit.safetensors");
    nn::write_file_atomic(kRoot + "/truncated.safetensors", w.substr(0, w.size() / 2));
    std::vector<std::string> a = base_args("truncated", good);
    set_arg(a, "--weights", kRoot + "/truncated.safetensors");
    cases.push_back({"truncated weights", a, 1, {"truncated.safetensors"}});
  }
  {
    std::vector<std::string> a = base_args("mismatch", good);
    set_arg(a, "--weights", testutil::data_path("golden_pointdit.safetensors"));
    cases.push_back({"mismatched weights", a, 1, {"golden_pointdit.safetensors", "points"}});
  }
  {
    const npz::NpzFile m = npz::NpzFile::load("weights/body/phd_neutral.npz");
    npz::NpzFile cut;
    for (const std::string& k : m.keys())
      if (k != "weights") cut.set(k, m.at(k));
    cut.save(kRoot + "/no_weights.npz");
    std::vector<std::string> a = base_args("model", good);
    set_arg(a, "--body-model", kRoot + "/no_weights.npz");
    cases.push_back({"body model missing a key", a, 1, {"no_weights.npz", "weights"}});
  }
  {
    nn::write_file_atomic(kRoot + "/a_file", "x");
    std::vector<std::string> a = base_args("unwritable", good);
    set_arg(a, "--out", kRoot + "/a_file/out");
    cases.push_back({"output folder not writable", a, 1, {"a_file"}});
  }
  {
    std::vector<std::string> a = base_args("height", good);
    set_arg(a, "--height", "-1.7");
    set_arg(a, "--weight", "70");
    cases.push_back({"negative height", a, 2, {"--height"}});
  }
  for (const auto& [file, text, says] : {std::make_tuple("weight_only.json", "{\"weight\": 70}", "it has no \"height\""),
                                         std::make_tuple("empty_subject.json", "{}", "it has neither")}) {
    nn::make_dirs(kRoot);
    nn::write_file_atomic(kRoot + "/" + file, text);
    std::vector<std::string> a = base_args("subject", good);
    set_arg(a, "--subject", kRoot + "/" + file);
    cases.push_back(
        {std::string("subject file: ") + text, a, 1, {file, "needs both \"height\" (metres) and \"weight\" (kilograms)", says}});
  }
  {
    std::vector<std::string> a = base_args("option", good);
    a.push_back("--bogus");
    cases.push_back({"unknown option", a, 2, {"bogus"}});
  }
  {
    std::vector<std::string> a = base_args("calib", good);
    set_arg(a, "--calibration", kRoot + "/missing_calibration.json");
    cases.push_back({"missing calibration", a, 1, {"missing_calibration.json"}});
  }
  // Cameras out of range: named, before any work (issue 19: these ran, or failed after results.json).
  for (const char* cam :
       {"{\"width\": 960, \"height\": 540, \"fx\": 1e300}", "{\"width\": 960, \"height\": 540, \"fx\": 1e-300}",
        "{\"width\": 960, \"height\": 540, \"fx\": 800, \"cx\": 1e300}", "{\"width\": 65536, \"height\": 65536, \"fx\": 800}"}) {
    const std::string name = kRoot + "/bad_camera_" + std::to_string(cases.size()) + ".json";
    nn::write_file_atomic(name, cam);
    std::vector<std::string> a = base_args("camrange", good);
    set_arg(a, "--camera", name);
    cases.push_back({std::string("camera ") + cam, a, 1, {name}});
  }
  {
    std::string pose = "1e300";
    for (int k = 1; k < 72; ++k) pose += ", 0";
    nn::write_file_atomic(kRoot + "/huge_init.json", "[{\"pose\": [" + pose + "]}, {\"pose\": [" + pose + "]}]");
    std::vector<std::string> a = base_args("init", good);
    set_arg(a, "--init", kRoot + "/huge_init.json");
    cases.push_back({"--init of 1e300", a, 1, {"huge_init.json", "[-100, 100]"}});
  }
  {
    // A JSON file that is no init file (a camera file given by mistake): the file named, and what an init file holds.
    std::vector<std::string> a = base_args("init_camera", good);
    set_arg(a, "--init", kDemo + "/camera.json");
    cases.push_back({"--init of a camera file", a, 1, {"camera.json: not an init file", "JSON list of per-frame poses"}});
    nn::write_file_atomic(kRoot + "/keyless_init.json", "{\"frames\": [{\"phi\": [0, 0, 0]}, {}]}");
    set_arg(a, "--init", kRoot + "/keyless_init.json");
    cases.push_back({"--init frame without theta", a, 1, {"keyless_init.json: frame 0", "\"theta\""}});
  }
  {
    std::vector<std::string> a = base_args("truth", good);  // 2 keypoint frames, the demo's truth has 48
    set_arg(a, "--truth", kDemo + "/truth.json");
    cases.push_back({"--truth of another length", a, 1, {"truth.json", "48 truth frames for 2"}});
    // A joint of 1e300 failed the run at its end, naming results.json ("mpjpe_mm is not finite").
    json::Value truth = json::Value::parse(nn::read_file(kDemo + "/truth.json"));
    json::Value frame = truth.at("frames")[1];
    std::vector<double> j;
    for (const json::Value& x : frame.at("joints24").elements()) j.push_back(x.as_number());
    j[0] = 1e300;
    frame.set("joints24", json::Value::array(j.begin(), j.end()));
    json::Value frames = json::Value::array();
    frames.push_back(truth.at("frames")[0]);
    frames.push_back(frame);
    truth.set("frames", frames);
    nn::write_file_atomic(kRoot + "/huge_truth.json", truth.dump());
    set_arg(a, "--truth", kRoot + "/huge_truth.json");
    cases.push_back({"--truth with a joint of 1e300", a, 1, {"huge_truth.json: frames[1].joints24[0] = 1e+300 is outside"}});
  }
  // Every number option has a range: each row is a usage error naming the option.
  const std::vector<std::pair<std::string, std::string>> out_of_range = {
      {"--iterations", "4294967296"}, {"--iterations", "-1"}, {"--batch", "0"},    {"--batch", "100000"}, {"--refresh-every", "0"},
      {"--guidance", "21"},           {"--guidance", "nan"},  {"--seed", "-3"},    {"--threads", "5000"}, {"--shape-dims", "0"},
      {"--person-index", "-2"},       {"--fps", "0"},         {"--height", "170"}, {"--weight", "1e9"},   {"--iterations", "10abc"}};
  for (const auto& o : out_of_range) {
    std::vector<std::string> a = base_args("range", good);
    set_arg(a, o.first, o.second);
    if (o.first == "--height") set_arg(a, "--weight", "70");
    if (o.first == "--weight") set_arg(a, "--height", "1.7");
    cases.push_back({o.first + " " + o.second, a, 2, {o.first}});
  }
  {
    std::vector<std::string> a = base_args("focalrange", good);
    a.erase(a.begin() + 2, a.begin() + 4);  // no --camera
    a.insert(a.end(), {"--focal", "1000", "--width", "100000", "--height-px", "540"});
    cases.push_back({"--width 100000", a, 2, {"--width"}});
  }
  {
    std::vector<std::string> a = base_args("dims", good);
    set_arg(a, "--shape-dims", "200");
    cases.push_back({"--shape-dims above the model's", a, 2, {"--shape-dims", "components"}});
  }
  {
    std::string many = "0.1";
    for (int i = 1; i < 400; ++i) many += ", 0.1";
    nn::write_file_atomic(kRoot + "/long_shape.json", "{\"beta\": [" + many + "]}");  // more components than the model has
    nn::write_file_atomic(kRoot + "/broken_shape.json", "{\"beta\": [0.1, ");
    nn::write_file_atomic(kRoot + "/text_shape.json", "{\"beta\": [\"a\"]}");
    nn::write_file_atomic(kRoot + "/huge_shape.json", "[0.5, 1681, 0]");
    // SMPL's name "betas" (was "missing key \"beta\""), read and checked as "beta" is.
    nn::write_file_atomic(kRoot + "/huge_betas.json", "{\"betas\": [[0.5, 1681, 0]]}");
    nn::write_file_atomic(kRoot + "/long_betas.json", "{\"betas\": [" + many + "]}");
    nn::write_file_atomic(kRoot + "/two_shapes.json", "{\"beta\": [0.1, 0.2], \"betas\": [0.1, 0.3]}");
    const std::vector<std::pair<const char*, const char*>> shapes = {{"long_shape.json", "shape components"},
                                                                     {"broken_shape.json", "expected a value"},
                                                                     {"text_shape.json", "beta[0] is not a finite number"},
                                                                     {"huge_shape.json", "beta[1] = 1681 is outside [-10, 10]"},
                                                                     {"huge_betas.json", "betas[1] = 1681 is outside [-10, 10]"},
                                                                     {"long_betas.json", "400 shape components"},
                                                                     {"two_shapes.json", "\"beta\" and \"betas\" differ"}};
    for (const auto& [f, says] : shapes) {
      std::vector<std::string> a = base_args("shapefile", good);
      a.erase(a.begin() + 4, a.begin() + 6);  // no --calibration
      set_arg(a, "--shape", kRoot + "/" + f);
      cases.push_back({std::string("bad --shape ") + f, a, 1, {f, says}});
    }
  }
  // Outputs over each other or over an input, however spelled: refused before any work.
  {
    const std::string out = kRoot + "/overwrite_out";
    const std::vector<std::pair<std::vector<std::string>, std::string>> rows = {
        {{"--bvh", out + "/results.json"}, "phd_fit writes its results.json there"},
        {{"--gltf", "./" + out + "//overlays/../subject.obj"}, "phd_fit writes its subject.obj there"},
        {{"--bvh", out + "/overlays/motion.bvh"}, "the overlays folder"},
        {{"--bvh", out + "/"}, "that is the --out folder"},
        {{"--bvh", kRoot + "/same.bvh", "--gltf", "./" + kRoot + "/same.bvh"}, "--bvh and --gltf name one file"},
        {{"--gltf", kRoot + "/same.glb", "--npz", kRoot + "//same.glb"}, "--gltf and --npz name one file"},
        {{"--npz", out + "/subject.json"}, "phd_fit writes its subject.json there"},
        {{"--gltf", kDemo + "/camera.json"}, "that is the --camera input"}};
    for (const auto& [extra, says] : rows) {
      std::vector<std::string> a = base_args("overwrite", good);
      a.insert(a.end(), extra.begin(), extra.end());
      cases.push_back({"overwrite: " + says, a, 2, {says}});
    }
  }
  // Options that would silently override or void each other: usage errors (the --shape
  // one ignored the calibration frame).
  const std::vector<std::vector<std::string>> conflicts = {{"--shape", kDemo + "/truth.json"},
                                                           {"--focal", "1000"},
                                                           {"--width", "960"},
                                                           {"--previous-init", "--init", kRoot + "/huge_init.json"},
                                                           {"--person-index", "0", "--person-box", "0,0,10,10"}};
  const std::vector<std::string> conflict_says = {"give --shape or --calibration, not both", "give --camera or --focal, not both",
                                                  "--width with --camera", "give --init or --previous-init, not both",
                                                  "give --person-index or --person-box, not both"};
  for (size_t i = 0; i < conflicts.size(); ++i) {
    std::vector<std::string> a = base_args("conflict", good);
    a.insert(a.end(), conflicts[i].begin(), conflicts[i].end());
    cases.push_back({conflict_says[i], a, 2, {conflict_says[i]}});
  }
  for (const char* o : {"--rest", "--shape-dims"}) {
    std::vector<std::string> a = base_args("conflict", good);
    a.erase(a.begin() + 4, a.begin() + 6);  // no --calibration
    a.insert(a.end(), {"--shape", kDemo + "/truth.json", o, o == std::string("--rest") ? "I" : "4"});
    cases.push_back({std::string(o) + " with --shape", a, 2, {o, "--shape replaces"}});
  }
  for (const Case& c : cases) {
    SECTION(c.name) {
      const app::FitResult r = app::fit_app(c.args, true);
      INFO(c.name << ": code " << r.code << ", message: " << r.message);
      CHECK(r.code == c.code);
      CHECK(r.message.find('\n') == std::string::npos);
      for (const std::string& s : c.says) CHECK(r.message.find(s) != std::string::npos);
      std::string out;
      for (size_t i = 0; i + 1 < c.args.size(); ++i)
        if (c.args[i] == "--out") out = c.args[i + 1];
      CHECK_FALSE(nn::file_exists(out + "/results.json"));
    }
  }
}

TEST_CASE("phd_fit reads a --shape file as SMPL tools write it: {\"betas\": [...]}, also as one row", "[app]") {
  nn::make_dirs(kRoot);
  const std::string good = frames_dir("betas");
  std::vector<std::string> a = base_args("betas", good);
  a.erase(a.begin() + 4, a.begin() + 6);  // no --calibration
  for (const char* text :
       {"{\"betas\": [0.5, -1.25, 2]}", "{\"betas\": [[0.5, -1.25, 2]]}", "{\"beta\": [0.5, -1.25, 2], \"betas\": [0.5, -1.25, 2]}"}) {
    INFO(text);
    nn::write_file_atomic(kRoot + "/betas.json", text);
    set_arg(a, "--shape", kRoot + "/betas.json");
    const app::FitResult r = app::fit_app(a, true);
    INFO(r.message);
    REQUIRE(r.code == 0);
    const json::Value beta = json::Value::parse(nn::read_file(kRoot + "/betas_out/results.json")).at("subject").at("beta");
    REQUIRE(beta.size() >= 3);
    CHECK(beta[0].as_number() == 0.5);
    CHECK(beta[1].as_number() == -1.25);
    CHECK(beta[2].as_number() == 2);
    for (size_t k = 3; k < beta.size(); ++k) CHECK(beta[k].as_number() == 0);
  }
}

TEST_CASE("phd_fit refuses a --bvh, --gltf or --npz that is no file to write before any work", "[app]") {
  // A pipe, a device, a folder: each was refused only after the whole fit, by the write.
  nn::make_dirs(kRoot + "/target_folder.glb");
  const std::string fifo = kRoot + "/target.fifo";
  std::remove(fifo.c_str());
  REQUIRE(mkfifo(fifo.c_str(), 0600) == 0);
  const std::string good = frames_dir("target");
  const std::vector<std::tuple<std::string, std::string, std::string>> rows = {
      {"--bvh", fifo, "not a regular file (a device, pipe or socket)"},
      {"--gltf", fifo, "not a regular file (a device, pipe or socket)"},
      {"--bvh", "/dev/null", "not a regular file (a device, pipe or socket)"},
      {"--gltf", kRoot + "/target_folder.glb", "is a folder, not a file to write"},
      {"--npz", fifo, "not a regular file (a device, pipe or socket)"},
      {"--npz", kRoot + "/target_folder.glb", "is a folder, not a file to write"}};
  for (const auto& [option, path, says] : rows) {
    INFO(option << " " << path);
    std::vector<std::string> a = base_args("target", good);
    nn::remove_tree(kRoot + "/target_out");
    set_arg(a, option, path);
    app::FitJob job;
    CHECK_THROWS_WITH(app::parse_fit_job(a, job), Catch::StartsWith(path + ": " + says));  // with the options, before the inputs are read
    const app::FitResult r = app::fit_app(a, true);
    CHECK(r.code == 1);
    CHECK_THAT(r.message, Catch::StartsWith(path + ": " + says));
    CHECK_FALSE(nn::file_exists(kRoot + "/target_out"));
  }
  struct stat st;
  CHECK((lstat(fifo.c_str(), &st) == 0 && S_ISFIFO(st.st_mode)));
  std::remove(fifo.c_str());
}

TEST_CASE("phd_fit skips a frame without keypoints and fits the rest", "[app]") {
  nn::make_dirs(kRoot);
  std::string text = nn::read_file(demo_frame(1));
  // Every confidence (each third number of the keypoints) to 0.
  const size_t open = text.find('[', text.find("keypoints")), close = text.find(']', open);
  std::string list = text.substr(open + 1, close - open - 1), zeroed;
  int idx = 0;
  size_t pos = 0;
  while (pos <= list.size()) {
    const size_t comma = list.find(',', pos);
    const std::string item = list.substr(pos, comma == std::string::npos ? std::string::npos : comma - pos);
    zeroed += (idx % 3 == 2 ? "0" : item) + (comma == std::string::npos ? "" : ",");
    ++idx;
    if (comma == std::string::npos) break;
    pos = comma + 1;
  }
  text = text.substr(0, open + 1) + zeroed + text.substr(close);
  const std::string dir = frames_dir("zero_conf", text);
  std::vector<std::string> a = base_args("zero_conf", dir);
  a.push_back("--obj");
  const app::FitResult r = app::fit_app(a, true);
  INFO(r.message);
  REQUIRE(r.code == 0);
  REQUIRE(r.warnings.size() == 1);
  CHECK(r.warnings[0].find("000001.json") != std::string::npos);
  const std::string res = nn::read_file(r.out_dir + "/results.json");
  CHECK(res.find("\"skipped\"") != std::string::npos);
  CHECK(nn::file_exists(r.out_dir + "/meshes/000000.obj"));
  CHECK_FALSE(nn::file_exists(r.out_dir + "/meshes/000001.obj"));
  CHECK(nn::file_exists(r.out_dir + "/subject.obj"));
}

TEST_CASE("phd_fit reads a calibration frame from a NumPy file of one frame, as --keypoints reads them", "[app]") {
  nn::make_dirs(kRoot);
  const phd::Keypoints2D cal = phd::read_keypoints_file(kDemo + "/calibration.json");
  const std::vector<float> one(cal.coco, cal.coco + 51);
  nn::write_file_atomic(kRoot + "/calibration.npy", npz::write_npy(npz::Array::from_f32({17, 3}, one)));
  npz::NpzFile z;
  z.set("keypoints", npz::Array::from_f32({1, 17, 3}, one));
  z.save(kRoot + "/calibration.npz");
  std::vector<float> two = one;
  two.insert(two.end(), one.begin(), one.end());
  nn::write_file_atomic(kRoot + "/calibration2.npy", npz::write_npy(npz::Array::from_f32({2, 17, 3}, two)));
  const std::string good = frames_dir("npy_cal");
  std::vector<std::string> a = base_args("npy_cal", good);
  REQUIRE(app::fit_app(a, true).code == 0);
  const json::Value beta = json::Value::parse(nn::read_file(kRoot + "/npy_cal_out/results.json")).at("subject").at("beta");
  for (const char* f : {"calibration.npy", "calibration.npz"}) {
    INFO(f);
    set_arg(a, "--calibration", kRoot + "/" + f);
    const app::FitResult r = app::fit_app(a, true);
    INFO(r.message);
    REQUIRE(r.code == 0);
    const json::Value b = json::Value::parse(nn::read_file(kRoot + "/npy_cal_out/results.json")).at("subject").at("beta");
    REQUIRE(b.size() == beta.size());
    for (size_t k = 0; k < b.size(); ++k) CHECK(b[k].as_number() == Approx(beta[k].as_number()).margin(1e-6));  // the same frame
  }
  set_arg(a, "--calibration", kRoot + "/calibration2.npy");
  const app::FitResult r = app::fit_app(a, true);
  CHECK(r.code == 1);
  CHECK_THAT(r.message, Catch::Contains("calibration2.npy: 2 frames of keypoints; the calibration is one rest-pose frame"));
}

TEST_CASE("phd_fit without input options fits the demo, with the other options as given", "[app]") {
  app::FitJob job;
  REQUIRE(app::parse_fit_job({"--out", kRoot + "/demo_out", "--iterations", "3"}, job));
  CHECK(job.keypoints == kDemo + "/frames");  // the suite runs from the repository root
  CHECK(job.truth == kDemo + "/truth.json");
  CHECK(job.calibration == kDemo + "/calibration.json");
  CHECK(job.out == kRoot + "/demo_out");
  CHECK(job.fit.iterations == 3);
  CHECK(job.height > 0);
  // An input option means no demo: the rest must be given.
  app::FitJob other;
  CHECK_THROWS_AS(app::parse_fit_job({"--camera", kDemo + "/camera.json"}, other), app::UsageError);
}

TEST_CASE("phd_fit without a camera assumes the focal length from the image size, and says so", "[app]") {
  nn::make_dirs(kRoot + "/nocam_frames");
  render::Image(320, 240, render::Color{0, 0, 0}).save_png(kRoot + "/nocam_frames/000000.png");
  const std::vector<std::string> rest = {"--keypoints", kDemo + "/frames", "--shape", kDemo + "/truth.json", "--out", kRoot + "/nocam"};
  const app::FitJob sized = job_with(rest, {"--width", "960", "--height-px", "540"});
  CHECK(sized.focal_assumed);
  CHECK(sized.K.fx == Approx(app::kAssumedFocalPerDiagonal * std::hypot(960.0, 540.0)));
  CHECK(sized.K.fy == sized.K.fx);
  CHECK(sized.K.cx == 479.5);
  CHECK(sized.K.cy == 269.5);
  const app::FitJob framed = job_with(rest, {"--frames", kRoot + "/nocam_frames"});  // the size of the video's frames
  CHECK(framed.focal_assumed);
  CHECK(framed.K.width == 320);
  CHECK(framed.K.height == 240);
  CHECK(framed.K.fx == Approx(0.75 * 400));
  const app::FitJob given = job_with(rest, {"--focal", "800", "--width", "960", "--height-px", "540"});
  CHECK_FALSE(given.focal_assumed);
  CHECK(given.K.fx == 800);
  app::FitJob none;
  std::vector<std::string> a = rest;
  CHECK_THROWS_WITH(app::parse_fit_job(a, none), Catch::Contains("the image size alone"));
  a.insert(a.end(), {"--frames", kRoot + "/no_such_frames"});
  CHECK_THROWS_WITH(app::parse_fit_job(a, none), Catch::Contains("no_such_frames: no such folder"));
}

TEST_CASE("phd_fit takes a camera of a calibration, and the frames' size over a padded one", "[app]") {
  nn::make_dirs(kRoot + "/calib_frames");
  render::Image(320, 240, render::Color{0, 0, 0}).save_png(kRoot + "/calib_frames/000000.png");
  nn::write_file_atomic(kRoot + "/Calib.toml",
                        "[side]\nsize = [330.0, 240.0]\nmatrix = [[400.0, 0.0, 160.0], [0.0, 400.0, 120.0], [0.0, 0.0, 1.0]]\n"
                        "[front]\nsize = [320.0, 240.0]\nmatrix = [[300.0, 0.0, 160.0], [0.0, 300.0, 120.0], [0.0, 0.0, 1.0]]\n");
  const std::vector<std::string> rest = {"--keypoints", kDemo + "/frames", "--shape", kDemo + "/truth.json", "--out", kRoot + "/calib"};
  const app::FitJob side =
      job_with(rest, {"--camera", kRoot + "/Calib.toml", "--camera-name", "side", "--frames", kRoot + "/calib_frames"});
  CHECK(side.camera_name == "side");
  CHECK(side.K.fx == 400);
  CHECK(side.K.width == 320);  // the frames' size: the calibration's 330 is 10 px of padding
  CHECK(side.K.cx == 160);     // the principal point kept
  CHECK_THAT(side.size_note, Catch::Contains("the frames are 320x240, the camera says 330x240"));
  const app::FitJob front = job_with(rest, {"--camera", kRoot + "/Calib.toml", "--camera-name", "front"});
  CHECK(front.K.fx == 300);
  CHECK(front.size_note.empty());
  app::FitJob bad;
  std::vector<std::string> a = {"--camera-name", "side", "--width", "320", "--height-px", "240"};
  a.insert(a.end(), rest.begin(), rest.end());
  CHECK_THROWS_WITH(app::parse_fit_job(a, bad), Catch::Contains("--camera-name needs --camera"));
  std::vector<std::string> b = {"--camera", kRoot + "/Calib.toml"};
  b.insert(b.end(), rest.begin(), rest.end());
  CHECK_THROWS_WITH(app::parse_fit_job(b, bad), Catch::Contains("holds 2 cameras (side, front)"));
}

TEST_CASE("phd_fit pairs frames with keypoints by order when no name matches", "[app]") {
  // A COCO results file names its images by number; the video's frames are named otherwise.
  std::string results = "[";
  for (int i = 0; i < 2; ++i) {
    const phd::Keypoints2D k = phd::read_keypoints_file(demo_frame(i));
    results += std::string(i ? ", " : "") + "{\"image_id\": " + std::to_string(i + 1) + ", \"category_id\": 1, \"keypoints\": [";
    for (int j = 0; j < 51; ++j) results += (j ? ", " : "") + std::to_string(k.coco[j]);
    results += "], \"score\": 0.9}";
  }
  nn::write_file_atomic(kRoot + "/results_coco.json", results + "]");
  const std::string dir = kRoot + "/named_frames";
  nn::remove_tree(dir);
  nn::make_dirs(dir);
  render::Image(960, 540, render::Color{200, 0, 0}).save_png(dir + "/clip_00009.png");
  render::Image(960, 540, render::Color{0, 200, 0}).save_png(dir + "/clip_00010.png");
  nn::write_file_atomic(dir + "/._clip_00009.png", std::string("\0\5\26\7\0\2\0\0Mac OS X", 16));  // macOS AppleDouble: no image
  nn::make_dirs(dir + "/thumbs.png");                                                              // a folder: no image
  std::vector<std::string> a = args_with_frames("by_order", kRoot + "/results_coco.json", dir);
  REQUIRE(app::fit_app(a, true).code == 0);
  // The overlays are named after the keypoint frames ("1", "2"), drawn on clip_00009 then clip_00010.
  CHECK(nn::file_exists(kRoot + "/by_order_out/overlays/1.png"));
  CHECK(nn::file_exists(kRoot + "/by_order_out/overlays/2.png"));
  CHECK(int(render::Image::load(kRoot + "/by_order_out/overlays/1.png").at(950, 530).r) > 150);  // clip_00009: red
  CHECK(int(render::Image::load(kRoot + "/by_order_out/overlays/2.png").at(950, 530).g) > 150);  // clip_00010: green
  render::Image(960, 540, render::Color{0, 0, 0}).save_png(dir + "/clip_00011.png");             // three images for two frames
  const app::FitResult r = app::fit_app(a, true);
  CHECK(r.code == 1);
  CHECK_THAT(r.message, Catch::Contains("its 3 images are not one per keypoint frame (2)"));
  // Named like the keypoint frames, in any case of the extension: matched by name, whatever
  // else the folder holds.
  const std::string named = kRoot + "/case_frames";
  nn::remove_tree(named);
  nn::make_dirs(named);
  render::Image(960, 540, render::Color{200, 0, 0}).save_png(named + "/1.Png");
  render::Image(960, 540, render::Color{0, 200, 0}).save_png(named + "/2.PNG");
  render::Image(960, 540, render::Color{0, 0, 0}).save_png(named + "/thumbnail.png");
  set_arg(a, "--frames", named);
  const app::FitResult m = app::fit_app(a, true);
  INFO(m.message);
  REQUIRE(m.code == 0);
  CHECK(int(render::Image::load(kRoot + "/by_order_out/overlays/1.png").at(950, 530).r) > 150);
  CHECK(int(render::Image::load(kRoot + "/by_order_out/overlays/2.png").at(950, 530).g) > 150);
}

TEST_CASE("phd_fit keeps the fit when a video frame does not decode: that overlay on grey, a warning", "[app]") {
  // A 16 x 16 JPEG (the fuzz regression's, at the size it was encoded at) cut short before
  // its end marker: its header passes the check before the fit, stb's decoder then fails.
  std::string jpeg = nn::read_file("tests/fuzz/regressions/jpeg_9000x7000_in_613_bytes.jpg");
  const size_t sof = jpeg.find("\xFF\xC0");
  REQUIRE(sof != std::string::npos);
  for (size_t at : {sof + 5, sof + 7}) jpeg[at] = 0, jpeg[at + 1] = 16;
  const std::string dir = kRoot + "/cut_jpeg_frames";
  nn::remove_tree(dir);
  nn::make_dirs(dir);
  nn::write_file_atomic(dir + "/000000.jpg", jpeg);
  nn::write_file_atomic(dir + "/000001.jpg", jpeg.substr(0, jpeg.size() - 2));  // no end marker
  nn::write_file_atomic(kRoot + "/camera16.json", "{\"width\": 16, \"height\": 16, \"fx\": 20}");
  std::vector<std::string> a = args_with_frames("cut_jpeg", frames_dir("cut_jpeg"), dir);
  set_arg(a, "--camera", kRoot + "/camera16.json");
  const app::FitResult r = app::fit_app(a, true);
  INFO(r.message);
  REQUIRE(r.code == 0);
  const std::string warnings = joined(r.warnings);
  CHECK_THAT(warnings, Catch::Contains(dir + "/000001.jpg: cannot decode image") && Catch::Contains("its overlay drawn on grey"));
  CHECK_THAT(warnings, !Catch::Contains("000000.jpg"));
  CHECK(nn::file_exists(r.out_dir + "/results.json"));
  CHECK(nn::file_exists(r.out_dir + "/overlays/000000.png"));
  CHECK(nn::file_exists(r.out_dir + "/overlays/000001.png"));
}

TEST_CASE("phd_fit keeps the fit when a video frame's header does not read; no image that reads is an error", "[app]") {
  const std::string dir = kRoot + "/cut_png_frames";
  nn::remove_tree(dir);
  nn::make_dirs(dir);
  render::Image(960, 540, render::Color{200, 0, 0}).save_png(dir + "/000000.png");
  const std::string png = nn::read_file(dir + "/000000.png");
  nn::write_file_atomic(dir + "/000001.png", png.substr(0, 60));  // cut inside its first chunk
  std::vector<std::string> a = args_with_frames("cut_png", frames_dir("cut_png"), dir);
  const app::FitResult r = app::fit_app(a, true);
  INFO(r.message);
  REQUIRE(r.code == 0);
  CHECK_THAT(joined(r.warnings), Catch::Contains("1 frames have no image in the --frames folder that reads (drawn on grey)"));
  CHECK(int(render::Image::load(r.out_dir + "/overlays/000000.png").at(950, 530).r) > 150);  // its picture
  CHECK(nn::file_exists(r.out_dir + "/overlays/000001.png"));                                // on grey
  // Every image broken: the folder is no video's frames; an error naming the first, nothing written.
  nn::write_file_atomic(dir + "/000000.png", png.substr(0, 60));
  set_arg(a, "--out", kRoot + "/cut_png_all_out");
  const app::FitResult e = app::fit_app(a, true);
  CHECK(e.code == 1);
  CHECK_THAT(e.message, Catch::Contains(dir + "/000000.png") && Catch::Contains("every other"));
  CHECK_FALSE(nn::file_exists(kRoot + "/cut_png_all_out"));
}

TEST_CASE("phd_fit on a video that never shows the whole body falls back to the mean shape, saying so", "[app]") {
  const std::string dir = kRoot + "/upper_frames";
  nn::make_dirs(dir);
  for (int i = 0; i < 3; ++i) {  // a webcam's view: the legs (hips down) never seen
    const phd::Keypoints2D k = phd::read_keypoints_file(demo_frame(i));
    float kp[51];
    std::copy(k.coco, k.coco + 51, kp);
    for (int j = 13; j < 17; ++j) kp[j * 3] = kp[j * 3 + 1] = kp[j * 3 + 2] = 0;
    phd::write_coco_keypoints(dir + "/" + std::to_string(i) + ".json", kp, k.bbox, k.score);
  }
  std::vector<std::string> a = base_args("upper", dir);
  set_arg(a, "--calibration", "auto");
  const app::FitResult r = app::fit_app(a, true);
  REQUIRE(r.code == 0);
  REQUIRE_FALSE(r.warnings.empty());
  CHECK_THAT(r.warnings[0],
             Catch::Contains("no frame shows the whole body") && Catch::Contains("the mean shape scaled to the given height"));
  const json::Value res = json::Value::parse(nn::read_file(kRoot + "/upper_out/results.json"));
  CHECK_THAT(res.at("subject").at("source").as_string(), Catch::Contains("mean shape scaled to the given height"));
  CHECK(res.at("subject").at("height").as_number() == Approx(res.at("subject").at("given_height").as_number()).margin(0.005));
  for (size_t f = 0; f < 3; ++f) CHECK(res.at("frames")[f].at("ok").as_bool());
}

TEST_CASE("phd_fit warns when many keypoints lie outside the camera's image, or all in its top-left quarter", "[app]") {
  // The demo's 960 x 540 keypoints (the person at x 445-490 px) with a smaller portrait
  // camera: every keypoint lies right of its 300 px width.
  const std::string cam = kRoot + "/portrait_camera.json";
  nn::write_file_atomic(cam, "{\"width\": 300, \"height\": 400, \"fx\": 743, \"fy\": 743, \"cx\": 150, \"cy\": 200}");
  std::vector<std::string> a = base_args("portrait", frames_dir("portrait"));
  set_arg(a, "--camera", cam);
  const app::FitResult r = app::fit_app(a, true);
  REQUIRE(r.code == 0);  // a warning, never an error: keypoints of a crop in a larger image's pixels are real too
  const std::string all = joined(r.warnings);
  CHECK_THAT(all, Catch::Contains("confident keypoints lie outside the camera's 300x400 image") && Catch::Contains("far beyond it"));
  const json::Value res = json::Value::parse(nn::read_file(kRoot + "/portrait_out/results.json"));
  CHECK_THAT(res.at("keypoints").at("outside_image").as_string(), Catch::Contains("300x400"));
  // A camera of twice the size (the keypoints detected on a half-size copy, read as the full
  // frames' pixels): every keypoint in its top-left quarter.
  const std::string big = kRoot + "/double_camera.json";
  nn::write_file_atomic(big, "{\"width\": 1920, \"height\": 1080, \"fx\": 1486, \"fy\": 1486, \"cx\": 959.5, \"cy\": 539.5}");
  std::vector<std::string> d = base_args("double", frames_dir("double"));
  set_arg(d, "--camera", big);
  const app::FitResult rd = app::fit_app(d, true);
  REQUIRE(rd.code == 0);
  CHECK_THAT(joined(rd.warnings), Catch::Contains("lies in the top-left quarter of the camera's 1920x1080 image") &&
                                      Catch::Contains("a downscaled copy of the frames (960x540 or smaller)"));
  // The demo's own camera: no such warning.
  std::vector<std::string> b = base_args("landscape", frames_dir("landscape"));
  REQUIRE(app::fit_app(b, true).code == 0);
  const json::Value ok = json::Value::parse(nn::read_file(kRoot + "/landscape_out/results.json"));
  CHECK(ok.at("keypoints").at("outside_image").as_string().empty());
}

TEST_CASE("phd_fit meets a given height and weight, and warns when the shape is far outside the population", "[app]") {
  std::vector<std::string> a = base_args("heavy", frames_dir("heavy"));
  a.insert(a.end(), {"--height", "1.50", "--weight", "150"});
  const app::FitResult r = app::fit_app(a, true);
  REQUIRE(r.code == 0);
  CHECK_THAT(joined(r.warnings),
             Catch::Contains("the shape meeting the given height and weight lies far outside the body model's population"));
  const json::Value res = json::Value::parse(nn::read_file(kRoot + "/heavy_out/results.json"));
  CHECK(res.at("subject").at("height").as_number() == Approx(1.50).margin(0.01));
  CHECK(res.at("subject").at("weight").as_number() == Approx(150).margin(1.5));
}

TEST_CASE("phd_fit reads keypoints normalised to the image size as such", "[app]") {
  const std::string dir = kRoot + "/normalised_frames";
  nn::make_dirs(dir);
  for (int i = 0; i < 2; ++i) {  // the demo's first two frames in shares of its 960 x 540 image
    const phd::Keypoints2D k = phd::read_keypoints_file(demo_frame(i));
    float kp[51], box[4] = {k.bbox[0] / 960, k.bbox[1] / 540, k.bbox[2] / 960, k.bbox[3] / 540};
    for (int j = 0; j < 17; ++j)
      kp[j * 3] = k.coco[j * 3] / 960, kp[j * 3 + 1] = k.coco[j * 3 + 1] / 540, kp[j * 3 + 2] = k.coco[j * 3 + 2];
    phd::write_coco_keypoints(dir + "/" + std::to_string(i) + ".json", kp, box, k.score);
  }
  std::vector<std::string> a = base_args("normalised", dir), b = base_args("pixels", frames_dir("pixels"));
  for (auto* v : {&a, &b}) set_arg(*v, "--iterations", "10");
  REQUIRE(app::fit_app(a, true).code == 0);
  REQUIRE(app::fit_app(b, true).code == 0);
  const json::Value ra = json::Value::parse(nn::read_file(kRoot + "/normalised_out/results.json"));
  const json::Value rb = json::Value::parse(nn::read_file(kRoot + "/pixels_out/results.json"));
  CHECK(ra.at("keypoints").at("normalised_coordinates").as_bool());
  CHECK_FALSE(rb.at("keypoints").at("normalised_coordinates").as_bool());
  for (size_t f = 0; f < 2; ++f)
    for (size_t c = 0; c < 3; ++c) {
      const double pa = ra.at("frames")[f].at("pelvis")[c].as_number(), pb = rb.at("frames")[f].at("pelvis")[c].as_number();
      CHECK(std::abs(pa - pb) < 0.01);  // the same fit but for the coordinates' float rounding
    }
}

TEST_CASE("phd_fit on real-video faults: empty frames skipped, --strict, nobody at all, flags and animations", "[app]") {
  nn::make_dirs(kRoot);
  nn::remove_tree(kRoot + "/empty_out");  // an older run's folder
  // Frame 1 with nobody in it, as OpenPose and Pose2Sim write it, or a file cut short (a
  // detector stopped while writing it): skipped when each frame is fitted alone,
  // interpolated from its neighbours by the sequence stage (the default).
  const char* const no_person = "\"no person in the frame\"";
  const char* const cut_short = "\"the file could not be read: ";
  const std::pair<const char*, const char*> empties[] = {{"{\"version\": 1.3, \"people\": []}", no_person},
                                                         {"{\"version\": 1.3, \"people\": [{}]}", no_person},
                                                         {"[]", no_person},
                                                         {"{\"version\": 1.3, \"people\": [{\"pose_keypoints_2d\": [1", cut_short}};
  for (const bool per_frame : {true, false})
    for (const auto& [empty, why] : empties) {
      INFO(empty << (per_frame ? " --per-frame" : " with the sequence stage"));
      const std::string dir = frames_dir("empty", empty);
      nn::write_file_atomic(dir + "/000002.json", nn::read_file(demo_frame(2)));  // the empty frame between two
      std::vector<std::string> a = base_args("empty", dir);
      a.insert(a.end(), {"--bvh", kRoot + "/empty_out/motion.bvh", "--gltf", kRoot + "/empty_out/motion.glb"});
      if (per_frame) a.push_back("--per-frame");
      const app::FitResult r = app::fit_app(a, true);
      INFO(r.message);
      REQUIRE(r.code == 0);
      const std::string res = nn::read_file(r.out_dir + "/results.json");
      CHECK(res.find(why) != std::string::npos);
      CHECK(res.find(per_frame ? "\"skipped\": 1" : "\"interpolated\": 1") != std::string::npos);  // flag_counts
      CHECK(res.find(per_frame ? "\"interpolated\": 1" : "\"skipped\": 1") == std::string::npos);
      CHECK(nn::file_exists(kRoot + "/empty_out/motion.bvh"));  // inside the output folder: staged with it
      CHECK(nn::file_exists(kRoot + "/empty_out/motion.glb"));
      // The same motion from results.json afterwards (phd_body export), byte for byte.
      std::vector<std::string> ea = {"phd_body", "export", r.out_dir + "/results.json", "--bvh", kRoot + "/empty_again.bvh"};
      std::vector<char*> argv;
      for (std::string& x : ea) argv.push_back(&x[0]);
      REQUIRE(app::export_command(int(argv.size()), argv.data()) == 0);
      CHECK(nn::read_file(kRoot + "/empty_again.bvh") == nn::read_file(kRoot + "/empty_out/motion.bvh"));
    }
  // A run that fails leaves the earlier run's folder as it was (the outputs are staged).
  {
    const std::string before = nn::read_file(kRoot + "/empty_out/results.json");
    std::vector<std::string> a = base_args("empty", kRoot + "/empty_frames");
    a.push_back("--strict");
    CHECK(app::fit_app(a, true).code == 1);
    CHECK(nn::read_file(kRoot + "/empty_out/results.json") == before);
    CHECK(nn::file_exists(kRoot + "/empty_out/motion.bvh"));
  }
  // --strict: the flagged frame is an error, and nothing is written.
  const std::string dir = frames_dir("strict", "{\"people\": []}");
  std::vector<std::string> a = base_args("strict", dir);
  a.push_back("--strict");
  const app::FitResult s = app::fit_app(a, true);
  CHECK(s.code == 1);
  CHECK(s.message.find("--strict") != std::string::npos);
  CHECK(s.message.find("1 skipped") != std::string::npos);
  CHECK_FALSE(nn::file_exists(kRoot + "/strict_out/results.json"));
  // Nobody in any frame: an error naming the folder.
  const std::string none = kRoot + "/none_frames";
  nn::make_dirs(none);
  nn::write_file_atomic(none + "/000000.json", "{\"people\": []}");
  const app::FitResult n = app::fit_app(base_args("none", none), true);
  CHECK(n.code == 1);
  CHECK(n.message.find("none_frames: no person in any frame (its one frame has") != std::string::npos);
  // OpenPose files of 75 zeros a frame: the same, never the BODY_25 / BODY_25B question.
  const std::string zeros = kRoot + "/zero_frames";
  nn::make_dirs(zeros);
  std::string z = "[0";
  for (int i = 1; i < 75; ++i) z += ", 0";
  for (int f = 0; f < 3; ++f)
    nn::write_file_atomic(zeros + "/00000" + std::to_string(f) + ".json", "{\"people\": [{\"pose_keypoints_2d\": " + z + "]}]}");
  const app::FitResult zr = app::fit_app(base_args("zero", zeros), true);
  CHECK(zr.code == 1);
  CHECK(zr.message.find("zero_frames: no person in any frame (none of its 3 frames has a person with two keypoints seen)") !=
        std::string::npos);
  // Bad values of the new options are usage errors.
  std::vector<std::string> b = base_args("badfmt", frames_dir("badfmt"));
  set_arg(b, "--keypoint-format", "body21");
  CHECK(app::fit_app(b, true).code == 2);
  set_arg(b, "--keypoint-format", "auto");
  set_arg(b, "--person-box", "1,2,3");
  CHECK(app::fit_app(b, true).code == 2);
  std::vector<std::string> o = base_args("emptyout", frames_dir("emptyout"));
  set_arg(o, "--out", "");
  const app::FitResult e = app::fit_app(o, true);
  CHECK(e.code == 2);
  CHECK(e.message.find("--out") != std::string::npos);
}

TEST_CASE("phd_fit stages an animation inside --out however its path is spelled, and makes its folder", "[app]") {
  nn::make_dirs(kRoot);
  const std::string out = kRoot + "/spelled_out";
  nn::remove_tree(out);
  nn::remove_tree(kRoot + "/spelled_anim");
  std::vector<std::string> a = base_args("spelled", frames_dir("spelled"));
  a.insert(a.end(),
           {"--bvh", "./" + out + "/x/../motion.bvh", "--gltf", kRoot + "/spelled_anim/motion.glb", "--npz", out + "//motion.npz"});
  const app::FitResult r = app::fit_app(a, true);
  INFO(r.message);
  REQUIRE(r.code == 0);
  CHECK(nn::file_exists(out + "/motion.bvh"));
  CHECK(nn::file_exists(kRoot + "/spelled_anim/motion.glb"));
  // The SMPL parameters: one row per frame, the frames' poses as results.json has them.
  const npz::NpzFile params = npz::NpzFile::load(out + "/motion.npz");
  const json::Value res = json::Value::parse(nn::read_file(out + "/results.json"), "results.json");
  const size_t F = res.at("frames").size();
  CHECK(params.at("poses").shape == std::vector<int64_t>{int64_t(F), 72});
  const std::vector<double> poses = params.at("poses").to_f64();
  CHECK(poses[3] == Approx(res.at("frames")[0].at("theta")[0].as_number()).margin(1e-6));
  // Rerun: the old folder is replaced, and the BVH is in the new one (written beside the
  // staged folder, it went away with the old one).
  REQUIRE(app::fit_app(a, true).code == 0);
  CHECK(nn::file_exists(out + "/motion.bvh"));
}

TEST_CASE("phd_fit fits every shared real detector file as a user would", "[app][real]") {
  const std::string shared = testutil::shared_data();
  const std::string f = shared + "/real/format_cases";
  if (shared.empty() || !nn::file_exists(f)) {
    WARN("SKIPPED: no real detector files under ../shared/data (set PHD_SHARED_DATA)");
    return;
  }
  const std::string small[] = {"--focal", "230", "--width", "153", "--height-px", "192", "--shape", f + "/zero_shape.json"};
  struct Row {
    const char* name;
    std::vector<std::string> args;
    int skipped;
  };
  const Row rows[] = {
      {"Pose2Sim BODY_25B with an empty person",
       {"--keypoints", f + "/p2s_associated_cam03", "--camera", shared + "/real/pose2sim_balancing/cam03/camera.json", "--shape",
        f + "/zero_shape.json"},
       1},
      {"OpenPose BODY_25 with an empty frame", {"--keypoints", f + "/openpose_empty_frame"}, 1},
      {"OpenPose COCO-18", {"--keypoints", f + "/openpose_coco18"}, 0},
      {"mmpose >= 1.0",
       {"--keypoints", f + "/mmpose1x_layout/S1_Directions_1.54138969_000001.json", "--camera", f + "/mmpose1x_layout/camera.json",
        "--shape", f + "/zero_shape.json"},
       0},
      {"OpenPose naming with frames", {"--keypoints", f + "/openpose_naming/keypoints", "--frames", f + "/openpose_naming/frames"}, 0},
  };
  nn::remove_tree(kRoot + "/real_case");  // an older run's folder
  for (const Row& r : rows) {
    INFO(r.name);
    std::vector<std::string> a = r.args;
    if (std::find(a.begin(), a.end(), "--camera") == a.end()) a.insert(a.end(), std::begin(small), std::end(small));
    a.insert(a.end(), {"--out", kRoot + "/real_case", "--iterations", "3"});
    if (std::find(a.begin(), a.end(), "--frames") == a.end()) a.push_back("--no-images");
    const app::FitResult res = app::fit_app(a, true);
    INFO(res.message);
    REQUIRE(res.code == 0);
    // A frame without the subject: skipped, or interpolated by the sequence stage (a video of 3 or more frames).
    const json::Value js = json::Value::parse(nn::read_file(kRoot + "/real_case/results.json"));
    const json::Value& counts = js.at("flag_counts");
    CHECK(counts.at("skipped").as_number() + counts.at("interpolated").as_number() == r.skipped);
  }
  // The overlay was drawn on the real frame (OpenPose's <image>_keypoints.json naming).
  CHECK(nn::file_exists(kRoot + "/real_case/overlays/im1010.png"));
}

TEST_CASE("phd_fit starts a new sequence segment after a gap in the frame numbers and says so", "[app]") {
  // Frames 0-4 and 40-47 of the demo: too few to fill the gap with empty frames (13 files over
  // 48 numbers), so frame 40 follows frame 4 and is no neighbour of it.
  const std::string d = kRoot + "/gap_frames";
  nn::make_dirs(d);
  for (int i : {0, 1, 2, 3, 4, 40, 41, 42, 43, 44, 45, 46, 47}) {
    char name[32];
    std::snprintf(name, sizeof name, "/%06d.json", i);
    nn::write_file_atomic(d + name, nn::read_file(demo_frame(i)));
  }
  std::vector<std::string> a = base_args("gap", d);
  const app::FitResult r = app::fit_app(a, true);
  REQUIRE(r.code == 0);
  const json::Value res = json::Value::parse(nn::read_file(kRoot + "/gap_out/results.json"));
  CHECK(res.at("keypoints").at("frame_number_gaps").as_number() == 1);
  CHECK(res.at("sequence_segments").as_number() == 2);
  CHECK(res.at("frames").size() == 13);
}

TEST_CASE("phd_fit --smoothing scales the sequence stage's acceleration terms: the motion steadier as it grows", "[app]") {
  const std::string d = spoiled_demo_frames("smoothing", 12, [](int, std::vector<double>&) {});
  const std::vector<std::string> rest = base_args("smoothing", d);
  const app::FitJob job = job_with(rest, {"--smoothing", "2.5"});
  const phd::SequenceOptions so;
  CHECK(job.seq.lambda_smooth == 2.5 * so.lambda_smooth);
  CHECK(job.seq.lambda_smooth_rel == 2.5 * so.lambda_smooth_rel);
  CHECK(job.seq.lambda_depth == 2.5 * so.lambda_depth);
  CHECK(job.seq.lambda_data == so.lambda_data);
  // The mean second difference of the camera-space joints (mm/frame^2) of a run at each setting.
  auto jitter = [&](const std::string& s) {
    std::vector<std::string> a = base_args("smoothing_" + s, d);
    set_arg(a, "--smoothing", s);
    REQUIRE(app::fit_app(a, true).code == 0);
    const json::Value res = json::Value::parse(nn::read_file(kRoot + "/smoothing_" + s + "_out/results.json"));
    CHECK(res.at("settings").at("sequence_stage").at("smoothing").as_number() == std::stod(s));
    const json::Value& frames = res.at("frames");
    double sum = 0;
    int n = 0;
    for (size_t t = 1; t + 1 < frames.size(); ++t)
      for (size_t k = 0; k < 72; k += 3) {
        double a2 = 0;
        for (size_t c = 0; c < 3; ++c) {
          const double x = frames[t + 1].at("joints24")[k + c].as_number() - 2 * frames[t].at("joints24")[k + c].as_number() +
                           frames[t - 1].at("joints24")[k + c].as_number();
          a2 += x * x;
        }
        sum += std::sqrt(a2) * 1e3, ++n;
      }
    return sum / n;
  };
  const double low = jitter("0.25"), mid = jitter("1"), high = jitter("4");
  INFO("mean acceleration " << low << " / " << mid << " / " << high << " mm/frame^2 at --smoothing 0.25 / 1 / 4");
  CHECK(high < mid);
  CHECK(mid < low);
}

TEST_CASE("phd_fit swaps back a frame's left and right legs that the frames around contradict", "[app]") {
  // Demo frames 0-9, frame 5's knees and ankles exchanged as a detector does in a side view.
  const std::string d = spoiled_demo_frames("swap", 10, [](int i, std::vector<double>& k) {
    if (i == 5)
      for (int a : {13, 15})
        for (int c = 0; c < 3; ++c) std::swap(k[size_t(3 * a + c)], k[size_t(3 * (a + 1) + c)]);
  });
  for (bool keep : {false, true}) {
    std::vector<std::string> a = base_args(keep ? "swap_keep" : "swap", d);
    if (keep) a.push_back("--keep-labels");
    REQUIRE(app::fit_app(a, true).code == 0);
    const json::Value res = json::Value::parse(nn::read_file(kRoot + (keep ? "/swap_keep_out" : "/swap_out") + "/results.json"));
    CHECK(res.at("keypoints").at("left_right_swapped_frames").as_number() == (keep ? 0 : 1));
    for (size_t i = 0; i < 10; ++i) {
      INFO("frame " << i << (keep ? ", --keep-labels" : ""));
      const json::Value* s = res.at("frames")[i].find("left_right_swapped");
      if (i == 5 && !keep) {
        REQUIRE(s);
        CHECK(s->dump() == "[\"knees\",\"ankles\"]");
      } else {
        CHECK(s == nullptr);
      }
    }
  }
}

TEST_CASE("phd_fit skips a frame whose keypoints all lie on one line, saying why", "[app]") {
  // Demo frames 0-5, frame 2's y written as a constant (an exporter's fault): no body to fit.
  const std::string d = spoiled_demo_frames("line", 6, [](int i, std::vector<double>& k) {
    if (i == 2)
      for (int p = 0; p < 17; ++p) k[size_t(3 * p + 1)] = 300;
  });
  std::vector<std::string> a = base_args("line", d);
  a.push_back("--per-frame");
  REQUIRE(app::fit_app(a, true).code == 0);
  const json::Value res = json::Value::parse(nn::read_file(kRoot + "/line_out/results.json"));
  for (size_t i = 0; i < 6; ++i) {
    INFO("frame " << i);
    const json::Value& f = res.at("frames")[i];
    CHECK(f.at("ok").as_bool() == (i != 2));
    if (i == 2) CHECK_THAT(f.at("skipped").as_string(), Catch::Contains("all lie on one line"));
  }
}

TEST_CASE("phd_fit fits a video turned by a quarter turn as the upright one, in the turned camera", "[app]") {
  // Demo frames 0-9 and the calibration frame turned clockwise (a phone video decoded
  // without its rotation flag), with the camera turned likewise.
  const json::Value cam = json::Value::parse(nn::read_file(kDemo + "/camera.json"));
  const double W = cam.at("width").as_number(), H = cam.at("height").as_number();
  const auto turn = [&](std::vector<double>& k) {
    for (size_t j = 0; j < k.size(); j += 3) {
      const double x = k[j], y = k[j + 1];
      k[j] = (H - 1) - y, k[j + 1] = x;
    }
  };
  const std::string d = spoiled_demo_frames("turned", 10, [&](int, std::vector<double>& k) { turn(k); });
  const std::string up = spoiled_demo_frames("upright", 10, [](int, std::vector<double>&) {});
  json::Value tc = json::Value::object();
  tc.set("width", H);
  tc.set("height", W);
  tc.set("fx", cam.at("fy").as_number());
  tc.set("fy", cam.at("fx").as_number());
  tc.set("cx", (H - 1) - cam.at("cy").as_number());
  tc.set("cy", cam.at("cx").as_number());
  nn::write_file_atomic(kRoot + "/turned_camera.json", tc.dump());
  const std::string turned_cal = spoiled_demo_calibration("turned", turn);

  std::vector<std::string> a = base_args("turned", d), b = base_args("upright", up);
  set_arg(a, "--camera", kRoot + "/turned_camera.json");
  set_arg(a, "--calibration", turned_cal);
  const app::FitResult ra = app::fit_app(a, true), rb = app::fit_app(b, true);
  REQUIRE(ra.code == 0);
  REQUIRE(rb.code == 0);
  const json::Value ta = json::Value::parse(nn::read_file(kRoot + "/turned_out/results.json"));
  const json::Value tb = json::Value::parse(nn::read_file(kRoot + "/upright_out/results.json"));
  CHECK(ta.at("keypoints").at("quarter_turns").as_number() == 3);  // three more turns stand it up
  CHECK(tb.at("keypoints").at("quarter_turns").as_number() == 0);
  for (size_t c = 0; c < 10; ++c)  // the same shape, up to float rounding through SHAPify
    CHECK(ta.at("subject").at("beta")[c].as_number() == Approx(tb.at("subject").at("beta")[c].as_number()).margin(0.02));
  for (size_t i = 0; i < 10; ++i) {
    INFO("frame " << i);
    const json::Value& fa = ta.at("frames")[i];
    const json::Value& fb = tb.at("frames")[i];
    REQUIRE(fa.at("ok").as_bool());
    REQUIRE(fb.at("ok").as_bool());
    // The turned camera sees the upright fit's joints at (-y, x, z).
    const json::Value& ja = fa.at("joints24");
    const json::Value& jb = fb.at("joints24");
    double worst = 0;
    for (size_t j = 0; j < 24; ++j) {
      const double x = jb[j * 3].as_number(), y = jb[j * 3 + 1].as_number(), z = jb[j * 3 + 2].as_number();
      worst = std::max({worst, std::fabs(ja[j * 3].as_number() + y), std::fabs(ja[j * 3 + 1].as_number() - x),
                        std::fabs(ja[j * 3 + 2].as_number() - z)});
    }
    CHECK(worst < 0.03);  // metres: the same fit up to float rounding through SHAPify (the shape above) and the fit
    CHECK(fa.at("flags").dump() == fb.at("flags").dump());
  }
}

TEST_CASE("phd_fit calibrates the shape from a rest frame of a tilted camera", "[app]") {
  // The demo's calibration frame and frames 0-9 seen by the demo camera rolled 25 degrees
  // about its optical axis (a tilted phone): SHAPify's own roll moves a few degrees, so the
  // frame is fitted again in the camera rolled upright, and that fit is kept.
  const json::Value cam = json::Value::parse(nn::read_file(kDemo + "/camera.json"));
  const double cx = cam.at("cx").as_number(), cy = cam.at("cy").as_number(), a = 25 * M_PI / 180;
  const auto roll = [&](std::vector<double>& k) {
    for (size_t j = 0; j < k.size(); j += 3) {
      const double x = k[j] - cx, y = k[j + 1] - cy;
      k[j] = cx + std::cos(a) * x - std::sin(a) * y, k[j + 1] = cy + std::sin(a) * x + std::cos(a) * y;
    }
  };
  const std::string d = spoiled_demo_frames("tilted", 10, [&](int, std::vector<double>& k) { roll(k); });
  std::vector<std::string> args = base_args("tilted", d);
  set_arg(args, "--calibration", spoiled_demo_calibration("tilted", roll));
  REQUIRE(app::fit_app(args, true).code == 0);
  REQUIRE(app::fit_app(base_args("upright_cal", spoiled_demo_frames("upright_cal", 10, [](int, std::vector<double>&) {})), true).code == 0);
  const json::Value t = json::Value::parse(nn::read_file(kRoot + "/tilted_out/results.json")).at("subject");
  const json::Value u = json::Value::parse(nn::read_file(kRoot + "/upright_cal_out/results.json")).at("subject");
  CHECK_FALSE(t.at("calibration").at("poor").as_bool());
  CHECK(t.at("calibration").at("rolled_deg").as_number() == Approx(-25).margin(5));  // the demo frame's own torso slants 3 degrees
  CHECK(u.at("calibration").at("rolled_deg").as_number() == 0);
  // As well fitted as the upright frame (2.4 against 2.6 px; without the rolled fit 4.6).
  CHECK(t.at("calibration").at("reprojection_px").as_number() < 1.2 * u.at("calibration").at("reprojection_px").as_number());
  for (size_t c = 0; c < 4; ++c)  // the leading shape components as from the upright frame
    CHECK(t.at("beta")[c].as_number() == Approx(u.at("beta")[c].as_number()).margin(0.3));
}
