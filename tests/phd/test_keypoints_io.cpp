// Keypoint, camera and subject files: every detector layout read into COCO-17 (one row per
// format), BODY_25 told from BODY_25B by geometry, frames without a person, subject
// tracking, round trips, and one row per kind of bad input with the message it must give.
#include <catch2/catch.hpp>

#include <cmath>
#include <functional>

#include "nn/io/io.h"
#include "nn/io/npz.h"
#include "nn/io/staged.h"
#include "phd/data/keypoints_io.h"
#include "phd/data/track.h"
#include "tests/test_util.h"

using namespace phd;

namespace {
std::string write(const std::string& name, const std::string& text) {
  nn::make_dirs("build/test_kp");
  const std::string p = "build/test_kp/" + name;
  nn::make_parent_dirs(p);
  nn::write_file_atomic(p, text);
  return p;
}
std::string coco_person(double score, double x0, int count = 17) {
  std::string s = "{\"keypoints\": [";
  for (int i = 0; i < count; ++i) s += (i ? ", " : "") + std::to_string(x0 + i) + ", " + std::to_string(2 * i) + ", 0.9";
  return s + "], \"bbox\": [1, 2, 30, 40], \"score\": " + std::to_string(score) + "}";
}

// An upright person facing the camera, COCO-17 pixels (x, y, confidence), shifted by dx.
struct Body {
  float coco[51];
  float feet[18];  // LBigToe, LSmallToe, LHeel, RBigToe, RSmallToe, RHeel
  explicit Body(float dx = 0, float scale = 1) {
    const float xy[17][2] = {{500, 200}, {510, 190}, {490, 190}, {522, 195}, {478, 195}, {560, 260}, {440, 260}, {575, 360}, {425, 360},
                             {580, 450}, {420, 450}, {540, 460}, {460, 460}, {545, 620}, {455, 620}, {548, 780}, {452, 780}};
    for (int k = 0; k < 17; ++k)
      coco[3 * k] = dx + 500 + scale * (xy[k][0] - 500), coco[3 * k + 1] = 500 + scale * (xy[k][1] - 500), coco[3 * k + 2] = 0.9f;
    const float f[6][2] = {{560, 800}, {570, 798}, {545, 790}, {440, 800}, {430, 798}, {455, 790}};
    for (int k = 0; k < 6; ++k)
      feet[3 * k] = dx + 500 + scale * (f[k][0] - 500), feet[3 * k + 1] = 500 + scale * (f[k][1] - 500), feet[3 * k + 2] = 0.8f;
  }
  const float* c(int k) const { return coco + 3 * k; }
};

// Points [x, y, c] of n keypoints, each the COCO point coco_of[i] (or a foot, or a midpoint).
std::string xyc_list(const std::vector<std::array<float, 3>>& pts) {
  std::string s;
  for (size_t i = 0; i < pts.size(); ++i)
    for (int d = 0; d < 3; ++d) s += (s.empty() ? "" : ", ") + std::to_string(pts[i][size_t(d)]);
  return "[" + s + "]";
}
std::array<float, 3> P(const float* p) { return {p[0], p[1], p[2]}; }
std::array<float, 3> mid(const float* a, const float* b) { return {0.5f * (a[0] + b[0]), 0.5f * (a[1] + b[1]), std::min(a[2], b[2])}; }

std::string body25(const Body& b) {
  const int coco_of[25] = {0, -1, 6, 8, 10, 5, 7, 9, -2, 12, 14, 16, 11, 13, 15, 2, 1, 4, 3, -3, -3, -3, -3, -3, -3};
  std::vector<std::array<float, 3>> v;
  for (int i = 0; i < 25; ++i) {
    if (coco_of[i] >= 0)
      v.push_back(P(b.c(coco_of[i])));
    else if (coco_of[i] == -1)
      v.push_back(mid(b.c(5), b.c(6)));
    else if (coco_of[i] == -2)
      v.push_back(mid(b.c(11), b.c(12)));
    else
      v.push_back(P(b.feet + 3 * (i - 19)));
  }
  return xyc_list(v);
}
std::string body25b(const Body& b) {
  std::vector<std::array<float, 3>> v;
  for (int i = 0; i < 17; ++i) v.push_back(P(b.c(i)));
  v.push_back(mid(b.c(5), b.c(6)));
  v.push_back({b.c(0)[0], b.c(0)[1] - 40, 0.9f});
  for (int i = 0; i < 6; ++i) v.push_back(P(b.feet + 3 * i));
  return xyc_list(v);
}
std::vector<std::array<float, 3>> coco18_points(const Body& b) {
  const int coco_of[18] = {0, -1, 6, 8, 10, 5, 7, 9, 12, 14, 16, 11, 13, 15, 2, 1, 4, 3};
  std::vector<std::array<float, 3>> v;
  for (int i = 0; i < 18; ++i) v.push_back(coco_of[i] >= 0 ? P(b.c(coco_of[i])) : mid(b.c(5), b.c(6)));
  return v;
}
std::string coco18(const Body& b) { return xyc_list(coco18_points(b)); }
std::vector<std::array<float, 3>> halpe26_points(const Body& b) {
  std::vector<std::array<float, 3>> v;
  for (int i = 0; i < 17; ++i) v.push_back(P(b.c(i)));
  v.push_back({b.c(0)[0], b.c(0)[1] - 40, 0.9f});
  v.push_back(mid(b.c(5), b.c(6)));
  v.push_back(mid(b.c(11), b.c(12)));
  const int foot[6] = {0, 3, 1, 4, 2, 5};  // LBigToe, RBigToe, LSmallToe, RSmallToe, LHeel, RHeel
  for (int i : foot) v.push_back(P(b.feet + 3 * i));
  return v;
}
std::string halpe26(const Body& b) { return xyc_list(halpe26_points(b)); }
// The whole-body layouts: the body and feet, then face and hands (points far from the body,
// some unseen, so that reading one as a body point would show).
std::vector<std::array<float, 3>> face_and_hands(int count) {
  std::vector<std::array<float, 3>> v;
  for (int i = 0; i < count; ++i) v.push_back({3000.f + float(i), 3000.f, i % 3 == 0 ? 0.f : 0.7f});
  return v;
}
std::vector<std::array<float, 3>> wholebody133_points(const Body& b) {
  std::vector<std::array<float, 3>> v;
  for (int i = 0; i < 17; ++i) v.push_back(P(b.c(i)));
  for (int i = 0; i < 6; ++i) v.push_back(P(b.feet + 3 * i));  // LBigToe, LSmallToe, LHeel, RBigToe, RSmallToe, RHeel
  for (const auto& p : face_and_hands(68 + 42)) v.push_back(p);
  return v;
}
std::string wholebody133(const Body& b) { return xyc_list(wholebody133_points(b)); }
// DWPose / rtmlib to_openpose: COCO-18 (a neck added), then wholebody133's feet, face, hands.
std::string openpose134(const Body& b) {
  const std::vector<std::array<float, 3>> w = wholebody133_points(b);
  std::vector<std::array<float, 3>> v = coco18_points(b);
  v.insert(v.end(), w.begin() + 17, w.end());
  return xyc_list(v);
}
// Halpe-26, then face and hands.
std::string halpe136(const Body& b) {
  std::vector<std::array<float, 3>> v = halpe26_points(b);
  for (const auto& p : face_and_hands(68 + 42)) v.push_back(p);
  return xyc_list(v);
}
// mmpose >= 1.0 with a wholebody model (RTMW, DWPose): [x, y] pairs and keypoint_scores.
std::string mmpose1_wholebody(const Body& b) {
  std::string kp, sc;
  const std::vector<std::array<float, 3>> v = wholebody133_points(b);
  for (size_t k = 0; k < v.size(); ++k) {
    kp += (k ? ", " : "") + std::string("[") + std::to_string(v[k][0]) + ", " + std::to_string(v[k][1]) + "]";
    sc += (k ? ", " : "") + std::to_string(v[k][2]);
  }
  return "{\"meta_info\": {\"dataset_name\": \"coco_wholebody\"}, \"instance_info\": [{\"keypoints\": [" + kp +
         "], \"keypoint_scores\": [" + sc + "], \"bbox\": [[400, 150, 600, 800]], \"bbox_score\": 0.97}]}";
}
// AlphaPose's results with the halpe136 model: "box" x, y, w, h, "idx", a score near 3.
std::string alphapose136(const Body& b) {
  return "[{\"image_id\": \"0.jpg\", \"category_id\": 1, \"keypoints\": " + halpe136(b) +
         ", \"score\": 2.9, \"box\": [400, 150, 200, 650], \"idx\": 1}, {\"image_id\": \"1.jpg\", \"category_id\": 1, "
         "\"keypoints\": " +
         halpe136(b) + ", \"score\": 2.8, \"box\": [400, 150, 200, 650], \"idx\": 1}]";
}
// A flat [x, y, c, x, y, c, ...] list text as rows [[x, y, c], ...].
std::string rows_of(const std::string& flat) {
  std::string out = "[[";
  int commas = 0;
  for (char c : flat.substr(1, flat.size() - 2)) out += c == ',' && ++commas % 3 == 0 ? std::string("], [") : std::string(1, c);
  return out + "]]";
}
std::string coco17(const Body& b) {
  std::vector<std::array<float, 3>> v;
  for (int i = 0; i < 17; ++i) v.push_back(P(b.c(i)));
  return xyc_list(v);
}
std::string openpose(const std::vector<std::string>& people) {
  std::string s = "{\"version\": 1.3, \"people\": [";
  for (size_t i = 0; i < people.size(); ++i) s += (i ? ", " : "") + std::string("{\"pose_keypoints_2d\": ") + people[i] + "}";
  return s + "]}";
}
// mmpose >= 1.0: the demo's {"meta_info", "instance_info"}, or (bare) MMPoseInferencer's
// pred_out_dir files: a list of instances per image, [{"frame_id", "instances"}] per video.
std::string mmpose1(const Body& b, bool video, bool bare = false) {
  std::string kp, sc;
  for (int k = 0; k < 17; ++k) {
    kp += (k ? ", " : "") + std::string("[") + std::to_string(b.c(k)[0]) + ", " + std::to_string(b.c(k)[1]) + "]";
    sc += (k ? ", " : "") + std::to_string(b.c(k)[2]);
  }
  const std::string inst =
      "{\"keypoints\": [" + kp + "], \"keypoint_scores\": [" + sc + "], \"bbox\": [[400, 150, 600, 800]], \"bbox_score\": 0.97}";
  const std::string frames = "[{\"frame_id\": 2, \"instances\": [" + inst + "]}, {\"frame_id\": 1, \"instances\": [" + inst + "]}]";
  if (bare) return video ? frames : "[" + inst + "]";
  if (!video) return "{\"meta_info\": {\"dataset_name\": \"coco\"}, \"instance_info\": [" + inst + "]}";
  return "{\"meta_info\": {}, \"instance_info\": " + frames + "}";
}
std::string coco_results(const Body& b) {
  const std::string k = coco17(b);
  return "[{\"image_id\": \"img10.jpg\", \"category_id\": 1, \"keypoints\": " + k +
         ", \"score\": 0.9}, {\"image_id\": \"img9.jpg\", \"category_id\": 1, \"keypoints\": " + k +
         ", \"score\": 0.8}, {\"image_id\": \"img9.jpg\", \"category_id\": 1, \"keypoints\": " + k + ", \"score\": 0.95}]";
}

void check_coco(const Keypoints2D& k, const Body& b) {
  for (int i = 0; i < 51; ++i) {
    INFO("value " << i);
    CHECK(k.coco[i] == Approx(b.coco[i]).margin(1e-3));
  }
}
}  // namespace

