// phd/data/keypoints_io.h — the files a user brings: per-frame 2D keypoints (COCO-17 JSON as
// mmpose / ViTPose / Sapiens tools write it, or OpenPose JSON), a camera, a subject.
//
// COCO-17 file (one image):  [{"keypoints": [x, y, score] x 17, "bbox": [x, y, w, h],
//                              "score": s}, ...]   (or a single such object)
// OpenPose file (one image): {"people": [{"pose_keypoints_2d": [x, y, c] x 25}, ...]}
// The format is detected from the content. With several people, the one with the
// highest score (COCO "score", else the sum of confidences) is taken. Coordinates are
// image pixels. Every problem is an IoError naming the file and what is wrong.
#pragma once

#include <string>
#include <vector>

#include "phd/data/synth.h"

namespace phd {

enum class KeypointFormat { Coco17, Body25 };

struct Keypoints2D {
  std::string source;           // the file
  KeypointFormat format = KeypointFormat::Coco17;
  std::vector<float> kp;        // as read: 17 or 25 points x (x, y, confidence)
  float coco[smpl::kCocoKeypoints * 3];  // always: COCO-17 order (from BODY_25 when needed)
  float bbox[4] = {0, 0, 0, 0};
  bool has_bbox = false;
  float score = 0;
  int people = 0;               // how many were in the file
};

Keypoints2D read_keypoints_file(const std::string& path);
// The same from the file's text (source names it in messages).
Keypoints2D parse_keypoints(const std::string& text, const std::string& source);
// A folder: every *.json in it, sorted by name; a file: that one frame.
std::vector<Keypoints2D> read_keypoints(const std::string& path);
// True when every confidence is zero (such a frame cannot be fitted).
bool all_zero_confidence(const Keypoints2D& k);

void write_coco_keypoints(const std::string& path, const float kp17[smpl::kCocoKeypoints * 3], const float bbox[4], float score);
void write_openpose_keypoints(const std::string& path, const float kp25[smpl::kBody25Keypoints * 3]);
// BODY_25 index of each COCO-17 keypoint.
extern const int kBody25OfCoco[smpl::kCocoKeypoints];

// {"width": W, "height": H, "fx": F, "fy": F, "cx": C, "cy": C} ("focal" may replace
// fx and fy; cx, cy default to the image centre).
smpl::Camera read_camera(const std::string& path);
void write_camera(const std::string& path, const smpl::Camera& K);

// {"height": metres, "weight": kilograms}; either may be absent (NaN here).
struct Subject {
  double height, weight;
};
Subject read_subject(const std::string& path);
void write_subject(const std::string& path, const Subject& s);

}  // namespace phd
