// phd_fit on bad input (a table of cases): each gets a one-line message naming the file
// and the problem and a non-zero exit, or for a bad frame a warning; no case crashes or
// leaves a results file behind. And one good run on two demo frames.
#include <catch2/catch.hpp>

#include <cstdio>
#include <string>
#include <vector>

#include "nn/io/io.h"
#include "nn/io/npz.h"
#include "tests/test_util.h"
#include "tools/app/cli.h"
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
  cases.push_back(
      {"malformed JSON", base_args("malformed", frames_dir("malformed", "{\"keypoints\": [1, 2,")), 1, {"000001.json", "JSON"}});
  {
    std::string ten = "[{\"keypoints\": [";
    for (int i = 0; i < 30; ++i) ten += std::to_string(i + 1) + (i + 1 < 30 ? "," : "");
    ten += "]}]";
    cases.push_back({"wrong number of points", base_args("count", frames_dir("count", ten)), 1, {"000001.json", "30 numbers"}});
  }
  {
    std::string text = nn::read_file(demo_frame(1));
    const size_t p = text.find('[', text.find("keypoints"));
    text = text.substr(0, p + 1) + "NaN" + text.substr(text.find(',', p));
    cases.push_back({"NaN coordinate", base_args("nan", frames_dir("nan", text)), 1, {"000001.json", "non-finite"}});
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