TEST_CASE("every detector layout is read into COCO-17, by content", "[io][keypoints]") {
  const Body b;
  struct Row {
    const char* name;
    std::string text;
    KeypointFormat format;
    size_t frames;
    bool feet;
    bool head_top = false;  // BODY_25B's HeadTop, Halpe's Head
  };
  const Row rows[] = {
      {"coco17.json", "[{\"keypoints\": " + coco17(b) + ", \"score\": 0.9}]", KeypointFormat::Coco17, 1, false},
      {"coco17_one.json", "{\"keypoints\": " + coco17(b) + "}", KeypointFormat::Coco17, 1, false},
      {"body25.json", openpose({body25(b)}), KeypointFormat::Body25, 1, true},
      {"body25b.json", openpose({body25b(b)}), KeypointFormat::Body25B, 1, true, true},
      {"coco18.json", openpose({coco18(b)}), KeypointFormat::Coco18, 1, false},
      {"halpe26.json", "[{\"image_id\": \"a.jpg\", \"keypoints\": " + halpe26(b) + ", \"score\": 2.5}]", KeypointFormat::Halpe26, 1, true,
       true},
      {"mmpose1.json", mmpose1(b, false), KeypointFormat::Coco17, 1, false},
      {"mmpose1_video.json", mmpose1(b, true), KeypointFormat::Coco17, 2, false},
      {"mmpose1_inferencer.json", mmpose1(b, false, true), KeypointFormat::Coco17, 1, false},
      {"mmpose1_inferencer_video.json", mmpose1(b, true, true), KeypointFormat::Coco17, 2, false},
      {"results.json", coco_results(b), KeypointFormat::Coco17, 2, false},
      {"wholebody133_mmpose1.json", mmpose1_wholebody(b), KeypointFormat::WholeBody133, 1, true},
      {"wholebody133_mmpose0.json", "[{\"keypoints\": " + wholebody133(b) + ", \"bbox\": [400, 150, 200, 650], \"score\": 0.9}]",
       KeypointFormat::WholeBody133, 1, true},
      {"wholebody133_results.json",
       "[{\"image_id\": 3, \"keypoints\": " + wholebody133(b) + ", \"score\": 0.9}, {\"image_id\": 4, \"keypoints\": " + wholebody133(b) +
           ", \"score\": 0.9}]",
       KeypointFormat::WholeBody133, 2, true},
      {"wholebody133_openpose.json", openpose({wholebody133(b)}), KeypointFormat::WholeBody133, 1, true},
      // OpenPose's layout as [x, y, c] rows (a script's np.tolist() of a [25, 3] array).
      {"body25_rows.json", openpose({rows_of(body25(b))}), KeypointFormat::Body25, 1, true},
      {"halpe136_alphapose.json", alphapose136(b), KeypointFormat::Halpe136, 2, true, true},
      {"openpose134.json", "[{\"keypoints\": " + openpose134(b) + ", \"score\": 0.9}]", KeypointFormat::OpenPose134, 1, true},
      {"halpe136_one.json", "{\"keypoints\": " + halpe136(b) + "}", KeypointFormat::Halpe136, 1, true, true},
      {"alphapose_open.json", "{\"10.jpg\": " + openpose({coco18(b)}) + ", \"9.jpg\": " + openpose({coco18(b)}) + "}",
       KeypointFormat::Coco18, 2, false},
  };
  for (const Row& r : rows) {
    INFO(r.name);
    const KeypointSequence s = read_keypoint_sequence(write(r.name, r.text));
    CHECK(s.format == r.format);
    REQUIRE(s.frames.size() == r.frames);
    for (const Keypoints2D& k : s.frames) {
      check_coco(k, b);
      for (int i = 0; i < 6; ++i) CHECK(k.feet[3 * i + 2] == (r.feet ? Approx(0.8f) : Approx(0.f)));
      // Each foot point where the body model's keypoints are (smpl::kExtraNames[5..10]): left
      // big toe, small toe, heel, then the right ones; the left foot on the left ankle's side.
      if (r.feet)
        for (int i = 0; i < 18; ++i) {
          INFO("foot value " << i);
          CHECK(k.feet[i] == Approx(b.feet[i]).margin(1e-3));
        }
      if (r.feet) CHECK((k.feet[0] - k.coco[3 * 16]) * (k.coco[3 * 15] - k.coco[3 * 16]) > 0);
      // The top of the head, 40 px above the nose in these bodies, where the layout has one.
      CHECK(k.head_top[2] == (r.head_top ? Approx(0.9f) : Approx(0.f)));
      if (r.head_top) CHECK(k.head_top[0] == Approx(b.c(0)[0]).margin(1e-3));
      if (r.head_top) CHECK(k.head_top[1] == Approx(b.c(0)[1] - 40).margin(1e-3));
    }
  }
  // Many images in one file: frames by image name (natural order), the best person of each.
  const KeypointSequence res = read_keypoint_sequence("build/test_kp/results.json");
  CHECK(res.frames[0].image == "img9");
  CHECK(res.frames[1].image == "img10");
  CHECK(res.frames[0].people.size() == 2);
  CHECK(res.frames[0].score == Approx(0.95f));
  const KeypointSequence vid = read_keypoint_sequence("build/test_kp/mmpose1_video.json");
  CHECK(vid.frames[0].image == "1");
  CHECK(vid.frames[0].bbox[2] == Approx(200));  // corners -> x, y, w, h
  // MMPoseInferencer's files: the same corners, the same frames.
  for (const char* name : {"build/test_kp/mmpose1_inferencer.json", "build/test_kp/mmpose1_inferencer_video.json"}) {
    INFO(name);
    const KeypointSequence inf = read_keypoint_sequence(name);
    CHECK(inf.frames[0].has_bbox);
    CHECK(inf.frames[0].bbox[2] == Approx(200));
    CHECK(inf.frames[0].bbox[3] == Approx(650));
  }
  CHECK(read_keypoint_sequence("build/test_kp/mmpose1_inferencer_video.json").frames[0].image == "1");
  // AlphaPose --format open's one file: the images in natural order, an empty one a frame with nobody.
  CHECK(read_keypoint_sequence("build/test_kp/alphapose_open.json").frames[0].image == "9");
  const KeypointSequence op = read_keypoint_sequence(
      write("alphapose_open3.json", "{\"b10.jpg\": " + openpose({coco18(b)}) + ", \"b9.jpg\": " + openpose({}) + "}"));
  REQUIRE(op.frames.size() == 2);
  CHECK(op.frames[0].image == "b9");
  CHECK(op.frames[0].people.empty());
  CHECK(op.frames[1].source == "build/test_kp/alphapose_open3.json#b10");
  // mmpose 0.x's pose results with mmdet's boxes: [x0, y0, x1, y1, score], read as corners,
  // the score the person's; a fifth number after a box whose corners are not ordered
  // (x, y, w, h, score) leaves it x, y, w, h.
  const Keypoints2D five =
      read_keypoints_file(write("bbox5.json", "[{\"keypoints\": " + coco17(b) + ", \"bbox\": [400, 150, 600, 800, 0.93]}]"));
  REQUIRE(five.has_bbox);
  CHECK(five.bbox[0] == Approx(400));
  CHECK(five.bbox[2] == Approx(200));
  CHECK(five.bbox[3] == Approx(650));
  CHECK(five.score == Approx(0.93));
  const Keypoints2D xywh = read_keypoints_file(
      write("bbox5b.json", "[{\"keypoints\": " + coco17(b) + ", \"bbox\": [400, 150, 200, 100, 0.93], \"score\": 0.5}]"));
  CHECK(xywh.bbox[2] == Approx(200));
  CHECK(xywh.bbox[3] == Approx(100));
  CHECK(xywh.score == Approx(0.5));
  // AlphaPose's "box" (x, y, w, h) is the detector's box.
  const KeypointSequence ap = read_keypoint_sequence("build/test_kp/halpe136_alphapose.json");
  CHECK(ap.frames[0].has_bbox);
  CHECK(ap.frames[0].people[0].detector_bbox);
  CHECK(ap.frames[0].bbox[1] == Approx(150));
  CHECK(ap.frames[0].bbox[3] == Approx(650));
  // Nested [x, y, score] without "keypoint_scores": the third number is the confidence (a
  // point not found, (0, 0) with 0, stays unseen rather than a confident point at the corner).
  std::string triplets;
  for (int k = 0; k < 17; ++k)
    triplets += (k ? ", " : "") + std::string("[") + std::to_string(k == 13 ? 0.f : b.c(k)[0]) + ", " +
                std::to_string(k == 13 ? 0.f : b.c(k)[1]) + ", " + (k == 13 ? "0" : "0.9") + "]";
  const Keypoints2D tri = read_keypoints_file(write("triplets.json", "[{\"keypoints\": [" + triplets + "]}]"));
  CHECK(tri.coco[3 * 0 + 2] == Approx(0.9f));
  CHECK(tri.coco[3 * 13 + 2] == 0.f);
  CHECK(tri.bbox[0] == Approx(b.c(10)[0]));
  // The format can be forced; a count that does not fit it is an error naming the file.
  CHECK(read_keypoint_sequence("build/test_kp/body25.json", KeypointFormat::Body25B).format == KeypointFormat::Body25B);
  CHECK_THROWS_WITH(read_keypoint_sequence("build/test_kp/coco18.json", KeypointFormat::Body25),
                    Catch::Contains("coco18.json") &&
                        Catch::Contains("needs 25 keypoints (75 numbers) per person; this file's have 18, which is coco18"));
  CHECK(parse_format("body25b") == KeypointFormat::Body25B);
  CHECK_THROWS_WITH(parse_format("body21"),
                    Catch::Contains("auto, coco17, body25, body25b, coco18, halpe26, wholebody133, halpe136, openpose134"));
  CHECK(parse_format("wholebody133") == KeypointFormat::WholeBody133);
  CHECK(parse_format("halpe136") == KeypointFormat::Halpe136);
  CHECK(read_keypoint_sequence("build/test_kp/halpe136_one.json", KeypointFormat::Halpe136).format == KeypointFormat::Halpe136);
  CHECK_THROWS_WITH(
      read_keypoint_sequence("build/test_kp/halpe136_one.json", KeypointFormat::WholeBody133),
      Catch::Contains("needs 133 keypoints (399 numbers) per person; this file's have 136, which is halpe136 (give auto or halpe136)"));
  // mmpose 1.x pairs count as keypoints too; 75 numbers name both OpenPose layouts.
  CHECK_THROWS_WITH(read_keypoint_sequence("build/test_kp/wholebody133_mmpose1.json", KeypointFormat::Halpe136),
                    Catch::Contains("this file's have 133, which is wholebody133"));
  CHECK_THROWS_WITH(read_keypoint_sequence("build/test_kp/body25.json", KeypointFormat::Coco17),
                    Catch::Contains("which is body25 or body25b"));
}

TEST_CASE("MediaPipe Pose (BlazePose 33) landmarks are read: JSON, and NumPy x, y, z, visibility, normalised", "[io][keypoints]") {
  const Body b;
  // The 33 landmarks: the COCO points at their places, the foot tips and heels at the toes'
  // and heels', the rest (eye corners, mouth, hands) far away so that reading one would show.
  const int coco_at[17] = {0, 2, 5, 7, 8, 11, 12, 13, 14, 15, 16, 23, 24, 25, 26, 27, 28};
  std::vector<std::array<float, 3>> v(33, std::array<float, 3>{3000.f, 3000.f, 0.7f});
  for (int k = 0; k < 17; ++k) v[size_t(coco_at[k])] = {b.c(k)[0], b.c(k)[1], b.c(k)[2]};
  const int foot_at[6] = {31, -1, 29, 32, -1, 30};  // big toe (the foot tip), no small toe, heel; left, right
  for (int i = 0; i < 6; ++i)
    if (foot_at[i] >= 0) v[size_t(foot_at[i])] = {b.feet[3 * i], b.feet[3 * i + 1], b.feet[3 * i + 2]};
  auto check = [&](const Keypoints2D& k, float tol) {
    for (int i = 0; i < 17; ++i)
      for (int d = 0; d < 2; ++d) CHECK(k.coco[3 * i + d] == Approx(b.c(i)[d]).margin(tol));
    for (int i = 0; i < 6; ++i) {
      INFO("foot point " << i);
      CHECK(k.feet[3 * i + 2] == (foot_at[i] >= 0 ? Approx(0.8f) : Approx(0.f)));
      if (foot_at[i] >= 0)
        for (int d = 0; d < 2; ++d) CHECK(k.feet[3 * i + d] == Approx(b.feet[3 * i + d]).margin(tol));
    }
  };
  const KeypointSequence js = read_keypoint_sequence(write("blazepose33.json", "[{\"keypoints\": " + xyc_list(v) + "}]"));
  CHECK(js.format == KeypointFormat::BlazePose33);
  CHECK_THAT(js.format_note, Catch::Contains("blazepose33"));
  REQUIRE(js.frames.size() == 1);
  check(js.frames[0], 1e-3f);
  CHECK(parse_format("blazepose33") == KeypointFormat::BlazePose33);
  // MediaPipe's own JSON: protobuf's {"landmark": [{x, y, z, visibility}]}, the Tasks API's
  // pose_landmarks (a list per person), normalised to the image.
  auto landmarks = [&](float dx) {
    std::string t = "[";
    for (size_t i = 0; i < v.size(); ++i)
      t += std::string(i ? ", " : "") + "{\"x\": " + std::to_string((v[i][0] + dx) / 1000) + ", \"y\": " + std::to_string(v[i][1] / 1000) +
           ", \"z\": -0.2, \"visibility\": " + std::to_string(v[i][2]) + "}";
    return t + "]";
  };
  for (const std::string& text :
       {"{\"landmark\": " + landmarks(0) + "}", "{\"pose_landmarks\": [" + landmarks(0) + ", " + landmarks(-300) + "]}"}) {
    INFO(text.substr(0, 20));
    std::vector<Keypoints2D> fr = read_keypoint_sequence(write("mediapipe.json", text)).frames;
    REQUIRE(fr.size() == 1);
    CHECK(fr[0].format == KeypointFormat::BlazePose33);
    CHECK(fr[0].people.size() == (text[2] == 'p' ? 2u : 1u));
    scale_coordinates(fr, 1000, 1000);
    fr[0].select(0);
    check(fr[0], 0.05f);
  }
  CHECK_THROWS_WITH(read_keypoint_sequence(write("mediapipe_bad.json", "{\"landmark\": [{\"y\": 0.5}]}")),
                    Catch::Contains("mediapipe_bad.json") && Catch::Contains("landmark 0 has no \"x\" and \"y\""));
  // As MediaPipe's landmarks come, saved whole: [frames, 33, 4] = x, y normalised to the image,
  // z (not read), visibility.
  const float W = 1000, H = 1000;
  std::vector<float> a;
  for (int f = 0; f < 2; ++f)
    for (const auto& p : v) a.insert(a.end(), {p[0] / W, p[1] / H, -0.3f, p[2]});
  nn::write_file_atomic("build/test_kp/mediapipe.npy", npz::write_npy(npz::Array::from_f32({2, 33, 4}, a)));
  KeypointSequence np = read_keypoint_sequence("build/test_kp/mediapipe.npy");
  CHECK(np.format == KeypointFormat::BlazePose33);
  REQUIRE(np.frames.size() == 2);
  CHECK(normalised_coordinates(np.frames));
  scale_coordinates(np.frames, W, H);
  check(np.frames[1], 0.05f);
  // Saved as x, y, z (without the visibility), z read as confidences would hide half the body: refused.
  std::vector<float> xyz;
  for (size_t i = 0; i < a.size(); i += 4) xyz.insert(xyz.end(), {a[i], a[i + 1], i % 8 == 0 ? -0.2f : 0.1f});
  nn::write_file_atomic("build/test_kp/mediapipe_xyz.npy", npz::write_npy(npz::Array::from_f32({2, 33, 3}, xyz)));
  CHECK_THROWS_WITH(read_keypoint_sequence("build/test_kp/mediapipe_xyz.npy"), Catch::Contains("MediaPipe's x, y, z"));
  // The same in JSON: a flat list (OpenPose's layout or COCO results') or [x, y, z] rows.
  std::vector<std::array<float, 3>> vz = v;
  for (size_t i = 0; i < vz.size(); ++i) vz[i][2] = i % 2 ? -0.15f : 0.05f;
  std::string flat = "[";
  for (size_t i = 0; i < vz.size(); ++i)
    flat += std::string(i ? ", " : "") + std::to_string(vz[i][0]) + ", " + std::to_string(vz[i][1]) + ", " + std::to_string(vz[i][2]);
  flat += "]";
  for (const std::string& text : {"{\"people\": [{\"pose_keypoints_2d\": " + flat + "}]}", "[{\"keypoints\": " + flat + "}]",
                                  "[{\"keypoints\": " + xyc_list(vz) + "}]"}) {
    INFO(text.substr(0, 30));
    CHECK_THROWS_WITH(read_keypoint_sequence(write("mediapipe_xyz.json", text)),
                      Catch::Contains("mediapipe_xyz.json") && Catch::Contains("MediaPipe's x, y, z"));
  }
  // A detector's -1 for points it did not find is no depth: 33 points with many -1 read.
  std::vector<std::array<float, 3>> vm = v;
  for (size_t i = 0; i < vm.size(); i += 2) vm[i] = {-1.f, -1.f, -1.f};
  CHECK(read_keypoint_sequence(write("blazepose33_missing.json", "[{\"keypoints\": " + xyc_list(vm) + "}]")).frames.size() == 1);
  // Four numbers per point are MediaPipe's only: another count is refused, naming the shape.
  nn::write_file_atomic("build/test_kp/four.npy", npz::write_npy(npz::Array::from_f32({1, 17, 4}, std::vector<float>(68, 0.5f))));
  CHECK_THROWS_WITH(read_keypoint_sequence("build/test_kp/four.npy"), Catch::Contains("(1, 17, 4)"));
}

