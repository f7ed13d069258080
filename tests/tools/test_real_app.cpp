// phd_eval --real (tools/app/real_app.h) on the shipped real example (examples/pose2sim_cam01,
// 12 frames of a real lab recording): every frame scored against its pseudo-truth, and the
// same folder with its camera as a Pose2Sim Calib.toml of several cameras one folder up.
#include <catch2/catch.hpp>

#include <cmath>
#include <cstdio>
#include <string>

#include "nn/io/io.h"
#include "nn/io/json.h"
#include "nn/io/staged.h"
#include "phd/data/keypoints_io.h"
#include "tools/app/real_app.h"

namespace {

const std::string kRoot = "build/test_real_app";
const std::string kExample = "examples/pose2sim_cam01";

// The first data row of the report's first table: "| name | frames scored | ...".
std::string report_row(const std::string& report, const std::string& name) {
  const size_t at = report.find("| " + name + " |");
  REQUIRE(at != std::string::npos);
  return report.substr(at, report.find('\n', at) - at);
}

}  // namespace

TEST_CASE("phd_eval --real scores the shipped example, its camera from camera.json or a Calib.toml above it", "[app][real]") {
  nn::remove_tree(kRoot);
  // A trial folder as Pose2Sim lays it out: the calibration of every camera beside cam01/.
  const std::string trial = kRoot + "/trial", cam = trial + "/cam01";
  nn::make_dirs(cam);
  for (const char* f : {"keypoints_body25b", "calibration_body25b.json", "subject.json", "truth_markers_camera.json"}) {
    const std::string from = nn::resource_path(kExample + "/" + f);
    REQUIRE(nn::file_exists(from));
    if (nn::is_dir(from)) {
      nn::make_dirs(cam + "/" + f);
      for (const std::string& n : nn::list_dir(from)) nn::write_file_atomic(cam + "/" + f + "/" + n, nn::read_file(from + "/" + n));
    } else {
      nn::write_file_atomic(cam + "/" + f, nn::read_file(from));
    }
  }
  const smpl::Camera K = phd::read_camera(kExample + "/camera.json");
  auto table = [](const char* name, const smpl::Camera& c) {
    char m[256];
    std::snprintf(m, sizeof m, "matrix = [[%.17g, 0.0, %.17g], [0.0, %.17g, %.17g], [0.0, 0.0, 1.0]]\n", c.fx, c.cx, c.fy, c.cy);
    return "[" + std::string(name) + "]\nname = \"" + name + "\"\nsize = [" + std::to_string(c.width) + ".0, " + std::to_string(c.height) +
           ".0]\n" + m + "\n";
  };
  smpl::Camera other = K;
  other.fx = other.fy = 900;
  nn::write_file_atomic(trial + "/Calib_trial.toml", table("cam_02", other) + table("cam_01", K));
  app::RealEvalJob a;
  a.dirs = {nn::resource_path(kExample)};
  a.out = kRoot + "/from_json";
  a.fit_args = {"--iterations", "30"};
  app::RealEvalJob b = a;
  b.dirs = {cam};
  b.out = kRoot + "/from_toml";
  REQUIRE(app::run_real_eval(a) == 0);
  REQUIRE(app::run_real_eval(b) == 0);
  const std::string ra = report_row(nn::read_file(a.out + "/real_report.md"), "pose2sim_cam01");
  const std::string rb = report_row(nn::read_file(b.out + "/real_report.md"), "cam01");
  INFO(ra << "\n" << rb);
  CHECK(ra.find("| 12 / 12 |") != std::string::npos);  // every frame scored
  // The same camera (cam_01, the one named in the path) gives the same scores.
  CHECK(ra.substr(ra.find("| 12 / 12")) == rb.substr(rb.find("| 12 / 12")));
  // Neither camera.json nor a Calib*.toml: named.
  nn::make_dirs(kRoot + "/bare/keypoints");
  nn::write_file_atomic(kRoot + "/bare/truth_markers_camera.json", nn::read_file(cam + "/truth_markers_camera.json"));
  app::RealEvalJob c = a;
  c.dirs = {kRoot + "/bare"};
  CHECK_THROWS_WITH(app::run_real_eval(c), Catch::Contains("bare: no camera.json (nor a Calib*.toml"));
}

