// phd_eval --real (tools/app/real_app.h) on the shipped real example (examples/pose2sim_cam01,
// 12 frames of a real lab recording): every frame scored against its pseudo-truth, and the
// same folder with its camera as a Pose2Sim Calib.toml of several cameras one folder up.
#include <catch2/catch.hpp>

#include <cstdio>
#include <string>

#include "nn/io/io.h"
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