TEST_CASE("BODY_25 and BODY_25B are told apart by geometry, per folder", "[io][keypoints]") {
  for (int variant = 0; variant < 2; ++variant) {
    const std::string dir = std::string("build/test_kp/op") + (variant ? "25b" : "25");
    for (int f = 0; f < 4; ++f) {
      const Body b(float(10 * f));
      write(dir.substr(14) + "/f" + std::to_string(f) + "_keypoints.json", openpose({variant ? body25b(b) : body25(b)}));
    }
    const KeypointSequence s = read_keypoint_sequence(dir);
    INFO(s.format_note);
    CHECK(s.format == (variant ? KeypointFormat::Body25B : KeypointFormat::Body25));
    CHECK(s.format_note.find("geometry") != std::string::npos);
    CHECK(s.frames[3].image == "f3");  // OpenPose's <image>_keypoints.json naming
    check_coco(s.frames[0], Body(0));
  }
  // A folder that mixes them is an error naming a file, never a silent misread.
  write("opmix/a.json", openpose({body25(Body())}));
  write("opmix/b.json", openpose({body25(Body(5))}));
  write("opmix/c.json", openpose({body25b(Body())}));
  CHECK_THROWS_WITH(read_keypoint_sequence("build/test_kp/opmix"),
                    Catch::Contains("looks like OpenPose") && Catch::Contains("--keypoint-format"));
  // Nothing to tell from (only a head seen: the nose and two points by it): an error asking for the format.
  std::string head = "[";
  for (int i = 0; i < 25; ++i) head += std::string(i ? ", " : "") + (i < 3 ? std::to_string(490 + 10 * i) + ", 200, 0.9" : "0, 0, 0");
  write("ophead/a.json", openpose({head + "]"}));
  CHECK_THROWS_WITH(read_keypoint_sequence("build/test_kp/ophead"), Catch::Contains("give --keypoint-format body25 or body25b"));
}

TEST_CASE("BODY_25 and BODY_25B are told apart in normalised coordinates and from the upper body alone", "[io][keypoints]") {
  // OpenPose points with the ones out of view at (0, 0, 0), optionally as shares of a
  // 1000 x 1000 image (as MediaPipe-style exporters write them).
  const auto file = [](std::string pts, const std::vector<int>& unseen, bool unit) {
    std::vector<double> v;
    for (size_t a = 1, b; a < pts.size(); a = b + 1) {
      b = pts.find_first_of(",]", a);
      v.push_back(std::stod(pts.substr(a, b - a)));
    }
    for (int i : unseen) v[size_t(3 * i)] = v[size_t(3 * i + 1)] = v[size_t(3 * i + 2)] = 0;
    std::vector<std::array<float, 3>> out;
    for (size_t i = 0; i < v.size(); i += 3)
      out.push_back({float(unit ? v[i] / 1000 : v[i]), float(unit ? v[i + 1] / 1000 : v[i + 1]), float(v[i + 2])});
    return openpose({xyc_list(out)});
  };
  const std::vector<int> legs25 = {8, 9, 10, 11, 12, 13, 14, 19, 20, 21, 22, 23, 24};  // mid-hip, legs, feet
  const std::vector<int> legs25b = {11, 12, 13, 14, 15, 16, 19, 20, 21, 22, 23, 24};   // hips, legs, feet
  struct Row {
    const char* dir;
    bool b;      // BODY_25B
    bool unit;   // normalised coordinates
    bool upper;  // legs out of the frame
  };
  const Row rows[] = {
      {"geo_25_px", false, false, false},       {"geo_25b_px", true, false, false},       {"geo_25_unit", false, true, false},
      {"geo_25b_unit", true, true, false},      {"geo_25_upper", false, false, true},     {"geo_25b_upper", true, false, true},
      {"geo_25_upper_unit", false, true, true}, {"geo_25b_upper_unit", true, true, true},
  };
  for (const Row& r : rows) {
    INFO(r.dir);
    for (int f = 0; f < 3; ++f) {
      const Body b(float(10 * f));
      write(std::string(r.dir) + "/f" + std::to_string(f) + ".json",
            file(r.b ? body25b(b) : body25(b), r.upper ? (r.b ? legs25b : legs25) : std::vector<int>{}, r.unit));
    }
    const KeypointSequence s = read_keypoint_sequence("build/test_kp/" + std::string(r.dir));
    INFO(s.format_note);
    CHECK(s.format == (r.b ? KeypointFormat::Body25B : KeypointFormat::Body25));
    CHECK(s.format_note.find("told from the geometry: 3 of 3 files") != std::string::npos);
    CHECK(s.frames[0].coco[5 * 3] == Approx(r.unit ? 0.56f : 560.f));  // the left shoulder, where it is
  }
  // An upper body whose neck and shoulders are not seen either (nose and eyes only, BODY_25B):
  // nothing tells, and the message says what to give.
  write("geo_face/f0.json",
        file(body25b(Body()), {3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24}, false));
  CHECK_THROWS_WITH(read_keypoint_sequence("build/test_kp/geo_face"), Catch::Contains("geo_face/f0.json") &&
                                                                          Catch::Contains("neck and shoulders") &&
                                                                          Catch::Contains("give --keypoint-format body25 or body25b"));
}

TEST_CASE("frames without a person are frames without candidates, not errors", "[io][keypoints]") {
  std::string zeros = "[";
  for (int i = 0; i < 25; ++i) zeros += std::string(i ? ", " : "") + "0, 0, 0";
  const char* cases[][2] = {{"none_openpose.json", "{\"version\": 1.3, \"people\": []}"},
                            {"none_pose2sim.json", "{\"version\": 1.3, \"people\": [{}]}"},
                            {"none_coco.json", "[]"},
                            {"none_empty_kp.json", "{\"people\": [{\"pose_keypoints_2d\": []}]}"},
                            {"none_null.json", "{\"version\": 1.3, \"people\": [null]}"},
                            {"none_null_kp.json", "{\"people\": [{\"pose_keypoints_2d\": null}]}"},
                            {"none_null_coco.json", "[null]"},
                            {"none_null_coco_kp.json", "[{\"keypoints\": null, \"score\": 0.9}]"}};
  for (const auto& c : cases) {
    INFO(c[0]);
    const Keypoints2D k = read_keypoints_file(write(c[0], c[1]));
    CHECK(k.people.empty());
    CHECK(k.subject == -1);
    CHECK(all_zero_confidence(k));
  }
  const Keypoints2D z = read_keypoints_file(write("none_zero.json", openpose({zeros + "]"})), KeypointFormat::Body25);
  CHECK(z.people.empty());
  // A video whose every frame is all zeros (75 numbers): no person in any frame, not a
  // layout nothing could tell; the fit then says so naming the folder.
  for (int f = 0; f < 3; ++f) write("none_video/f" + std::to_string(f) + ".json", openpose({zeros + "]"}));
  const KeypointSequence zv = read_keypoint_sequence("build/test_kp/none_video");
  REQUIRE(zv.frames.size() == 3);
  for (const Keypoints2D& k : zv.frames) CHECK(k.people.empty());
  CHECK(zv.format_note.find("no person in any frame") != std::string::npos);
  // One seen point now and then is not a person either; two are, and then the layout is asked for.
  std::string one = zeros;
  one.replace(1, 7, "500, 200, 0.9");
  for (int f = 0; f < 3; ++f) write("none_video1/f" + std::to_string(f) + ".json", openpose({(f == 1 ? one : zeros) + "]"}));
  CHECK(read_keypoint_sequence("build/test_kp/none_video1").format_note.find("no person in any frame") != std::string::npos);
  // A COCO file whose people all score -1 still gives the keypoints (never uninitialised).
  const Keypoints2D neg = read_keypoints_file(write("neg_score.json", "[{\"keypoints\": " + coco17(Body()) + ", \"score\": -1}]"));
  REQUIRE(neg.subject == 0);
  check_coco(neg, Body());
}

TEST_CASE("a keypoint folder's hidden files and subfolders are no frames; any case of .json is", "[io][keypoints]") {
  const std::string d = "build/test_kp/hidden_video";
  nn::remove_tree(d);
  write("hidden_video/000000.json", "[" + coco_person(1, 0) + "]");
  write("hidden_video/000001.JSON", "[" + coco_person(1, 10) + "]");
  write("hidden_video/._000000.json", std::string("\0\5\26\7\0\2\0\0Mac OS X", 16));  // macOS AppleDouble
  write("hidden_video/.000001.json.swp", "x");
  write("hidden_video/old.json/000000.json", "[" + coco_person(1, 50) + "]");  // a folder named like a file
  const KeypointSequence seq = read_keypoint_sequence(d);
  REQUIRE(seq.frames.size() == 2);
  CHECK(seq.frames[0].image == "000000");
  CHECK(seq.frames[1].image == "000001");
  CHECK(seq.frames[1].coco[0] == 10);
  // Two files for one image (a copy beside OpenPose's name, or one id in two results files) are refused.
  write("repeated/000001.json", "[" + coco_person(1, 0) + "]");
  write("repeated/000001_keypoints.json", "[" + coco_person(1, 0) + "]");
  CHECK_THROWS_WITH(
      read_keypoint_sequence("build/test_kp/repeated"),
      Catch::Contains("repeated/000001_keypoints.json: a second file for image 000001 (the first: build/test_kp/repeated/000001.json)"));
  write("repeated_ids/a.json", coco_results(Body()));
  write("repeated_ids/b.json", coco_results(Body()));
  CHECK_THROWS_WITH(read_keypoint_sequence("build/test_kp/repeated_ids"), Catch::Contains("b.json#img9: a second file for image img9"));
}

TEST_CASE("a folder's file cut short or empty is a frame with nobody that says why; most of the folder so is an error", "[io][keypoints]") {
  const std::string d = "build/test_kp/cut_video";
  nn::remove_tree(d);
  for (int f = 0; f < 5; ++f) write("cut_video/" + std::to_string(f) + ".json", "[" + coco_person(1, 100 + 10 * f) + "]");
  write("cut_video/2.json", "[" + coco_person(1, 20).substr(0, 40));  // a detector stopped while writing it
  write("cut_video/4.json", "");                                      // or before
  const KeypointSequence seq = read_keypoint_sequence(d);
  REQUIRE(seq.frames.size() == 5);
  for (int f = 0; f < 5; ++f) {
    INFO("frame " << f);
    const bool cut = f == 2 || f == 4;
    CHECK(seq.frames[size_t(f)].image == std::to_string(f));
    CHECK(seq.frames[size_t(f)].people.size() == (cut ? 0u : 1u));
    CHECK(seq.frames[size_t(f)].unreadable.empty() == !cut);
    if (!cut) CHECK(seq.frames[size_t(f)].coco[0] == float(100 + 10 * f));
  }
  CHECK_THAT(seq.frames[2].unreadable, Catch::Contains("cut_video/2.json") && Catch::Contains("malformed JSON"));
  CHECK_THAT(seq.frames[4].unreadable, Catch::Contains("cut_video/4.json") && Catch::Contains("empty"));
  CHECK_THAT(seq.format_note, Catch::Contains("2 files are not JSON") && Catch::Contains("cut_video/2.json"));
  // A well-formed file of another kind is still an error, and so is a folder most of whose
  // files are not JSON, or one such file given alone.
  write("cut_video/camera.json", "{\"width\": 960, \"height\": 540, \"fx\": 800}");
  CHECK_THROWS_WITH(read_keypoint_sequence(d),
                    Catch::Contains("camera.json: not a keypoint file") && Catch::Contains("a camera file? Give it as --camera"));
  nn::remove_tree(d + "/camera.json");
  write("cut_video/subject.json", "{\"height\": 1.7, \"weight\": 60}");
  CHECK_THROWS_WITH(read_keypoint_sequence(d), Catch::Contains("a subject file? Give it as --subject"));
  nn::remove_tree(d + "/subject.json");
  write("cut_video/1.json", "not json");
  CHECK_THROWS_WITH(read_keypoint_sequence(d), Catch::Contains("3 of the folder's 5 .json files are not JSON"));
  CHECK_THROWS_WITH(read_keypoint_sequence(d + "/4.json"), Catch::Contains("4.json") && Catch::Contains("malformed JSON"));
}

