// Keypoint, camera and subject files: round trips, format detection, and one row per
// kind of bad input, each with the message it must give.
#include <catch2/catch.hpp>

#include <cmath>

#include "nn/io/io.h"
#include "phd/data/keypoints_io.h"

using namespace phd;

namespace {
std::string write(const std::string& name, const std::string& text) {
  nn::make_dirs("build/test_kp");
  const std::string p = "build/test_kp/" + name;
  nn::write_file_atomic(p, text);
  return p;
}
std::string coco_person(double score, double x0, int count = 17) {
  std::string s = "{\"keypoints\": [";
  for (int i = 0; i < count; ++i) s += (i ? ", " : "") + std::to_string(x0 + i) + ", " + std::to_string(2 * i) + ", 0.9";
  return s + "], \"bbox\": [1, 2, 30, 40], \"score\": " + std::to_string(score) + "}";
}
}  // namespace

TEST_CASE("COCO and OpenPose keypoints round-trip and are told apart by content", "[io][keypoints]") {
  float kp[51], bbox[4] = {10, 20, 300, 400};
  for (int i = 0; i < 51; ++i) kp[i] = i % 3 == 2 ? 0.5f : float(i) * 1.5f;
  nn::make_dirs("build/test_kp/seq");
  write_coco_keypoints("build/test_kp/seq/frame_0001.json", kp, bbox, 0.8f);
  write_coco_keypoints("build/test_kp/seq/frame_0000.json", kp, bbox, 0.7f);
  const std::vector<Keypoints2D> seq = read_keypoints("build/test_kp/seq");
  REQUIRE(seq.size() == 2);
  CHECK(seq[0].score == Approx(0.7f));  // sorted by name
  CHECK(seq[1].format == KeypointFormat::Coco17);
  for (int i = 0; i < 51; ++i) CHECK(seq[1].coco[i] == kp[i]);
  CHECK(seq[1].has_bbox);
  float op[75];
  for (int i = 0; i < 75; ++i) op[i] = i % 3 == 2 ? 1.0f : float(i);
  write_openpose_keypoints("build/test_kp/op.json", op);
  const Keypoints2D o = read_keypoints_file("build/test_kp/op.json");
  CHECK(o.format == KeypointFormat::Body25);
  CHECK(o.coco[3 * 5] == op[3 * 5]);      // left shoulder = BODY_25 5
  CHECK(o.coco[3 * 6] == op[3 * 2]);      // right shoulder = BODY_25 2
  CHECK(o.coco[3 * 15] == op[3 * 14]);    // left ankle = BODY_25 14
  // Several people: the highest score wins.
  const Keypoints2D m = read_keypoints_file(write("multi.json", "[" + coco_person(0.3, 0) + ", " + coco_person(0.9, 100) + "]"));
  CHECK(m.people == 2);
  CHECK(m.coco[0] == 100.0f);
}

TEST_CASE("bad keypoint, camera and subject files give one clear message each", "[io][keypoints]") {
  struct Row {
    const char* name;
    std::string text;
    const char* expect;
  };
  const Row keypoint_rows[] = {
      {"malformed.json", "[{\"keypoints\": [1, 2,", "malformed JSON"},
      {"count.json", "[" + coco_person(1, 0, 16) + "]", "has 48 numbers, expected 51"},
      {"nan.json", "[{\"keypoints\": [NaN" + std::string(50 * 3, ' ').replace(0, 0, "") + "]}]", "expected"},
      {"nan2.json", "[" + coco_person(1, 0).replace(coco_person(1, 0).find("0.000000"), 8, "NaN") + "]", "non-finite coordinate (NaN)"},
      {"inf.json", "[" + coco_person(1, 0).replace(coco_person(1, 0).find("0.9"), 3, "Infinity") + "]", "non-finite score"},
      {"neg.json", "[" + coco_person(1, 0).replace(coco_person(1, 0).find("0.9"), 3, "-0.5") + "]", "negative score"},
      {"empty.json", "[]", "no person"},
      {"nokey.json", "[{\"points\": []}]", "has no \"keypoints\""},
      {"number.json", "42", "neither a COCO keypoint list nor an OpenPose file"},
      {"nopeople.json", "{\"people\": []}", "no person"},
  };
  for (const Row& r : keypoint_rows) {
    const std::string p = write(r.name, r.text);
    INFO(r.name);
    CHECK_THROWS_WITH(read_keypoints_file(p), Catch::Contains(p) && Catch::Contains(r.expect));
  }
  CHECK_THROWS_WITH(read_keypoints_file("build/test_kp/absent.json"), Catch::Contains("absent.json: cannot open"));
  const Row camera_rows[] = {
      {"cam_zero.json", "{\"width\": 100, \"height\": 100, \"focal\": 0}", "must be positive"},
      {"cam_neg.json", "{\"width\": 100, \"height\": 100, \"fx\": -5}", "must be positive"},
      {"cam_size.json", "{\"height\": 100, \"fx\": 5}", "missing \"width\""},
      {"cam_frac.json", "{\"width\": 10.5, \"height\": 100, \"fx\": 5}", "whole numbers"},
  };
  for (const Row& r : camera_rows) {
    const std::string p = write(r.name, r.text);
    INFO(r.name);
    CHECK_THROWS_WITH(read_camera(p), Catch::Contains(p) && Catch::Contains(r.expect));
  }
  CHECK_THROWS_WITH(read_subject(write("subj.json", "{\"height\": -1.7}")), Catch::Contains("\"height\" must be in metres"));
  CHECK_THROWS_WITH(read_subject(write("subj2.json", "{\"weight\": 7000}")), Catch::Contains("\"weight\" must be in kilograms"));
}

TEST_CASE("camera and subject files round-trip with defaults", "[io][keypoints]") {
  smpl::Camera K;
  K.width = 1440;
  K.height = 1920;
  K.fx = 1500;
  K.fy = 1510;
  K.cx = 700;
  K.cy = 950;
  write_camera("build/test_kp/cam.json", K);
  const smpl::Camera R = read_camera("build/test_kp/cam.json");
  CHECK(R.fx == 1500);
  CHECK(R.fy == 1510);
  CHECK(R.cy == 950);
  const smpl::Camera D = read_camera(write("cam_focal.json", "{\"width\": 1920, \"height\": 1080, \"focal\": 1450}"));
  CHECK(D.fy == 1450);
  CHECK(D.cx == Approx(959.5));
  write_subject("build/test_kp/s.json", Subject{1.81, std::nan("")});
  const Subject s = read_subject("build/test_kp/s.json");
  CHECK(s.height == 1.81);
  CHECK(std::isnan(s.weight));
}