TEST_CASE("phd_eval --real says when the truth is short and gives no figures when nothing is scored", "[app][real]") {
  // The shipped example with its truth cut to 6 of 12 frames, and with every point absent.
  const std::string truth = nn::read_file(nn::resource_path(kExample + "/truth_markers_camera.json"));
  auto copy_with_truth = [&](const std::string& dir, const std::string& truth_text) {
    nn::remove_tree(dir);
    nn::make_dirs(dir + "/keypoints_body25b");
    const std::string from = nn::resource_path(kExample);
    for (const std::string& n : nn::list_dir(from + "/keypoints_body25b"))
      nn::write_file_atomic(dir + "/keypoints_body25b/" + n, nn::read_file(from + "/keypoints_body25b/" + n));
    for (const char* f : {"camera.json", "calibration_body25b.json", "subject.json"})
      nn::write_file_atomic(dir + "/" + f, nn::read_file(from + "/" + f));
    nn::write_file_atomic(dir + "/truth_markers_camera.json", truth_text);
  };
  json::Value t = json::Value::parse(truth);
  json::Value first = json::Value::array(), empty = json::Value::array();
  for (size_t f = 0; f < t.at("frames").size(); ++f) {
    if (f < 6) first.push_back(t.at("frames")[f]);
    empty.push_back(json::Value::object());
  }
  json::Value shorter = t, none = t;
  shorter.set("frames", first);
  none.set("frames", empty);
  copy_with_truth(kRoot + "/short", shorter.dump());
  copy_with_truth(kRoot + "/none", none.dump());
  app::RealEvalJob job;
  job.dirs = {kRoot + "/short", kRoot + "/none"};
  job.out = kRoot + "/short_out";
  job.fit_args = {"--iterations", "5"};
  REQUIRE(app::run_real_eval(job) == 0);
  const std::string report = nn::read_file(job.out + "/real_report.md");
  INFO(report);
  CHECK(report_row(report, "short").find("| 6 / 12 |") != std::string::npos);  // was "6 / 6"
  CHECK(report.find("short/truth_markers_camera.json has 6 frames, the keypoints 12") != std::string::npos);
  // Nothing scored: no row of zeros that reads as a perfect fit.
  const std::string none_row = report_row(report, "none");
  CHECK(none_row.find("| none | 0 / 12 |") == 0);
  CHECK(none_row.find("| n/a | n/a | n/a | n/a | n/a | n/a | n/a |") != std::string::npos);
  CHECK(report.find("none: no frame scored") != std::string::npos);
}

TEST_CASE("phd_eval --real can leave the focal length and the rest-pose frame to phd_fit", "[app][real]") {
  // The shipped example as a user without a calibration runs it: the image size only (the
  // assumed focal length) and --calibration auto (a frame of the video, not the folder's
  // calibration_body25b.json).
  app::RealEvalJob job;
  job.dirs = {nn::resource_path(kExample)};
  job.out = kRoot + "/automatic";
  job.fit_args = {"--iterations", "5"};
  job.assumed_focal = true;
  job.calibration = "auto";
  REQUIRE(app::run_real_eval(job) == 0);
  const json::Value r = json::Value::parse(nn::read_file(job.out + "/real/pose2sim_cam01/results.json"));
  const json::Value& cam = r.at("settings").at("camera");
  CHECK(cam.at("focal_assumed").as_bool());
  const smpl::Camera K = phd::read_camera(kExample + "/camera.json");
  CHECK(cam.at("width").as_number() == K.width);
  CHECK(cam.at("fx").as_number() == Approx(0.75 * std::hypot(K.width, K.height)).epsilon(1e-3));
  const std::string source = r.at("subject").at("source").as_string();
  INFO(source);
  CHECK(source.find("keypoints_body25b/") != std::string::npos);
  CHECK(source.find("calibration_body25b.json") == std::string::npos);
}