TEST_CASE("coordinates normalised to [0, 1] are told from pixels and scaled", "[io][keypoints]") {
  // The upright body in shares of a 1000 x 1000 image (x / 1000, y / 1000).
  const Body b;
  std::string unit = "[{\"keypoints\": [";
  for (int k = 0; k < 17; ++k)
    unit += (k ? ", " : "") + std::to_string(b.c(k)[0] / 1000) + ", " + std::to_string(b.c(k)[1] / 1000) + ", 0.9";
  unit += "], \"bbox\": [0.4, 0.1, 0.2, 0.7], \"score\": 0.9}]";
  std::vector<Keypoints2D> frames = {parse_keypoints(unit, "unit.json"), parse_keypoints(unit, "unit2.json")};
  CHECK(normalised_coordinates(frames));
  scale_coordinates(frames, 1000, 1000);
  for (const Keypoints2D& k : frames) {
    check_coco(k, b);
    CHECK(k.people[0].coco[0] == Approx(b.c(0)[0]).margin(1e-3));
    CHECK(k.bbox[2] == Approx(200).margin(1e-3));
    CHECK(k.people[0].bbox[3] == Approx(700).margin(1e-3));
  }
  CHECK_FALSE(normalised_coordinates(frames));  // pixels now
  // One frame in pixels among normalised ones: not normalised (the file is what it is).
  std::vector<Keypoints2D> mixed = {parse_keypoints(unit, "unit.json"), parse_keypoints("[{\"keypoints\": " + coco17(b) + "}]", "px.json")};
  CHECK_FALSE(normalised_coordinates(mixed));
  // Nobody seen at all: nothing to tell.
  CHECK_FALSE(normalised_coordinates({parse_keypoints("[]", "none.json")}));
  // A point past the image's edge (a MediaPipe landmark of a foot out of view) is still a
  // share of the image; one at 2.5 is not.
  for (const float x : {-0.03f, 1.3f, -0.9f, 2.5f}) {
    std::string past = "[{\"keypoints\": [";
    for (int k = 0; k < 17; ++k)
      past += (k ? ", " : "") + std::to_string(k == 15 ? x : b.c(k)[0] / 1000) + ", " + std::to_string(b.c(k)[1] / 1000) + ", 0.9";
    past += "]}]";
    INFO("x " << x);
    CHECK(normalised_coordinates({parse_keypoints(past, "past.json")}) == (x < 2.0f));
  }
}

TEST_CASE("NumPy keypoint arrays are read: .npy and .npz, one person or several, NaN as absent", "[io][keypoints]") {
  const Body b;
  // [3 frames, 17, 3]: the body, shifted 10 px a frame.
  std::vector<float> v;
  for (int t = 0; t < 3; ++t)
    for (int k = 0; k < 51; ++k) v.push_back(b.coco[k] + (k % 3 == 0 ? 10.f * t : 0.f));
  nn::write_file_atomic("build/test_kp/kp.npy", npz::write_npy(npz::Array::from_f32({3, 17, 3}, v)));
  const std::vector<Keypoints2D> f = read_keypoints("build/test_kp/kp.npy");
  REQUIRE(f.size() == 3);
  CHECK(f[0].image == "000000");
  CHECK(f[2].image == "000002");
  CHECK(f[2].format == KeypointFormat::Coco17);
  check_coco(f[0], b);
  CHECK(f[2].coco[0] == Approx(b.coco[0] + 20));
  // .npz: [x, y] pairs with a "scores" array beside them, one point missing as NaN, two people in frame 1.
  std::vector<float> xy, sc;
  for (int t = 0; t < 2; ++t)
    for (int p = 0; p < 2; ++p)
      for (int k = 0; k < 17; ++k) {
        const bool nobody = t == 0 && p == 1, missing = t == 1 && p == 0 && k == 5;
        xy.push_back(nobody || missing ? NAN : b.coco[3 * k] + 300.f * p);
        xy.push_back(nobody || missing ? NAN : b.coco[3 * k + 1]);
        sc.push_back(p == 1 ? 0.5f : 0.9f);
      }
  npz::NpzFile z;
  z.set("keypoints", npz::Array::from_f32({2, 2, 17, 2}, xy));
  z.set("scores", npz::Array::from_f32({2, 2, 17}, sc));
  z.set("fps", npz::Array::from_f64({}, {30}));
  z.save("build/test_kp/kp.npz");
  const std::vector<Keypoints2D> g = read_keypoints("build/test_kp/kp.npz");
  REQUIRE(g.size() == 2);
  CHECK(g[0].people.size() == 1);  // the NaN person is nobody
  REQUIRE(g[1].people.size() == 2);
  CHECK(g[1].people[0].coco[5 * 3 + 2] == 0);  // the NaN point is absent
  CHECK(g[1].people[0].coco[6 * 3 + 2] == Approx(0.9f));
  CHECK(g[1].subject == 0);  // the more confident
  // rtmlib's Wholebody (DWPose, RTMW) saved as arrays: keypoints [frames, people, 133, 2] and
  // scores [frames, people, 133]; the feet at 17-22, face and hands ignored.
  std::vector<float> wxy, wsc;
  for (const auto& p : wholebody133_points(b)) wxy.push_back(p[0]), wxy.push_back(p[1]), wsc.push_back(p[2]);
  npz::NpzFile w;
  w.set("keypoints", npz::Array::from_f32({1, 1, 133, 2}, wxy));
  w.set("scores", npz::Array::from_f32({1, 1, 133}, wsc));
  w.save("build/test_kp/rtmlib_wholebody.npz");
  const KeypointSequence wb = read_keypoint_sequence("build/test_kp/rtmlib_wholebody.npz");
  CHECK(wb.format == KeypointFormat::WholeBody133);
  REQUIRE(wb.frames.size() == 1);
  check_coco(wb.frames[0], b);
  for (int i = 0; i < 18; ++i) CHECK(wb.frames[0].feet[i] == Approx(b.feet[i]).margin(1e-3));
  // Confidences in another shape of the same count (transposed: [K, frames]) are refused:
  // each point would get another's.
  npz::NpzFile tr;
  tr.set("keypoints", npz::Array::from_f32({2, 17, 2}, std::vector<float>(68, 5.f)));
  tr.set("scores", npz::Array::from_f32({17, 2}, std::vector<float>(34, 0.5f)));
  tr.save("build/test_kp/transposed.npz");
  CHECK_THROWS_WITH(read_keypoints("build/test_kp/transposed.npz"),
                    Catch::Contains("transposed.npz: the confidences are (17, 2), the keypoints (2, 17, 2)"));
  for (const std::vector<int64_t>& same : {std::vector<int64_t>{2, 17, 1}, std::vector<int64_t>{2, 1, 17}}) {  // axes of 1 aside
    tr.set("scores", npz::Array::from_f32(same, std::vector<float>(34, 0.5f)));
    tr.save("build/test_kp/axis_of_one.npz");
    CHECK(read_keypoints("build/test_kp/axis_of_one.npz")[1].coco[2] == Approx(0.5f));
  }
  // Bad arrays, each named.
  nn::write_file_atomic("build/test_kp/bad_shape.npy", npz::write_npy(npz::Array::from_f32({3, 17}, std::vector<float>(51, 1.f))));
  CHECK_THROWS_WITH(read_keypoints("build/test_kp/bad_shape.npy"),
                    Catch::Contains("bad_shape.npy") && Catch::Contains("this one is (3, 17)"));
  npz::NpzFile two;
  two.set("a", npz::Array::from_f32({1, 17, 3}, std::vector<float>(51, 1.f)));
  two.set("b", npz::Array::from_f32({1, 17, 3}, std::vector<float>(51, 1.f)));
  two.save("build/test_kp/two.npz");
  CHECK_THROWS_WITH(read_keypoints("build/test_kp/two.npz"), Catch::Contains("no keypoint array") && Catch::Contains("it holds a, b"));
  npz::NpzFile both;
  both.set("keypoints", npz::Array::from_f32({1, 17, 3}, std::vector<float>(51, 1.f)));
  both.set("scores", npz::Array::from_f32({1, 17}, std::vector<float>(17, 1.f)));
  both.save("build/test_kp/both.npz");
  CHECK_THROWS_WITH(read_keypoints("build/test_kp/both.npz"), Catch::Contains("both a third coordinate and a confidence array"));
  // Integer pixels with COCO's visibility flags (0 not labelled, 1 hidden, 2 seen): every
  // labelled point at confidence 1, where a 2 was a weight of 2 and a float confidence cast to
  // int silently became 0 or 1. A value no flag has is refused.
  std::vector<int32_t> flags(51);
  for (int k = 0; k < 17; ++k) flags[size_t(3 * k)] = 400 + k, flags[size_t(3 * k + 1)] = 300 + 10 * k, flags[size_t(3 * k + 2)] = k % 3;
  nn::write_file_atomic("build/test_kp/flags.npy", npz::write_npy(npz::Array::from_i32({1, 17, 3}, flags)));
  const Keypoints2D fl = read_keypoints("build/test_kp/flags.npy")[0];
  for (int k = 0; k < 17; ++k) {
    INFO("point " << k);
    CHECK(fl.coco[3 * k + 2] == (k % 3 == 0 ? 0.f : 1.f));
    if (k % 3) CHECK(fl.coco[3 * k] == float(400 + k));
  }
  flags[5] = 7;
  nn::write_file_atomic("build/test_kp/flags7.npy", npz::write_npy(npz::Array::from_i32({1, 17, 3}, flags)));
  nn::write_file_atomic("build/test_kp/mask.npy", npz::write_npy(npz::Array::from_bool({1, 17, 3}, std::vector<bool>(51, true))));
  CHECK_THROWS_WITH(read_keypoints("build/test_kp/mask.npy"), Catch::Contains("mask.npy: a boolean array holds no keypoints"));
  CHECK_THROWS_WITH(read_keypoints("build/test_kp/flags7.npy"),
                    Catch::Contains("flags7.npy") && Catch::Contains("third column holds 7") && Catch::Contains("as floats"));
}

TEST_CASE("JSON points written as NaN or null are absent, as NaN is in NumPy arrays", "[io][keypoints]") {
  const Body b;
  std::string flat = coco17(b), pairs, scores;
  for (int k = 0; k < 17; ++k) {
    const bool gone = k == 13 || k == 14;  // the knees: NaN, null
    const std::string x = k == 13 ? "NaN" : k == 14 ? "null" : std::to_string(b.c(k)[0]);
    pairs += (k ? ", " : "") + std::string("[") + x + ", " + (gone ? x : std::to_string(b.c(k)[1])) + "]";
    scores += (k ? ", " : "") + (k == 14 ? std::string("NaN") : std::to_string(b.c(k)[2]));
  }
  // Flat: the left knee's x NaN, the right knee's all null.
  const std::string lx = std::to_string(b.c(13)[0]),
                    r = std::to_string(b.c(14)[0]) + ", " + std::to_string(b.c(14)[1]) + ", " + std::to_string(b.c(14)[2]);
  flat.replace(flat.find(lx), lx.size(), "NaN");
  flat.replace(flat.find(r), r.size(), "null, null, null");
  const Keypoints2D f = read_keypoints_file(write("nan_flat.json", "[{\"keypoints\": " + flat + ", \"score\": 0.9}]"));
  const Keypoints2D m =
      read_keypoints_file(write("nan_pairs.json", "[{\"keypoints\": [" + pairs + "], \"keypoint_scores\": [" + scores + "]}]"));
  for (const Keypoints2D* k : {&f, &m}) {
    INFO(k->source);
    for (int c : {13, 14})
      for (int d = 0; d < 3; ++d) CHECK(k->coco[3 * c + d] == 0.f);
    CHECK(k->coco[3 * 15] == Approx(b.c(15)[0]));
    CHECK(k->coco[3 * 15 + 2] == Approx(0.9f));
  }
  // A person with every point NaN is nobody; infinity is still an error.
  std::string all;
  for (int k = 0; k < 17; ++k) all += (k ? ", " : "") + std::string("NaN, NaN, NaN");
  CHECK(read_keypoints_file(write("nan_all.json", "[{\"keypoints\": [" + all + "]}]")).people.empty());
}

TEST_CASE("a body point's negative score is a point not found (confidence 0), in every form", "[io][keypoints]") {
  // Detectors and converters write -1 (or another negative score) for a point they did not
  // find; each row failed the file ("keypoint 3 has a negative score").
  const Body b;
  std::vector<std::array<float, 3>> v;
  for (int k = 0; k < 17; ++k) v.push_back(P(b.c(k)));
  auto with = [&](float score) {
    std::vector<std::array<float, 3>> w = v;
    w[3][2] = score;
    return w;
  };
  std::string pairs, scores, triples;
  for (int k = 0; k < 17; ++k) {
    const std::string x = std::to_string(v[size_t(k)][0]), y = std::to_string(v[size_t(k)][1]);
    const std::string c = k == 3 ? "-1" : std::to_string(v[size_t(k)][2]);
    pairs += (k ? ", [" : "[") + x + ", " + y + "]";
    scores += (k ? ", " : "") + c;
    triples += (k ? ", [" : "[") + x + ", " + y + ", " + c + "]";
  }
  std::vector<float> flat;
  for (const auto& p : with(-1)) flat.insert(flat.end(), p.begin(), p.end());
  nn::write_file_atomic("build/test_kp/negative.npy", npz::write_npy(npz::Array::from_f32({1, 17, 3}, flat)));
  const std::vector<std::pair<std::string, std::string>> rows = {
      {"a flat list, -1", write("negative_flat.json", "[{\"keypoints\": " + xyc_list(with(-1)) + "}]")},
      {"a flat list, -0.5", write("negative_half.json", "[{\"keypoints\": " + xyc_list(with(-0.5f)) + "}]")},
      {"mmpose's keypoint_scores",
       write("negative_pairs.json", "[{\"keypoints\": [" + pairs + "], \"keypoint_scores\": [" + scores + "]}]")},
      {"[x, y, score] points", write("negative_triples.json", "[{\"keypoints\": [" + triples + "]}]")},
      {"NumPy", "build/test_kp/negative.npy"}};
  for (const auto& [name, path] : rows) {
    INFO(name << ": " << path);
    const Keypoints2D k = read_keypoints(path)[0];
    CHECK(k.coco[3 * 3 + 2] == 0.f);
    CHECK(k.coco[3 * 4 + 2] == Approx(0.9f));
    CHECK(k.coco[3 * 4] == Approx(b.c(4)[0]));
  }
  // NaN and infinity stay what they were: absent, an error.
  std::string inf = xyc_list(with(-1));
  inf.replace(inf.find("-1.000000"), 9, "-Infinity");
  CHECK_THROWS_WITH(read_keypoints_file(write("negative_inf.json", "[{\"keypoints\": " + inf + "}]")),
                    Catch::Contains("negative_inf.json") && Catch::Contains("score is non-finite (infinity)"));
}

TEST_CASE("NumPy points at (0, 0) without a confidence are undetected, not the image corner", "[io][keypoints]") {
  // Frame 0 has the left wrist (9) at (0, 0), frame 1 the whole second person: what a
  // detector writes for what it did not find. With a confidence beside it the confidence decides.
  const Body b;
  struct Row {
    const char* name;
    std::vector<int64_t> shape;  // of the coordinates
    bool scores;                 // a "scores" array beside them (.npz)
    float wrist_confidence;      // frame 0's point 9 as read
    size_t people;               // in frame 1
  };
  const Row rows[] = {
      {"zero_tk2.npy", {2, 17, 2}, false, 0.f, 1},
      {"zero_tpk2.npz", {2, 2, 17, 2}, false, 0.f, 1},
      {"zero_scored.npz", {2, 2, 17, 2}, true, 0.9f, 2},
  };
  for (const Row& r : rows) {
    INFO(r.name);
    const int64_t people = r.shape.size() == 4 ? r.shape[1] : 1;
    std::vector<float> xy, sc;
    for (int t = 0; t < 2; ++t)
      for (int64_t p = 0; p < people; ++p)
        for (int k = 0; k < 17; ++k) {
          const bool zero = (t == 0 && p == 0 && k == 9) || (t == 1 && p == 1);
          xy.push_back(zero ? 0.f : b.coco[3 * k] + 300.f * float(p));
          xy.push_back(zero ? 0.f : b.coco[3 * k + 1]);
          sc.push_back(0.9f);
        }
    const std::string path = "build/test_kp/" + std::string(r.name);
    if (r.shape.size() == 3) {
      nn::write_file_atomic(path, npz::write_npy(npz::Array::from_f32(r.shape, xy)));
    } else {
      npz::NpzFile z;
      z.set("keypoints", npz::Array::from_f32(r.shape, xy));
      if (r.scores) z.set("scores", npz::Array::from_f32({2, people, 17}, sc));
      z.save(path);
    }
    const std::vector<Keypoints2D> f = read_keypoints(path);
    REQUIRE(f.size() == 2);
    const Person& p = f[0].people.at(0);
    CHECK(p.coco[9 * 3 + 2] == Approx(r.wrist_confidence));
    CHECK(p.coco[10 * 3 + 2] > 0.5f);  // the other wrist is seen
    CHECK(f[1].people.size() == r.people);
    if (!r.scores) CHECK(p.bbox[0] == Approx(b.c(10)[0]));  // the box is the body's, not stretched to the corner
  }
}

TEST_CASE("a many-image file's missing frame ids are frames with nobody", "[io][keypoints]") {
  // COCO results and mmpose video predictions leave out the images where nobody was found;
  // when the ids are a video's frame numbers the gaps are frames without candidates.
  const Body b;
  const std::string k = coco17(b);
  const auto results = [&](const std::vector<std::string>& ids) {
    std::string s;
    for (const std::string& id : ids)
      s +=
          (s.empty() ? "" : ", ") + std::string("{\"image_id\": ") + id + ", \"category_id\": 1, \"keypoints\": " + k + ", \"score\": 0.9}";
    return "[" + s + "]";
  };
  const auto mmpose_video = [&](const std::vector<std::string>& ids) {
    std::string kp, sc, s;
    for (int i = 0; i < 17; ++i) {
      kp += (i ? ", " : "") + std::string("[") + std::to_string(b.c(i)[0]) + ", " + std::to_string(b.c(i)[1]) + "]";
      sc += (i ? ", " : "") + std::string("0.9");
    }
    for (const std::string& id : ids)
      s += (s.empty() ? "" : ", ") + std::string("{\"frame_id\": ") + id + ", \"instances\": [{\"keypoints\": [" + kp +
           "], \"keypoint_scores\": [" + sc + "]}]}";
    return "{\"meta_info\": {}, \"instance_info\": [" + s + "]}";
  };
  struct Row {
    const char* name;
    std::string text;
    std::vector<std::string> images;  // the frames' names, "-" before a filled one's
    const char* note;                 // in the format note ("" none)
  };
  const Row rows[] = {
      {"gap_results.json",
       results({"0", "1", "2", "4", "5", "6"}),
       {"0", "1", "2", "-3", "4", "5", "6"},
       "1 missing image id filled as a frame with nobody"},
      {"gap_unordered.json", results({"12", "10", "15"}), {"10", "-11", "12", "-13", "-14", "15"}, "3 missing image ids filled"},
      {"gap_names.json",
       results({"\"000008.jpg\"", "\"000010.jpg\"", "\"000011.jpg\""}),
       {"000008", "-000009", "000010", "000011"},
       "1 missing image id"},
      {"gap_mmpose.json", mmpose_video({"0", "1", "3"}), {"0", "1", "-2", "3"}, "1 missing image id"},
      // Twice the count plus 10 is the widest span read as a video: 3 ids over 16 frames, not 17.
      {"gap_widest.json",
       results({"1", "2", "16"}),
       {"1", "2", "-3", "-4", "-5", "-6", "-7", "-8", "-9", "-10", "-11", "-12", "-13", "-14", "-15", "16"},
       "13 missing image ids"},
      {"gap_too_wide.json", results({"1", "2", "17"}), {"1", "2", "17"}, ""},
      // A COCO image set's sparse ids, names that are not numbers, no gap: as they are.
      {"gap_coco_set.json", results({"397133", "37777", "252219"}), {"37777", "252219", "397133"}, ""},
      {"gap_letters.json", results({"\"img1.jpg\"", "\"img3.jpg\""}), {"img1", "img3"}, ""},
      {"gap_none.json", results({"3", "4", "5"}), {"3", "4", "5"}, ""},
  };
  for (const Row& r : rows) {
    INFO(r.name);
    const std::string path = write(r.name, r.text);
    const KeypointSequence s = read_keypoint_sequence(path);
    INFO(s.format_note);
    REQUIRE(s.frames.size() == r.images.size());
    for (size_t i = 0; i < r.images.size(); ++i) {
      const bool filled = r.images[i][0] == '-';
      const std::string name = filled ? r.images[i].substr(1) : r.images[i];
      CHECK(s.frames[i].image == name);
      CHECK(s.frames[i].source == path + "#" + name);
      CHECK(s.frames[i].people.size() == (filled ? 0u : 1u));
      CHECK(s.frames[i].subject == (filled ? -1 : 0));
      if (!filled) check_coco(s.frames[i], b);
    }
    if (*r.note)
      CHECK(s.format_note.find(r.note) != std::string::npos);
    else
      CHECK(s.format_note.find("missing") == std::string::npos);
  }
  // parse_keypoint_frames (one file's text) fills alike.
  CHECK(parse_keypoint_frames(results({"0", "2"}), "gaps.json").size() == 3);
  // A folder of one file per frame, numbers missing among the names: filled alike; names
  // that differ elsewhere, or numbers too sparse, stay as they are.
  struct Folder {
    const char* name;
    std::vector<std::string> files;   // stems
    std::vector<std::string> frames;  // "-" before a filled one
  };
  const Folder folders[] = {
      {"gap_dir", {"cam01.0000", "cam01.0001", "cam01.0004"}, {"cam01.0000", "cam01.0001", "-cam01.0002", "-cam01.0003", "cam01.0004"}},
      {"gap_dir_openpose",
       {"v_000000000007_keypoints", "v_000000000009_keypoints"},
       {"v_000000000007", "-v_000000000008", "v_000000000009"}},
      {"gap_dir_unpadded", {"frame_8", "frame_10"}, {"frame_8", "-frame_9", "frame_10"}},
      {"gap_dir_other_names", {"walk_1", "run_3"}, {"run_3", "walk_1"}},
      {"gap_dir_sparse", {"f1", "f2", "f40"}, {"f1", "f2", "f40"}},
  };
  for (const Folder& f : folders) {
    INFO(f.name);
    const std::string dir = "build/test_kp/" + std::string(f.name);
    nn::remove_tree(dir);
    nn::make_dirs(dir);
    for (const std::string& stem : f.files) nn::write_file_atomic(dir + "/" + stem + ".json", "[{\"keypoints\": " + coco17(b) + "}]");
    const KeypointSequence s = read_keypoint_sequence(dir);
    INFO(s.format_note);
    REQUIRE(s.frames.size() == f.frames.size());
    int filled = 0;
    for (size_t i = 0; i < f.frames.size(); ++i) {
      const bool gap = f.frames[i][0] == '-';
      filled += gap;
      CHECK(s.frames[i].image == (gap ? f.frames[i].substr(1) : f.frames[i]));
      CHECK(s.frames[i].people.size() == (gap ? 0u : 1u));
    }
    CHECK((s.format_note.find("missing among the files") != std::string::npos) == (filled > 0));
  }
}

TEST_CASE("confidences in percent are read as shares, decided per video", "[io][keypoints]") {
  // The body with every confidence c, in a COCO list, an OpenPose BODY_25 file and the
  // mmpose >= 1.0 layout; each row a folder of two such files (the second with a lower
  // confidence), so that the largest of the folder decides for both.
  const auto with = [](float c) {
    Body b;
    for (int k = 0; k < 17; ++k) b.coco[3 * k + 2] = c;
    for (int k = 0; k < 6; ++k) b.feet[3 * k + 2] = c;
    return b;
  };
  const std::function<std::string(const Body&)> layouts[] = {
      [](const Body& b) { return "[{\"keypoints\": " + coco17(b) + "}]"; },
      [](const Body& b) { return openpose({body25(b)}); },
      [](const Body& b) { return mmpose1(b, false); },
  };
  struct Row {
    const char* dir;
    float first, second;  // the two files' confidences
    float read_first, read_second;
    const char* note;  // in the format note ("" none)
  };
  const Row rows[] = {
      {"conf_shares", 0.9f, 0.5f, 0.9f, 0.5f, ""},
      {"conf_overshoot", 1.1f, 0.5f, 1.f, 0.5f, "confidences above 1 (the largest is 1.1) read as 1"},
      {"conf_percent", 90.f, 0.5f, 0.9f, 0.005f, "confidences read as percent (the largest is 90), divided by 100"},
      {"conf_percent_full", 100.f, 60.f, 1.f, 0.6f, "confidences read as percent"},
  };
  for (size_t l = 0; l < 3; ++l)
    for (const Row& r : rows) {
      const std::string dir = std::string(r.dir) + "_" + std::to_string(l);
      INFO(dir);
      write(dir + "/a.json", layouts[l](with(r.first)));
      write(dir + "/b.json", layouts[l](with(r.second)));
      const KeypointSequence s = read_keypoint_sequence("build/test_kp/" + dir);
      INFO(s.format_note);
      REQUIRE(s.frames.size() == 2);
      CHECK(s.frames[0].coco[2] == Approx(r.read_first));
      CHECK(s.frames[1].coco[16 * 3 + 2] == Approx(r.read_second));
      if (*r.note)
        CHECK(s.format_note.find(r.note) != std::string::npos);
      else
        CHECK(s.format_note.find("confidence") == std::string::npos);
    }
  // NumPy confidences too, and one file alone.
  const Body plain;
  std::vector<float> v(plain.coco, plain.coco + 51);
  for (int k = 0; k < 17; ++k) v[size_t(3 * k + 2)] = 80.f;
  nn::write_file_atomic("build/test_kp/conf_percent.npy", npz::write_npy(npz::Array::from_f32({1, 17, 3}, v)));
  CHECK(read_keypoints("build/test_kp/conf_percent.npy")[0].coco[2] == Approx(0.8f));
  CHECK(read_keypoints_file(write("conf_one.json", "[{\"keypoints\": " + coco17(with(75.f)) + "}]")).coco[2] == Approx(0.75f));
  // Above 100: neither, an error naming the file and the point.
  write("conf_over/a.json", "[{\"keypoints\": " + coco17(with(0.9f)) + "}]");
  write("conf_over/b.json", "[{\"keypoints\": " + coco17(with(250.f)) + "}]");
  CHECK_THROWS_WITH(read_keypoint_sequence("build/test_kp/conf_over"),
                    Catch::Contains("conf_over/b.json: person 0 point 0 has the confidence 250") && Catch::Contains("above 100"));
  // One stray confidence of 55 in a video of shares: the shares stay, the stray one is 1.
  Body odd;
  odd.coco[3 * 4 + 2] = 55;
  const std::string dir = "build/test_kp/stray_percent";
  nn::make_dirs(dir);
  nn::write_file_atomic(dir + "/0.json", "[{\"keypoints\": " + coco17(odd) + "}]");
  nn::write_file_atomic(dir + "/1.json", "[{\"keypoints\": " + coco17(Body()) + "}]");
  const KeypointSequence st = read_keypoint_sequence(dir);
  INFO(st.format_note);
  CHECK(st.frames[0].coco[3 * 0 + 2] == Approx(0.9f));
  CHECK(st.frames[0].coco[3 * 4 + 2] == 1.0f);
  CHECK_THAT(st.format_note, Catch::Contains("1 confidences above 1 (the largest is 55) read as 1"));
}

// A whole-body model's face and hand scores are not read, and some (RTMW's, DWPose's SimCC
// maxima) run far above 1 while its body points are shares: they neither make a video of
// shares percent (the body read at a hundredth) nor, above 100, an error.
TEST_CASE("a whole-body layout's face and hand scores neither decide the confidences' scale nor fail the file", "[io][keypoints]") {
  for (const float face : {60.f, 250.f}) {
    std::vector<std::array<float, 3>> v = wholebody133_points(Body());
    for (size_t k = 23; k < v.size(); ++k) v[k][2] = face;
    const std::string p = write("face_scores_" + std::to_string(int(face)) + ".json", "[{\"keypoints\": " + xyc_list(v) + "}]");
    INFO(p);
    const KeypointSequence s = read_keypoint_sequence(p);
    CHECK(s.frames[0].coco[2] == Approx(0.9f));
    CHECK(s.frames[0].feet[2] == Approx(0.8f));
    CHECK(s.format_note.find("confidence") == std::string::npos);
  }
  // A face or hand point's negative score (mmpose's SimCC decoding where nothing is found) is
  // not read either, in a list, as mmpose's pairs and in NumPy; a body point's is unseen.
  {
    std::vector<std::array<float, 3>> v = wholebody133_points(Body());
    v[40][2] = -1;
    CHECK(read_keypoints_file(write("face_negative.json", "[{\"keypoints\": " + xyc_list(v) + "}]")).coco[2] == Approx(0.9f));
    std::string mm = mmpose1_wholebody(Body());
    size_t at = mm.find("\"keypoint_scores\": [") + 20;
    for (int k = 0; k < 40; ++k) at = mm.find(", ", at) + 2;  // the score of point 40, a face point
    mm.replace(at, mm.find(',', at) - at, "-1");
    CHECK(read_keypoints_file(write("face_negative_mmpose.json", mm)).coco[2] == Approx(0.9f));
    std::vector<float> flat;
    for (const auto& p : v) flat.insert(flat.end(), p.begin(), p.end());
    nn::write_file_atomic("build/test_kp/face_negative.npy", npz::write_npy(npz::Array::from_f32({1, 133, 3}, flat)));
    CHECK(read_keypoints("build/test_kp/face_negative.npy")[0].coco[2] == Approx(0.9f));
    v[3][2] = -1;
    CHECK(read_keypoints_file(write("body_negative.json", "[{\"keypoints\": " + xyc_list(v) + "}]")).coco[3 * 3 + 2] == 0.f);
  }
  // The body's own scores in percent still are.
  std::vector<std::array<float, 3>> v = wholebody133_points(Body());
  for (size_t k = 0; k < 23; ++k) v[k][2] = 90;
  const KeypointSequence s = read_keypoint_sequence(write("body_percent.json", "[{\"keypoints\": " + xyc_list(v) + "}]"));
  CHECK(s.frames[0].coco[2] == Approx(0.9f));
  CHECK_THAT(s.format_note, Catch::Contains("confidences read as percent"));
}

TEST_CASE("keypoints that all lie on one line or at one spot are no body", "[keypoints]") {
  struct Row {
    const char* name;
    std::function<void(Body&)> spoil;
    bool line;
  };
  const std::vector<Row> rows = {
      {"a body", [](Body&) {}, false},
      {"y written as a constant",
       [](Body& b) {
         for (int k = 0; k < 17; ++k) b.coco[3 * k + 1] = 300;
       },
       true},
      {"x written as y",
       [](Body& b) {
         for (int k = 0; k < 17; ++k) b.coco[3 * k] = b.coco[3 * k + 1];
       },
       true},
      {"every point at one spot",
       [](Body& b) {
         for (int k = 0; k < 17; ++k) b.coco[3 * k] = 5, b.coco[3 * k + 1] = 5;
       },
       true},
      {"side-on, arms down: 4 % across",
       [](Body& b) {
         for (int k = 0; k < 17; ++k) b.coco[3 * k] = 500 + 0.05f * (b.coco[3 * k + 1] - 500) * ((k % 3) - 1.f);
       },
       false},
      {"four points in a row (too few to tell)",
       [](Body& b) {
         for (int k = 4; k < 17; ++k) b.coco[3 * k + 2] = 0;
         for (int k = 0; k < 4; ++k) b.coco[3 * k + 1] = 200;
       },
       false},
      {"on a line but for an unseen point",
       [](Body& b) {
         for (int k = 0; k < 17; ++k) b.coco[3 * k + 1] = 300;
         b.coco[3 * 5 + 1] = 900, b.coco[3 * 5 + 2] = 0;
       },
       true},
  };
  for (const Row& r : rows) {
    INFO(r.name);
    Body b;
    r.spoil(b);
    CHECK(keypoints_on_a_line(b.coco) == r.line);
  }
}

TEST_CASE("the subject is tracked across frames and never swapped for a bystander", "[keypoints][track]") {
  // The subject walks right; a bystander (smaller, to the left) is more confident in some
  // frames; in frame 3 the subject is missing; in frame 5 only the bystander is there.
  std::vector<Keypoints2D> frames;
  for (int f = 0; f < 8; ++f) {
    std::vector<std::string> people;
    const Body subject(float(8 * f)), bystander(-380, 0.55f);
    std::string bys = "{\"keypoints\": " + coco17(bystander) + ", \"score\": " + (f % 2 ? "0.99" : "0.5") + "}";
    std::string sub = "{\"keypoints\": " + coco17(subject) + ", \"score\": 0.9}";
    std::string text = "[" + (f == 3 || f == 5 ? bys : f % 2 ? bys + ", " + sub : sub + ", " + bys) + "]";
    if (f == 5) text = "[" + bys + "]";
    frames.push_back(parse_keypoints(text, "f" + std::to_string(f)));
  }
  CHECK(frames[1].coco[0] < 300);  // untracked: the more confident bystander
  const TrackSummary s = track_subject(frames);
  CHECK(s.first == 0);
  for (int f = 0; f < 8; ++f) {
    INFO("frame " << f);
    if (f == 3 || f == 5) {
      CHECK(frames[size_t(f)].subject == -1);
      CHECK(s.lost[size_t(f)]);
    } else {
      REQUIRE(frames[size_t(f)].subject >= 0);
      CHECK(frames[size_t(f)].coco[0] == Approx(500 + 8 * f));
    }
  }
  CHECK(s.lost_frames == 2);
  // --person-index picks the bystander (index 1 in frame 0) and follows it.
  std::vector<Keypoints2D> copy = frames;
  const TrackSummary b = track_subject(copy, [] {
    TrackOptions o;
    o.person_index = 1;
    return o;
  }());
  CHECK(b.chosen == 1);
  CHECK(copy[5].subject == 0);
  CHECK(copy[5].coco[0] < 300);
  TrackOptions box;
  box.has_box = true;
  box.box[0] = 0, box.box[1] = 0, box.box[2] = 300, box.box[3] = 1000;
  copy = frames;
  track_subject(copy, box);
  CHECK(copy[0].coco[0] < 300);
  TrackOptions nobody;
  nobody.person_index = 7;
  copy = frames;
  CHECK_THROWS_WITH(track_subject(copy, nobody), Catch::Contains("--person-index 7"));
}

TEST_CASE("a bystander crossing the subject is never taken for the subject", "[keypoints][track]") {
  // Each case: frames of people at these x offsets (the same body); the subject is the first
  // person of frame 0. Per frame the subject's expected offset, or kNone where no frame can
  // tell it (only the bystander seen, or both at one place): then no subject at all.
  const float kNone = 1e9f, kAny = -1e9f;  // kAny: either answer
  struct Case {
    const char* name;
    std::vector<std::vector<float>> people;
    std::vector<float> subject;
  };
  std::vector<Case> cases;
  {
    // The subject stands still; a bystander walks across in front of it, hiding it in frames 4-6.
    Case c{"occlusion by a passer-by", {}, {}};
    for (int f = 0; f <= 10; ++f) {
      const float passer = -500.f + 100.f * f;
      const bool hidden = std::fabs(passer) <= 100;
      // After the occlusion the passer-by comes first in the file.
      c.people.push_back(hidden ? std::vector<float>{passer} : f > 6 ? std::vector<float>{passer, 0.f} : std::vector<float>{0.f, passer});
      c.subject.push_back(hidden ? kNone : 0.f);
    }
    cases.push_back(c);
  }
  {
    // Two people walking towards each other, both always seen, crossing at frame 5.
    Case c{"two people crossing", {}, {}};
    for (int f = 0; f <= 10; ++f) {
      const float a = -400.f + 80.f * f, b = 400.f - 80.f * f;
      c.people.push_back(f < 5 ? std::vector<float>{a, b} : std::vector<float>{b, a});  // the file's order changes too
      c.subject.push_back(f == 5 ? kNone : a);
    }
    cases.push_back(c);
  }
  {
    // A bystander walks in, stops in front of the subject (frames 10-13), walks on; the
    // subject is detected only where the two are 100 px apart or more.
    Case c{"a bystander who stops in front", {}, {}};
    for (int f = 0; f < 20; ++f) {
      const float by = f <= 10 ? -400.f + 40.f * f : f <= 13 ? 0.f : 40.f * (f - 13);
      const bool hidden = std::fabs(by) < 100;
      c.people.push_back(hidden ? std::vector<float>{by} : std::vector<float>{0.f, by});
      c.subject.push_back(hidden ? kNone : 0.f);
    }
    cases.push_back(c);
  }
  {
    // One frame of another video spliced in: someone 150 px to the right, close enough to be
    // taken for the subject (the fit judges that frame); from the next frame on the subject
    // again (followed from the spliced person, 150 px a frame on, it was lost for 8 frames).
    Case c{"a frame spliced in", {}, {}};
    for (int f = 0; f < 14; ++f) {
      c.people.push_back({f == 5 ? 150.f : 0.f});
      c.subject.push_back(f == 5 ? kAny : 0.f);
    }
    cases.push_back(c);
  }
  {
    // A detector's duplicate of the subject (5 px off) in every frame: still the subject.
    Case c{"a duplicate detection", {}, {}};
    for (int f = 0; f <= 5; ++f) {
      c.people.push_back({20.f * f, 20.f * f + 5, -400});
      c.subject.push_back(20.f * f);
    }
    cases.push_back(c);
  }
  for (const Case& c : cases) {
    INFO(c.name);
    std::vector<Keypoints2D> frames;
    for (size_t f = 0; f < c.people.size(); ++f) {
      std::string text;
      for (float dx : c.people[f])
        text += (text.empty() ? "" : ", ") + std::string("{\"keypoints\": ") + coco17(Body(dx)) + ", \"score\": 0.9}";
      frames.push_back(parse_keypoints("[" + text + "]", "f" + std::to_string(f)));
    }
    track_subject(frames);
    for (size_t f = 0; f < frames.size(); ++f) {
      INFO("frame " << f);
      if (c.subject[f] == kAny) continue;
      if (c.subject[f] == kNone) {
        CHECK(frames[f].subject == -1);
      } else {
        REQUIRE(frames[f].subject >= 0);
        CHECK(frames[f].coco[0] == Approx(500 + c.subject[f]));
      }
    }
  }
}

TEST_CASE("a subject whose legs leave the image, or with one stray point, is still the subject", "[keypoints][track]") {
  // Each frame: the subject (first) and a smaller bystander at the left, as COCO-17 JSON.
  auto frame = [](const Body& subject, int f) {
    const Body bystander(-380, 0.4f);
    return parse_keypoints(
        "[{\"keypoints\": " + coco17(subject) + ", \"score\": 0.9}, {\"keypoints\": " + coco17(bystander) + ", \"score\": 0.9}]",
        "f" + std::to_string(f));
  };
  auto without = [](Body b, int from, int to) {
    for (int k = from; k <= to; ++k) b.coco[3 * k] = b.coco[3 * k + 1] = b.coco[3 * k + 2] = 0;
    return b;
  };
  SECTION("a desk video: the subject cut at the waist is chosen over a full-body bystander twice as far") {
    // No scores in the file: the upper body's 11 points are as sure as the bystander's 17, and
    // its shoulders say it is the larger (its box is 260 px tall, the bystander's 295).
    const Body subject = without(Body(200), 11, 16), bystander(-300, 0.5f);
    for (bool subject_first : {true, false}) {
      const std::string a = "{\"keypoints\": " + coco17(subject) + "}", b = "{\"keypoints\": " + coco17(bystander) + "}";
      std::vector<Keypoints2D> frames = {parse_keypoints("[" + (subject_first ? a + ", " + b : b + ", " + a) + "]", "f0")};
      track_subject(frames);
      REQUIRE(frames[0].subject >= 0);
      CHECK(frames[0].coco[0] == Approx(700));  // the subject's nose
    }
  }
  SECTION("walking towards the camera: the knees and ankles out of view in frames 3-6, the box half as tall") {
    std::vector<Keypoints2D> frames;
    for (int f = 0; f < 10; ++f) {
      const Body b(0, 1 + 0.02f * f);
      frames.push_back(frame(f >= 3 && f <= 6 ? without(b, 13, 16) : b, f));
    }
    const TrackSummary s = track_subject(frames);
    CHECK(s.lost_frames == 0);
    for (size_t f = 0; f < frames.size(); ++f) {
      INFO("frame " << f);
      REQUIRE(frames[f].subject == 0);
    }
  }
  SECTION("the upper body only (a desk), the nose at x = 0 in frame 3 (a detector's stray point)") {
    std::vector<Keypoints2D> frames;
    for (int f = 0; f < 10; ++f) {
      Body b = without(Body(2.f * f), 11, 16);
      if (f == 3) b.coco[0] = 0;
      frames.push_back(frame(b, f));
    }
    const TrackSummary s = track_subject(frames);
    CHECK(s.lost_frames == 0);
    for (size_t f = 0; f < frames.size(); ++f) {
      INFO("frame " << f);
      REQUIRE(frames[f].subject == 0);
      CHECK(frames[f].coco[3] == Approx(510 + 2 * f));  // the left eye
    }
  }
  SECTION("walking out of the image and back: part of the body, then nobody, then part again") {
    // Leaving: the right arm and hip (frame 4), the right knee and ankle alone (5), then
    // out (6-9, the bystander alone); back: the ankle (10), the knee and ankle (11), the
    // right elbow and both legs (12), all but the head (13), the whole body (14-19). The
    // partial sightings that share no point with the one before start tracks of their own,
    // which took the subject's candidates for the rest of the clip.
    auto only = [](const Body& b, std::initializer_list<int> keep) {
      Body o = b;
      for (int k = 0; k < 17; ++k)
        if (std::find(keep.begin(), keep.end(), k) == keep.end()) o.coco[3 * k] = o.coco[3 * k + 1] = o.coco[3 * k + 2] = 0;
      return o;
    };
    std::vector<Keypoints2D> frames;
    const Body b;
    for (int f = 0; f < 20; ++f) {
      if (f >= 6 && f <= 9) {
        frames.push_back(parse_keypoints("[{\"keypoints\": " + coco17(Body(-380, 0.4f)) + ", \"score\": 0.9}]", "f" + std::to_string(f)));
        continue;
      }
      const Body seen = f == 4    ? only(b, {6, 8, 10, 12})
                        : f == 5  ? only(b, {14, 16})
                        : f == 10 ? only(b, {16})
                        : f == 11 ? only(b, {14, 16})
                        : f == 12 ? only(b, {8, 11, 12, 13, 14, 15, 16})
                        : f == 13 ? without(b, 0, 4)
                                  : b;
      frames.push_back(frame(seen, f));
    }
    track_subject(frames);
    for (int f = 13; f < 20; ++f) {
      INFO("frame " << f);
      CHECK(frames[size_t(f)].subject == 0);
    }
    for (int f = 6; f <= 9; ++f) CHECK(frames[size_t(f)].subject == -1);  // never the bystander
  }
  SECTION("two other people side by side, 160 px either side of the subject, are not merged into it") {
    std::vector<Keypoints2D> frames;
    for (int f = 0; f < 3; ++f) frames.push_back(frame(Body(0), f));
    frames.push_back(parse_keypoints(
        "[{\"keypoints\": " + coco17(Body(-160)) + ", \"score\": 0.9}, {\"keypoints\": " + coco17(Body(160)) + ", \"score\": 0.9}]", "f3"));
    const TrackSummary s = track_subject(frames);
    CHECK(frames[3].subject == -1);
    CHECK(s.lost[3]);
    CHECK(frames[3].people.size() == 2);  // no merged person appended
  }
}

TEST_CASE("the real Pose2Sim BODY_25B folders are read and tracked to the subject", "[keypoints][track][real]") {
  const std::string shared = testutil::shared_data();
  if (shared.empty() || !nn::file_exists(shared + "/real/pose2sim_balancing/cam01/keypoints_body25b")) {
    WARN("SKIPPED: no real recordings under ../shared/data (set PHD_SHARED_DATA)");
    return;
  }
  for (const char* cam : {"cam01", "cam03"}) {
    INFO(cam);
    KeypointSequence s = read_keypoint_sequence(shared + "/real/pose2sim_balancing/" + cam + "/keypoints_body25b");
    CHECK(s.format == KeypointFormat::Body25B);
    REQUIRE(s.frames.size() == 100);
    const TrackSummary t = track_subject(s.frames);
    CHECK(t.first == 0);
    int tracked = 0;
    for (const Keypoints2D& k : s.frames) {
      if (k.subject < 0) continue;
      ++tracked;
      // The bystander stands at the image's left edge (x < 150 px in camera 01).
      float x = 0, n = 0;
      for (int i = 0; i < 17; ++i)
        if (k.coco[3 * i + 2] > 0.3f) x += k.coco[3 * i], ++n;
      CHECK(x / n > 200);
    }
    CHECK(tracked == 100);
  }
}

TEST_CASE("keypoint files round-trip", "[io][keypoints]") {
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
  // Frame numbers without zero padding are read in the video's order, not the names' text order.
  nn::make_dirs("build/test_kp/unpadded");
  for (int f : {0, 1, 2, 9, 10, 11, 100})
    write_coco_keypoints("build/test_kp/unpadded/frame_" + std::to_string(f) + ".json", kp, bbox, 0.5f);
  std::vector<std::string> order;
  for (const Keypoints2D& k : read_keypoints("build/test_kp/unpadded")) order.push_back(k.image);
  CHECK(order == std::vector<std::string>{"frame_0", "frame_1", "frame_2", "frame_9", "frame_10", "frame_11", "frame_100"});
  // BODY_25 as the demo tools write it, read back through the geometry test.
  const Body b;
  float op[75];
  for (int i = 0; i < 25; ++i) op[3 * i] = op[3 * i + 1] = op[3 * i + 2] = 0;
  for (int c = 0; c < 17; ++c)
    for (int d = 0; d < 3; ++d) op[3 * kBody25OfCoco[c] + d] = b.coco[3 * c + d];
  for (int d = 0; d < 3; ++d) op[3 + d] = 0.5f * (b.coco[15 + d] + b.coco[18 + d]), op[24 + d] = 0.5f * (b.coco[33 + d] + b.coco[36 + d]);
  write_openpose_keypoints("build/test_kp/op.json", op);
  const Keypoints2D o = read_keypoints_file("build/test_kp/op.json");
  CHECK(o.format == KeypointFormat::Body25);
  check_coco(o, b);
  // Several people: the highest score is the default subject.
  const Keypoints2D m = read_keypoints_file(write("multi.json", "[" + coco_person(0.3, 0) + ", " + coco_person(0.9, 100) + "]"));
  CHECK(m.people.size() == 2);
  CHECK(m.coco[0] == 100.0f);
  // select_highest: the first of equal scores; nobody when the frame has none.
  Keypoints2D e = m;
  e.people[1].score = e.people[0].score;
  e.select_highest();
  CHECK(e.subject == 0);
  CHECK(e.coco[0] == m.people[0].coco[0]);
  e.people.clear();
  e.select_highest();
  CHECK(e.subject == -1);
  CHECK(e.coco[0] == 0.f);
}

TEST_CASE("bad keypoint, camera and subject files give one clear message each", "[io][keypoints]") {
  struct Row {
    const char* name;
    std::string text;
    const char* expect;
  };
  const Row keypoint_rows[] = {
      {"malformed.json", "[{\"keypoints\": [1, 2,", "malformed JSON"},
      {"count.json", "[" + coco_person(1, 0, 16) + "]", "has 48 numbers (16 keypoints); expected 51 (COCO-17)"},
      {"count135.json", "[" + coco_person(1, 0, 135) + "]", "399 (COCO-WholeBody, 133 keypoints), 402 (its OpenPose order"},
      {"count3.json", "[{\"keypoints\": [1, 2, 0.5, 3]}]", "not a multiple of 3"},
      {"inf.json", "[" + coco_person(1, 0).replace(coco_person(1, 0).find("0.9"), 3, "Infinity") + "]", "score is non-finite (infinity)"},
      {"beyond_float.json", "[" + coco_person(1, 0).replace(coco_person(1, 0).find("0.000000"), 8, "1e39") + "]",
       "coordinate is 1e+39, beyond any pixel coordinate"},
      {"nokey.json", "[{\"points\": []}]", "has no \"keypoints\""},
      {"noposekey.json", "{\"people\": [{\"face\": []}]}", "has no \"pose_keypoints_2d\""},
      {"number.json", "42", "neither a COCO keypoint list"},
      {"camera_among.json", "{\"width\": 960, \"height\": 540, \"fx\": 1000}", "not a keypoint file: an object with none of"},
      {"empty_object.json", "{}", "not a keypoint file"},
      {"badbox.json", "[{\"keypoints\": " + coco17(Body()) + ", \"bbox\": [1, 2]}]", "\"bbox\" must be"},
      {"badbox_alphapose.json", "[{\"image_id\": \"1.jpg\", \"keypoints\": " + coco17(Body()) + ", \"box\": [1, 2]}]", "\"box\" must be"},
      {"mixed.json", "[" + coco_person(1, 0) + ", {\"keypoints\": " + halpe26(Body()) + "}]", "one layout per video"},
      {"twoimages.json", coco_results(Body()), "holds 2 images where one frame was expected"},
      {"fraction_id.json", "[{\"image_id\": 1.4, \"keypoints\": " + coco17(Body()) + "}]", "\"image_id\" 1.4 is not a whole number"},
      // Other files given for keypoints: a video frame, a NumPy file under a .json name, a fit's results.
      {"frame.png", std::string("\x89PNG\r\n\x1a\n\0\0\0\rIHDR", 16),
       "frame.png: a PNG image, not a JSON file: phd_fit reads a 2D detector's"},
      {"clip.mp4",
       std::string("\0\0\0\x18"
                   "ftypmp42\0\0\0\0",
                   16),
       "clip.mp4: a video (MP4 / MOV), not a JSON file: phd_fit reads"},
      {"clip.webm", std::string("\x1A\x45\xDF\xA3\x9F\x42\x86\x81", 8), "clip.webm: a video (MKV / WebM)"},
      {"npz.json", std::string("PK\x03\x04\x14\0\0\0", 8), "npz.json: a ZIP archive (a NumPy .npz?), not a JSON file"},
      {"results.json", "{\"settings\": {}, \"keypoints\": {\"layout\": \"coco17\"}, \"subject\": {}, \"frames\": []}",
       "results.json: a phd_fit results.json (its output), not a keypoint file"},
  };
  for (const Row& r : keypoint_rows) {
    const std::string p = write(r.name, r.text);
    INFO(r.name);
    CHECK_THROWS_WITH(read_keypoints_file(p), Catch::Contains(p) && Catch::Contains(r.expect));
  }
  CHECK_THROWS_WITH(read_keypoints_file("build/test_kp/absent.json"), Catch::Contains("absent.json: cannot open"));
  // A folder of the video's frames given for the keypoints: said so.
  nn::remove_tree("build/test_kp/pictures");
  write("pictures/000000.png", std::string("\x89PNG\r\n\x1a\n", 8));
  write("pictures/000001.JPG", std::string("\xFF\xD8\xFF", 3));
  CHECK_THROWS_WITH(read_keypoint_sequence("build/test_kp/pictures"),
                    Catch::Contains("no .json keypoint files in the folder (it holds 2 images, the video's frames?"));
  const Row camera_rows[] = {
      {"cam_zero.json", "{\"width\": 100, \"height\": 100, \"focal\": 0}", "focal length must be in"},
      {"cam_neg.json", "{\"width\": 100, \"height\": 100, \"fx\": -5}", "focal length must be in"},
      {"cam_huge_focal.json", "{\"width\": 100, \"height\": 100, \"fx\": 1e300}", "focal length must be in"},
      {"cam_far_centre.json", "{\"width\": 100, \"height\": 100, \"fx\": 90, \"cx\": 1e300}", "principal point"},
      {"cam_normalised.json", "{\"width\": 1920, \"height\": 1080, \"fx\": 1.2, \"fy\": 2.1, \"cx\": 0.5, \"cy\": 0.5}",
       "under a tenth of the 1920x1080 image's side"},
      {"cam_too_big.json", "{\"width\": 65536, \"height\": 65536, \"fx\": 90}", "2^30 pixels"},
      {"cam_size.json", "{\"height\": 100, \"fx\": 5}", "missing \"width\""},
      {"cam_frac.json", "{\"width\": 10.5, \"height\": 100, \"fx\": 5}", "whole numbers"},
      {"cam_aspect.json", "{\"width\": 1080, \"height\": 1920, \"fx\": 1681, \"fy\": 5043}", "differ by more than a factor 2"},
      {"cam_opencv.yml",
       "%YAML:1.0\n---\nimage_width: 1920\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 1400., 0., 960., "
       "0., 1400., 540., 0., 0., 1. ]\n",
       "an OpenCV FileStorage file (YAML / XML), which is not read: give the camera as JSON"},
      {"cam_opencv_nohead.yaml", "camera_matrix: !!opencv-matrix\n  rows: 3\n", "an OpenCV FileStorage file"},
      {"cam_opencv.xml", "<?xml version=\"1.0\"?>\n<opencv_storage>\n<camera_matrix type_id=\"opencv-matrix\">",
       "an OpenCV FileStorage file"},
  };
  for (const Row& r : camera_rows) {
    const std::string p = write(r.name, r.text);
    INFO(r.name);
    CHECK_THROWS_WITH(read_camera(p), Catch::Contains(p) && Catch::Contains(r.expect));
  }
  CHECK_THROWS_WITH(read_subject(write("subj.json", "{\"height\": -1.7}")), Catch::Contains("\"height\" must be in metres"));
  CHECK_THROWS_WITH(read_subject(write("subj2.json", "{\"weight\": 7000}")), Catch::Contains("\"weight\" must be in kilograms"));
  // The value read is said, and a height in centimetres or millimetres as such.
  CHECK_THROWS_WITH(read_subject(write("subj_cm.json", "{\"height\": 175, \"weight\": 70}")),
                    Catch::Contains("subj_cm.json: \"height\" must be in metres, in (0.5, 2.6); it is 175 (centimetres? give 1.75)"));
  CHECK_THROWS_WITH(read_subject(write("subj_mm.json", "{\"height\": 1750}")), Catch::Contains("it is 1750 (millimetres? give 1.75)"));
  CHECK_THROWS_WITH(read_subject(write("subj_text.json", "{\"height\": 1.75, \"weight\": \"70\"}")),
                    Catch::Contains("\"weight\" must be in kilograms, in (10, 400); it is the text \"70\", not a number"));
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

TEST_CASE("what a camera file holds but is not used, or was assumed, is noted", "[io][keypoints]") {
  struct Row {
    const char* name;
    std::string text;
    std::vector<std::string> expect;  // one note containing each; empty: no note
  };
  const Row rows[] = {
      {"cam_plain.json", "{\"width\": 1920, \"height\": 1080, \"fx\": 1450, \"fy\": 1452, \"cx\": 960, \"cy\": 540}", {}},
      {"cam_zero_dist.json", "{\"width\": 1920, \"height\": 1080, \"fx\": 1450, \"cx\": 960, \"cy\": 540, \"dist\": [0, 0, 0, 0]}", {}},
      {"cam_dist.json",
       "{\"width\": 1920, \"height\": 1080, \"fx\": 1450, \"cx\": 960, \"cy\": 540, \"dist\": [0.1, -0.02, 0, 0]}",
       {"lens distortion (\"dist\") moves the image's corners by about 56 px and is not modelled"}},
      // Pose2Sim's real k1 of -0.0007 moves the corners by a fifth of a pixel: nothing to say.
      {"cam_slight_dist.json",
       "{\"width\": 1080, \"height\": 1920, \"fx\": 1681, \"cx\": 533, \"cy\": 948, \"dist\": [-0.0007, 0, 0, 0]}",
       {}},
      {"cam_opencv_dist.json",
       "{\"K\": [[1450, 0, 960], [0, 1450, 540], [0, 0, 1]], \"size\": [1920, 1080], \"distortion_coefficients\": {\"data\": [0, 0.3]}}",
       {"\"distortion_coefficients\") moves the image's corners by about 110 px"}},
      {"cam_fisheye.toml",
       "[cam_01]\nsize = [1920, 1080]\nmatrix = [[1450, 0, 960], [0, 1450, 540], [0, 0, 1]]\ndistortions = [0.1, 0.02, 0, 0]\n"
       "fisheye = true\n",
       {"fisheye = true: the fisheye lens model is not read"}},
      {"cam_pinhole.toml",
       "[cam_01]\nsize = [1920, 1080]\nmatrix = [[1450, 0, 960], [0, 1450, 540], [0, 0, 1]]\ndistortions = [0, 0, 0, 0]\nfisheye = false\n",
       {}},
      {"cam_no_centre.json", "{\"width\": 1920, \"height\": 1080, \"fx\": 1450}", {"no principal point (cx, cy): the image centre"}},
      {"cam_far_centre.json",
       "{\"width\": 1080, \"height\": 1920, \"fx\": 1681, \"cx\": 5000, \"cy\": 948}",
       {"lies more than half the 1080x1920 image outside it"}},
      {"cam_oblong.json",
       "{\"width\": 1920, \"height\": 1080, \"fx\": 1450, \"fy\": 1800, \"cx\": 960, \"cy\": 540}",
       {"pixels this far from square"}},
  };
  for (const Row& r : rows) {
    INFO(r.name);
    std::vector<std::string> notes;
    const std::string p = write(r.name, r.text);
    read_camera(p, {}, nullptr, &notes);
    REQUIRE(notes.size() == r.expect.size());
    for (size_t i = 0; i < notes.size(); ++i) CHECK_THAT(notes[i], Catch::Contains(p) && Catch::Contains(r.expect[i]));
  }
}

TEST_CASE("cameras are read from intrinsic matrices and from calibrations of several cameras", "[io][keypoints]") {
  auto check = [](const smpl::Camera& K, int w, int h, double fx, double fy, double cx, double cy) {
    CHECK(K.width == w);
    CHECK(K.height == h);
    CHECK(K.fx == fx);
    CHECK(K.fy == fy);
    CHECK(K.cx == cx);
    CHECK(K.cy == cy);
  };
  check(read_camera(write("cam_K.json", "{\"K\": [[1500, 0, 640], [0, 1510, 360], [0, 0, 1]], \"width\": 1280, \"height\": 720}")), 1280,
        720, 1500, 1510, 640, 360);
  check(read_camera(write("cam_flat.json", "{\"camera_matrix\": [1500, 0, 640, 0, 1500, 360, 0, 0, 1], \"size\": [1280, 720]}")), 1280, 720,
        1500, 1500, 640, 360);
  check(read_camera(write("cam_cv.json",
                          "{\"image_width\": 640, \"image_height\": 480, \"camera_matrix\": {\"rows\": 3, \"cols\": 3, \"data\": "
                          "[500, 0, 320, 0, 505, 240, 0, 0, 1]}}")),
        640, 480, 500, 505, 320, 240);
  // A calibration of several cameras: chosen by name, or by the one name in the keypoint path.
  const std::string toml = write("Calib.toml",
                                 "[cam_01]\nname = \"cam_01\"\nsize = [ 1088.0, 1920.0]\n"
                                 "matrix = [ [ 1681.0, 0.0, 533.0], [ 0.0, 1680.0, 948.0], [ 0.0, 0.0, 1.0]]\n"
                                 "distortions = [ -0.0007, 0.0021, 0.0, 0.0]\n\n"
                                 "[cam_02]\nname = \"cam_02\"\nsize = [ 1920.0, 1080.0]\n"
                                 "matrix = [ [ 1400.0, 0.0, 960.0], [ 0.0, 1400.0, 540.0], [ 0.0, 0.0, 1.0]]\n");
  std::string chosen;
  check(read_camera(toml, {"cam_02", ""}, &chosen), 1920, 1080, 1400, 1400, 960, 540);
  CHECK(chosen == "cam_02");
  check(read_camera(toml, {"", "videos/trial3/cam01/keypoints"}, &chosen), 1088, 1920, 1681, 1680, 533, 948);
  CHECK(chosen == "cam_01");
  check(read_camera(toml, {"CAM-02", ""}), 1920, 1080, 1400, 1400, 960, 540);  // letters and digits compared
  CHECK_THROWS_WITH(read_camera(toml), Catch::Contains("holds 2 cameras (cam_01, cam_02): name one with --camera-name"));
  CHECK_THROWS_WITH(read_camera(toml, {"", "videos/side"}), Catch::Contains("the keypoint path names none"));
  CHECK_THROWS_WITH(read_camera(toml, {"", "cam_01_vs_cam_02"}), Catch::Contains("the keypoint path names several"));
  CHECK_THROWS_WITH(read_camera(toml, {"cam_09", ""}), Catch::Contains("no camera named cam_09 (it holds cam_01, cam_02)"));
  const std::string many = write("cams.json",
                                 "{\"left\": {\"width\": 640, \"height\": 480, \"fx\": 500}, \"right\": {\"width\": 640, "
                                 "\"height\": 480, \"fx\": 510}}");
  check(read_camera(many, {"right", ""}), 640, 480, 510, 510, 319.5, 239.5);
  // Bad matrices and sizes, each named.
  const std::pair<const char*, const char*> bad_rows[] = {
      {"{\"K\": [[1500, 0, 640], [0, 1510, 360]], \"width\": 1280, \"height\": 720}", "has 6 numbers, expected 3 x 3"},
      {"{\"K\": [[1500, 2, 640], [0, 1510, 360], [0, 0, 1]], \"width\": 1280, \"height\": 720}", "skew"},
      {"{\"K\": [[1500, 0, 640], [0, 1510, 360], [0, 0, 1]], \"size\": [1280]}", "\"size\" must be [width, height]"},
      {"{\"K\": [[1500, 0, 640], [0, \"x\", 360], [0, 0, 1]], \"width\": 1280, \"height\": 720}", "other than finite numbers"},
      {"{\"K\": {\"rows\": 3}, \"width\": 1280, \"height\": 720}", "has no \"data\""},
  };
  for (const auto& r : bad_rows) {
    INFO(r.first);
    CHECK_THROWS_WITH(read_camera(write("cam_bad.json", r.first)), Catch::Contains("cam_bad.json") && Catch::Contains(r.second));
  }
  CHECK_THROWS_WITH(read_camera(write("cam_one.json", "{\"width\": 10, \"height\": 10, \"fx\": 5}"), {"cam_01", ""}),
                    Catch::Contains("holds one camera"));
  CHECK_THROWS_WITH(read_camera(write("bad.toml", "[cam]\nmatrix = {a = 1}\n")), Catch::Contains("bad.toml:2: inline tables"));
}

TEST_CASE("the real Pose2Sim calibration gives each camera's intrinsics", "[io][keypoints][real]") {
  const std::string shared = testutil::shared_data();
  if (shared.empty()) {
    WARN("SKIPPED: no real recordings under ../shared/data (set PHD_SHARED_DATA)");
    return;
  }
  const std::string dir = shared + "/real/pose2sim_balancing";
  for (const char* cam : {"cam01", "cam03"}) {
    INFO(cam);
    std::string chosen;
    const smpl::Camera K = read_camera(dir + "/source/Calib_qualisys.toml", {"", dir + "/" + cam + "/keypoints_body25b"}, &chosen);
    const smpl::Camera J = read_camera(dir + "/" + cam + "/camera.json");  // made from it (data.md), with the video's width
    CHECK(chosen == std::string("cam_0") + cam[4]);
    CHECK(K.fx == Approx(J.fx).epsilon(1e-6));
    CHECK(K.fy == Approx(J.fy).epsilon(1e-6));
    CHECK(K.cx == Approx(J.cx).epsilon(1e-6));
    CHECK(K.cy == Approx(J.cy).epsilon(1e-6));
    CHECK(K.height == J.height);
  }
}

TEST_CASE("gaps in the frame numbers are found from the image names, at the video's own step", "[io][keypoints]") {
  struct Row {
    std::vector<std::string> names;
    std::vector<int> gaps;  // the frames after a gap
  };
  const Row rows[] = {
      {{"f0001", "f0002", "f0003", "f0004"}, {}},  // consecutive
      {{"cam01.0020", "cam01.0021", "cam01.0022", "cam01.0040", "cam01.0041", "cam01.0042"}, {3}},
      {{"frame_0001", "frame_0005", "frame_0009", "frame_0013"}, {}},  // every fourth frame kept: the step is 4
      {{"frame_0001", "frame_0005", "frame_0009", "frame_0021", "frame_0025"}, {3}},
      {{"000000", "000001", "000003", "000004", "000005"}, {2}},  // one frame left out
      {{"a", "b", "c"}, {}},                                      // no numbers
      {{"f3", "f2", "f5"}, {}},                                   // not rising
      {{"f1", "f9"}, {}},                                         // too few to tell a step
  };
  for (const Row& row : rows) {
    std::vector<Keypoints2D> frames(row.names.size());
    for (size_t i = 0; i < frames.size(); ++i) frames[i].image = row.names[i];
    const std::vector<uint8_t> g = frame_number_gaps(frames);
    REQUIRE(g.size() == frames.size());
    for (size_t i = 0; i < g.size(); ++i) {
      INFO(row.names[0] << ".. frame " << i);
      CHECK(bool(g[i]) == (std::find(row.gaps.begin(), row.gaps.end(), int(i)) != row.gaps.end()));
    }
  }
}
