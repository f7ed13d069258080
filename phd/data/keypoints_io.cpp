#include "phd/data/keypoints_io.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <limits>
#include <map>
#include <stdexcept>

#include "nn/io/io.h"
#include "nn/io/json.h"
#include "nn/io/npz.h"
#include "nn/io/toml.h"

namespace phd {

// Normalised coordinates are shares of the image size: [0, 1], and beyond for a point the
// exporter places past the edge (MediaPipe's landmarks of a limb out of view, a wild
// point). In pixels that window would hold a whole person inside three pixels.
constexpr float kNormalisedLo = -1.0f, kNormalisedHi = 2.0f;

const int kBody25OfCoco[smpl::kCocoKeypoints] = {0, 16, 15, 18, 17, 5, 2, 6, 3, 7, 4, 12, 9, 13, 10, 14, 11};

namespace {

// Where each layout keeps the COCO-17 points, the feet and the top of the head (-1: not in the
// layout).
const int kCoco18OfCoco[smpl::kCocoKeypoints] = {0, 15, 14, 17, 16, 5, 2, 6, 3, 7, 4, 11, 8, 12, 9, 13, 10};
const int kIdentity17[smpl::kCocoKeypoints] = {0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16};
const int kOpenPoseFeet[kFeet] = {19, 20, 21, 22, 23, 24};     // BODY_25 and BODY_25B alike
const int kHalpeFeet[kFeet] = {20, 22, 24, 21, 23, 25};        // Halpe-26 and Halpe-136 alike
const int kWholeBodyFeet[kFeet] = {17, 18, 19, 20, 21, 22};    // COCO-WholeBody: left big, small toe, heel, then right
const int kOpenPose134Feet[kFeet] = {18, 19, 20, 21, 22, 23};  // the same after the neck rtmlib inserts at 17
const int kNoFeet[kFeet] = {-1, -1, -1, -1, -1, -1};
// MediaPipe Pose (BlazePose 33): its eyes (not the inner or outer corners), ears, limbs; the
// feet: the foot tip (foot_index) as the big toe, no small toe, the heel.
const int kBlaze33OfCoco[smpl::kCocoKeypoints] = {0, 2, 5, 7, 8, 11, 12, 13, 14, 15, 16, 23, 24, 25, 26, 27, 28};
const int kBlaze33Feet[kFeet] = {31, -1, 29, 32, -1, 30};

struct Layout {
  KeypointFormat format;
  const char* name;
  int points;
  const int* coco;
  const int* feet;
  int head_top;
};
const Layout kLayouts[] = {
    {KeypointFormat::Coco17, "coco17", 17, kIdentity17, kNoFeet, -1},
    {KeypointFormat::Body25, "body25", 25, kBody25OfCoco, kOpenPoseFeet, -1},
    {KeypointFormat::Body25B, "body25b", 25, kIdentity17, kOpenPoseFeet, 18},
    {KeypointFormat::Coco18, "coco18", 18, kCoco18OfCoco, kNoFeet, -1},
    {KeypointFormat::Halpe26, "halpe26", 26, kIdentity17, kHalpeFeet, 17},
    {KeypointFormat::WholeBody133, "wholebody133", 133, kIdentity17, kWholeBodyFeet, -1},    // face 23-90, hands 91-132: not read
    {KeypointFormat::Halpe136, "halpe136", 136, kIdentity17, kHalpeFeet, 17},                // face 26-93, hands 94-135: not read
    {KeypointFormat::OpenPose134, "openpose134", 134, kCoco18OfCoco, kOpenPose134Feet, -1},  // face 24-91, hands 92-133: not read
    {KeypointFormat::BlazePose33, "blazepose33", 33, kBlaze33OfCoco, kBlaze33Feet, -1},      // mouth, hands, eye corners: not read
};
const Layout& layout(KeypointFormat f) {
  for (const Layout& l : kLayouts)
    if (l.format == f) return l;
  throw std::logic_error("keypoints: no layout for the automatic format");
}

// How many of a person's n points are the body: a whole-body layout's body and feet, which
// come first (its face and hands are not read, and their scores, SimCC maxima in RTMW and
// DWPose, run far above 1 where the body's are shares), else all n.
size_t body_points(size_t n) {
  for (const Layout& l : kLayouts)
    if (size_t(l.points) == n && n > 100) return size_t(*std::max_element(l.feet, l.feet + kFeet)) + 1;
  return n;
}

[[noreturn]] void bad(const std::string& path, const std::string& what) { throw nn::IoError(path + ": " + what); }

// What phd_fit reads instead of pictures: a detector's output, not the frames it was run on.
constexpr const char* kNotPictures =
    ": phd_fit reads a 2D detector's keypoints (OpenPose, mmpose, MediaPipe, ... run on the video's frames), and the frames "
    "themselves only for the overlays (--frames)";

// What a file that is no JSON text is, from its first bytes ("" when it is none of these):
// an image or a NumPy file given where the JSON goes ("1:1: expected a value" said nothing).
// *picture: it is an image or a video (what a detector runs on, not what it writes).
std::string binary_kind(const std::string& text, bool* picture) {
  *picture = true;
  if (text.compare(0, 8, "\x89PNG\r\n\x1a\n") == 0) return "a PNG image";
  if (text.compare(0, 3, "\xFF\xD8\xFF") == 0) return "a JPEG image";
  // Videos: ISO media (MP4, MOV, M4V: a box "ftyp" at byte 4), Matroska / WebM (EBML), AVI.
  if (text.size() >= 8 && text.compare(4, 4, "ftyp") == 0) return "a video (MP4 / MOV)";
  if (text.compare(0, 4, "\x1A\x45\xDF\xA3") == 0) return "a video (MKV / WebM)";
  if (text.size() >= 12 && text.compare(0, 4, "RIFF") == 0 && text.compare(8, 4, "AVI ") == 0) return "a video (AVI)";
  *picture = false;
  if (text.compare(0, 6, "\x93NUMPY") == 0) return "a NumPy .npy array";
  if (text.compare(0, 4, "PK\x03\x04") == 0) return "a ZIP archive (a NumPy .npz?)";
  if (text.size() > 8 && text[7] == '\0' && text[8] == '{') return "a safetensors file";  // its header length, then the header
  return "";
}

// A file whose text is not JSON at all (cut short, empty): in a folder of frames, the one
// frame is unreadable (read_keypoint_sequence), where a well-formed file of the wrong kind
// is an error.
struct MalformedJson : nn::IoError {
  using nn::IoError::IoError;
};

json::Value parse_text(const std::string& text, const std::string& path) {
  try {
    return json::Value::parse(text, path, /*allow_nonfinite=*/true);
  } catch (const json::Error& e) {
    bool picture = false;
    const std::string kind = binary_kind(text, &picture);
    if (!kind.empty()) throw nn::IoError(path + ": " + kind + ", not a JSON file" + (picture ? kNotPictures : ""));
    throw MalformedJson(std::string(e.what()) + " (malformed JSON)");
  }
}

// A person as the file holds it: points x (x, y, confidence), in the file's order.
struct RawPerson {
  std::vector<float> xyc;
  float bbox[4] = {0, 0, 0, 0};
  bool has_bbox = false;
  double score = std::nan("");
  int index = 0;
};
struct RawImage {
  std::string name;  // the image's name without extension
  std::string source;
  std::vector<RawPerson> people;
  std::string unreadable = {};  // why the file is not read (Keypoints2D::unreadable); left out where it was read
};

// A finite number that a float holds (points and boxes are kept as floats: 1e39 would be
// infinity there), or an IoError naming what it is.
double number(const std::string& path, const json::Value& v, const std::string& what) {
  if (!v.is_number()) bad(path, what + " is not a number");
  const double x = v.as_number();
  if (!std::isfinite(x)) bad(path, what + " is non-finite (" + (std::isnan(x) ? "NaN" : "infinity") + ")");
  if (std::fabs(x) > double(std::numeric_limits<float>::max()))
    bad(path, what + " is " + nn::number_text(x) + ", beyond any pixel coordinate or score (above 3.4e38, a float's range)");
  return x;
}

// A point's number written as missing: NaN (Python's json.dump of a NumPy NaN) or null (the
// exporters that keep to strict JSON). Such a point is absent (0, 0, confidence 0), as a NaN
// is in a NumPy array; infinity stays an error (no exporter's way of saying "not found").
bool missing_number(const json::Value& v) { return v.is_null() || (v.is_number() && std::isnan(v.as_number())); }

// A point's score as read: a negative one is a point not found (confidence 0), as detectors
// and converters write -1 for it and mmpose's SimCC decoding leaves <= 0 where nothing is found.
double seen_score(double c) { return std::max(c, 0.0); }

// MediaPipe's 33 landmarks written as x, y, z (its visibility left out): z is a depth about
// the hips, negative for about half the points, where a confidence is never negative (a
// missing point's -1 aside). Read as confidences, they would silently hide half the body.
// thirds: the third numbers as written (NaN for a missing point), of 33-point people;
// refused, naming `what` and saying how to write them instead (`instead`), when more than a
// quarter of the finite ones are negative.
void refuse_xyz_landmarks(const std::string& path, const std::vector<double>& thirds, const std::string& what, const char* instead) {
  size_t negative = 0, finite = 0;
  for (double c : thirds)
    if (std::isfinite(c)) ++finite, negative += c < 0 && c != -1;
  if (4 * negative > finite)
    bad(path, what + "33 points whose third number is negative for " + std::to_string(negative) + " of " + std::to_string(finite) +
                  ": MediaPipe's x, y, z rather than x, y, confidence? " + instead);
}
// One person's 33 points in JSON.
void refuse_xyz_landmarks(const std::string& path, const std::vector<double>& thirds, const std::string& what) {
  if (thirds.size() == 33)
    refuse_xyz_landmarks(path, thirds, what + ": ",
                         "Write x, y, visibility (or the landmarks as {\"x\", \"y\", \"z\", \"visibility\"} objects)");
}

// Flat [x, y, c] * n (a negative confidence is 0; confidences_to_shares scales the rest).
std::vector<float> flat_points(const std::string& path, const json::Value& arr, const std::string& what) {
  if (!arr.is_array()) bad(path, what + " is not an array");
  if (arr.size() % 3 != 0)
    bad(path, what + " has " + std::to_string(arr.size()) + " numbers, not a multiple of 3 ([x, y, score] per keypoint)");
  std::vector<float> out(arr.size());
  std::vector<double> thirds;
  for (size_t i = 0; i < arr.size(); ++i) {
    if (missing_number(arr[i - i % 3]) || missing_number(arr[i - i % 3 + 1]) || missing_number(arr[i - i % 3 + 2])) {
      out[i] = 0;  // absent
      if (i % 3 == 2) thirds.push_back(std::nan(""));
      continue;
    }
    const double v = number(path, arr[i], what + ": keypoint " + std::to_string(i / 3) + (i % 3 == 2 ? " score" : " coordinate"));
    out[i] = i % 3 == 2 ? float(seen_score(v)) : float(v);
    if (i % 3 == 2) thirds.push_back(v);
  }
  refuse_xyz_landmarks(path, thirds, what);
  return out;
}

// mmpose >= 1.0: "keypoints": [[x, y]] * n and "keypoint_scores": [n]. Without scores, a
// point [x, y, score] (rtmlib's keypoints and scores stacked, as exporters write them) has its
// score third; [x, y] alone is seen (confidence 1).
std::vector<float> pair_points(const std::string& path, const json::Value& kp, const json::Value* scores, const std::string& what) {
  if (!kp.is_array()) bad(path, what + " \"keypoints\" is not an array");
  if (scores && (!scores->is_array() || scores->size() != kp.size()))
    bad(path, what + " \"keypoint_scores\" must hold one score per keypoint (" + std::to_string(kp.size()) + ")");
  std::vector<float> out(kp.size() * 3);
  std::vector<double> thirds;  // the third numbers of [x, y, c] rows (no separate scores)
  for (size_t i = 0; i < kp.size(); ++i) {
    const json::Value& p = kp[i];
    if (!p.is_array() || p.size() < 2) bad(path, what + " keypoint " + std::to_string(i) + " is not [x, y]");
    const json::Value* sc = scores ? &(*scores)[i] : p.size() >= 3 ? &p[2] : nullptr;
    if (missing_number(p[0]) || missing_number(p[1]) || (sc && missing_number(*sc))) {
      if (!scores) thirds.push_back(std::nan(""));
      continue;  // absent: 0, 0, 0
    }
    out[3 * i] = float(number(path, p[0], what + " keypoint " + std::to_string(i) + " x"));
    out[3 * i + 1] = float(number(path, p[1], what + " keypoint " + std::to_string(i) + " y"));
    const double c = sc ? number(path, *sc, what + " keypoint " + std::to_string(i) + " score") : 1.0;
    out[3 * i + 2] = float(seen_score(c));
    if (!scores) thirds.push_back(sc ? c : 1.0);
  }
  refuse_xyz_landmarks(path, thirds, what);
  return out;
}

// MediaPipe's landmarks as JSON (protobuf's MessageToJson / MessageToDict of pose_landmarks,
// or the Tasks API's NormalizedLandmark objects): [{"x", "y", "z", "visibility"}] * n, the
// confidence "visibility" (else "presence", else 1); z is not read.
std::vector<float> landmark_points(const std::string& path, const json::Value& list, const std::string& what) {
  std::vector<float> out(list.size() * 3);
  for (size_t i = 0; i < list.size(); ++i) {
    const json::Value& o = list[i];
    const std::string w = what + " landmark " + std::to_string(i);
    if (!o.is_object()) bad(path, w + " is not an object {\"x\", \"y\", ...}");
    const json::Value *x = o.find("x"), *y = o.find("y");
    const json::Value* c = o.find("visibility") ? o.find("visibility") : o.find("presence");
    if (!x || !y) bad(path, w + " has no \"x\" and \"y\"");
    if (missing_number(*x) || missing_number(*y) || (c && missing_number(*c))) continue;  // absent
    out[3 * i] = float(number(path, *x, w + " x"));
    out[3 * i + 1] = float(number(path, *y, w + " y"));
    out[3 * i + 2] = float(seen_score(c ? number(path, *c, w + " visibility") : 1.0));
  }
  return out;
}

// The landmark lists of a MediaPipe file: {"landmark": [...]} (one person, protobuf), or
// {"landmarks" or "pose_landmarks": [...] (one person) or [[...], ...] (one per person)}.
// Null when the object holds none of these keys.
const json::Value* landmark_lists(const json::Value& js) {
  if (!js.is_object()) return nullptr;
  for (const char* k : {"landmark", "landmarks", "pose_landmarks"})
    if (const json::Value* v = js.find(k)) return v;
  return nullptr;
}

// "bbox": [x, y, w, h] (xywh) or [[x0, y0, x1, y1]] / [x0, y0, x1, y1, score] (corners).
void read_bbox(const std::string& path, const json::Value& bb, bool corners, const std::string& what, RawPerson& p,
               const char* key = "bbox") {
  const json::Value& b = bb.is_array() && bb.size() == 1 && bb[0].is_array() ? bb[0] : bb;
  if (!b.is_array() || b.size() < 4)
    bad(path, what + " \"" + key + "\" must be [x, y, w, h]" + (corners ? std::string(" or [[x0, y0, x1, y1]]") : ""));
  double v[4];
  for (int i = 0; i < 4; ++i) v[i] = number(path, b[size_t(i)], what + " \"" + key + "\"");
  // Five numbers are mmdet's [x0, y0, x1, y1, score] (mmpose 0.x's pose results carry the
  // detector's boxes so), read as corners when they are ordered as corners are; the score
  // stands for the person's unless a "score" is given.
  if (b.size() == 5 && &b == &bb && v[2] > v[0] && v[3] > v[1]) {
    corners = true;
    p.score = float(number(path, b[4], what + " \"" + key + "\" score"));
  }
  if (corners) {
    v[2] -= v[0];
    v[3] -= v[1];
  }
  for (int i = 0; i < 4; ++i) p.bbox[i] = float(v[i]);
  p.has_bbox = true;
}

void read_score(const std::string& path, const json::Value& o, const char* key, const std::string& what, RawPerson& p) {
  if (const json::Value* s = o.find(key)) p.score = number(path, *s, what + " \"" + key + "\"");
}

// An OpenPose person; false for the empty person Pose2Sim writes ({} or an empty array),
// and for null (a person or point list written by a script from Python's None).
bool openpose_person(const std::string& path, const json::Value& o, int index, RawPerson& p) {
  const std::string what = "person " + std::to_string(index);
  if (o.is_null()) return false;
  if (!o.is_object()) bad(path, what + " is not an object");
  const json::Value* arr = o.find("pose_keypoints_2d");
  if (!arr) {
    if (o.size() == 0) return false;
    bad(path, what + " has no \"pose_keypoints_2d\"");
  }
  if (arr->is_null() || (arr->is_array() && arr->size() == 0)) return false;
  // A list of [x, y, c] rows (scripts that write OpenPose's layout from a NumPy array), or
  // OpenPose's own flat list: "75 numbers, not a multiple of 3" said nothing of 25 rows.
  const bool rows = arr->is_array() && (*arr)[0].is_array();
  p.xyc = rows ? pair_points(path, *arr, nullptr, what + " pose_keypoints_2d") : flat_points(path, *arr, what + " pose_keypoints_2d");
  p.index = index;
  return true;
}

// A COCO-style person: {"keypoints": [51 or 78 numbers] | [[x, y]] with "keypoint_scores", "bbox", "score"}.
// The box is corners under mmpose >= 1.0 (mmpose1, or keypoints as [x, y] pairs: its
// inferencer writes a bare list of such people, "bbox": [[x0, y0, x1, y1]]), else x, y, w, h.
bool coco_person(const std::string& path, const json::Value& o, int index, bool mmpose1, RawPerson& p) {
  const std::string what = "person " + std::to_string(index);
  if (o.is_null()) return false;  // as OpenPose's
  if (!o.is_object()) bad(path, what + " is not an object");
  const json::Value* kp = o.find("keypoints");
  if (!kp) {
    if (o.size() == 0) return false;
    bad(path, what + " has no \"keypoints\"");
  }
  if (kp->is_null() || (kp->is_array() && kp->size() == 0)) return false;
  const bool pairs = kp->is_array() && (*kp)[0].is_array();
  p.xyc = pairs ? pair_points(path, *kp, o.find("keypoint_scores"), what) : flat_points(path, *kp, what + " keypoints");
  if (const json::Value* bb = o.find("bbox"))
    read_bbox(path, *bb, mmpose1 || pairs, what, p);
  else if (const json::Value* box = o.find("box"))  // AlphaPose's results: x, y, w, h
    read_bbox(path, *box, false, what, p, "box");
  read_score(path, o, "score", what, p);
  if (std::isnan(p.score)) read_score(path, o, "bbox_score", what, p);
  p.index = index;
  return true;
}

std::string stem(const std::string& path) {
  std::string n = path.substr(path.find_last_of('/') + 1);
  const size_t dot = n.rfind('.');
  if (dot != std::string::npos && dot > 0) n = n.substr(0, dot);
  const std::string op = "_keypoints";  // OpenPose's <image>_keypoints.json
  if (n.size() > op.size() && n.compare(n.size() - op.size(), op.size(), op) == 0) n.resize(n.size() - op.size());
  return n;
}

std::string image_key(const std::string& path, const json::Value& id) {
  if (id.is_string()) return stem(id.as_string());
  const double v = number(path, id, "\"image_id\"");
  // Printed whole, 1.4 and 0.6 were both image 1: their people merged into one frame.
  if (v != std::floor(v)) bad(path, "\"image_id\" " + nn::number_text(v) + " is not a whole number (nor an image's name)");
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.0f", v);
  return buf;
}

// COCO results (Detectron2, AlphaPose): [{"image_id", "keypoints", "score"}], many images.
std::vector<RawImage> results_images(const std::string& path, const json::Value& js) {
  std::map<std::string, RawImage> by_image;
  for (size_t i = 0; i < js.size(); ++i) {
    const json::Value& o = js[i];
    if (!o.is_object() || !o.find("image_id"))
      bad(path, "entry " + std::to_string(i) + " has no \"image_id\" (a COCO results file has one per entry)");
    const std::string key = image_key(path, o.at("image_id"));
    RawImage& im = by_image[key];
    RawPerson p;
    if (coco_person(path, o, int(im.people.size()), false, p)) im.people.push_back(std::move(p));
    im.name = key;
  }
  std::vector<RawImage> out;
  for (auto& kv : by_image) out.push_back(std::move(kv.second));
  std::sort(out.begin(), out.end(), [](const RawImage& a, const RawImage& b) { return natural_less(a.name, b.name); });
  for (RawImage& im : out) im.source = path + "#" + im.name;
  return out;
}

// mmpose >= 1.0: {"instance_info": [instance...]} or, for a video, [{"frame_id", "instances"}]
// (info: the array; its inferencer writes the video's array alone, without "instance_info").
std::vector<RawImage> mmpose_images(const std::string& path, const json::Value& info) {
  if (!info.is_array()) bad(path, "\"instance_info\" is not an array");
  const bool video = info.size() > 0 && info[0].is_object() && info[0].find("frame_id");
  std::vector<RawImage> out;
  const auto add_people = [&](const json::Value& list, RawImage& im) {
    if (!list.is_array()) bad(im.source, "\"instances\" is not an array");
    for (size_t i = 0; i < list.size(); ++i) {
      RawPerson p;
      if (coco_person(im.source, list[i], int(i), true, p)) im.people.push_back(std::move(p));
    }
  };
  if (!video) {
    out.emplace_back();
    out.back().name = stem(path);
    out.back().source = path;
    add_people(info, out.back());
    return out;
  }
  for (size_t f = 0; f < info.size(); ++f) {
    const json::Value& fr = info[f];
    if (!fr.is_object() || !fr.find("frame_id") || !fr.find("instances"))
      bad(path, "video frame entry " + std::to_string(f) + " needs \"frame_id\" and \"instances\"");
    RawImage im;
    im.name = image_key(path, fr.at("frame_id"));
    im.source = path + "#" + im.name;
    add_people(fr.at("instances"), im);
    out.push_back(std::move(im));
  }
  std::sort(out.begin(), out.end(), [](const RawImage& a, const RawImage& b) { return natural_less(a.name, b.name); });
  return out;
}

// An OpenPose frame {"people": [...]}, the image name and source given.
RawImage openpose_image(const json::Value& js, const std::string& name, const std::string& source) {
  const json::Value& people = js.at("people");
  if (!people.is_array()) bad(source, "\"people\" is not an array");
  RawImage im{name, source, {}};
  for (size_t i = 0; i < people.size(); ++i) {
    RawPerson p;
    if (openpose_person(source, people[i], int(i), p)) im.people.push_back(std::move(p));
  }
  return im;
}

// AlphaPose --format open's one file: an OpenPose frame per image, keyed by the image's name
// ({"1.jpg": {"version": "AlphaPose v0.3", "people": [...]}, ...}; sep-json/ holds the same
// frames one file each). True when every member is such a frame.
bool openpose_frames_by_image(const json::Value& js) {
  if (!js.is_object() || js.members().empty()) return false;
  for (const auto& m : js.members())
    if (!m.second.is_object() || !m.second.find("people")) return false;
  return true;
}

RawImage landmark_image(const std::string& path, const json::Value& lists) {
  RawImage im{stem(path), path, {}};
  if (!lists.is_array()) bad(path, "the landmarks are not a list");
  const bool many = lists.size() > 0 && lists[0].is_array();
  for (size_t i = 0; i < (many ? lists.size() : size_t(lists.size() > 0)); ++i) {
    const json::Value& one = many ? lists[i] : lists;
    if (!one.is_array()) bad(path, "person " + std::to_string(i) + "'s landmarks are not a list");
    if (one.size() == 0) continue;
    RawPerson p;
    p.xyc = landmark_points(path, one, "person " + std::to_string(i));
    p.index = int(i);
    im.people.push_back(std::move(p));
  }
  return im;
}

// What an object that is no keypoint file looks like, as a hint ("" when nothing known): a
// camera or a subject file in the folder of keypoint files (phd_fit's own inputs beside them).
std::string what_else(const json::Value& js) {
  if ((js.find("fx") || js.find("K")) && js.find("width"))
    return ": a camera file? Give it as --camera, and the keypoint files alone as --keypoints (a file, or a folder of them)";
  if (js.find("height") && js.find("weight"))
    return ": a subject file? Give it as --subject, and the keypoint files alone as --keypoints (a file, or a folder of them)";
  return "";
}

std::vector<RawImage> raw_images(const std::string& text, const std::string& path) {
  const json::Value js = parse_text(text, path);
  if (js.is_object() && js.find("people")) return {openpose_image(js, stem(path), path)};  // OpenPose
  if (openpose_frames_by_image(js)) {
    std::vector<RawImage> out;
    for (const auto& m : js.members()) out.push_back(openpose_image(m.second, stem(m.first), path + "#" + stem(m.first)));
    std::sort(out.begin(), out.end(), [](const RawImage& a, const RawImage& b) { return natural_less(a.name, b.name); });
    return out;
  }
  if (js.is_object() && js.find("instance_info")) return mmpose_images(path, js.at("instance_info"));
  if (const json::Value* lm = landmark_lists(js)) return {landmark_image(path, *lm)};  // MediaPipe
  if (js.is_array() && js.size() > 0 && js[0].is_object() && js[0].find("frame_id") && js[0].find("instances"))
    return mmpose_images(path, js);  // MMPoseInferencer's video predictions
  if (js.is_array() && js.size() > 0 && js[0].is_object() && js[0].find("image_id")) return results_images(path, js);
  RawImage im{stem(path), path, {}};
  if (js.is_array()) {
    for (size_t i = 0; i < js.size(); ++i) {
      RawPerson p;
      if (coco_person(path, js[i], int(i), false, p)) im.people.push_back(std::move(p));
    }
  } else if (js.is_object()) {
    if (js.find("settings") && js.find("frames") && js.find("subject"))
      bad(path, "a phd_fit results.json (its output), not a keypoint file: give the detector's files the fit read");
    if (!js.find("keypoints")) {  // e.g. a camera file among the keypoint files
      std::string keys;
      for (size_t i = 0; i < js.members().size() && i < 6; ++i) keys += (i ? ", " : "") + js.members()[i].first;
      bad(path,
          "not a keypoint file: an object with none of \"people\" (OpenPose), \"instance_info\" (mmpose), \"landmark(s)\" "
          "(MediaPipe) and \"keypoints\" (COCO)" +
              (keys.empty() ? std::string(" (it is empty)") : "; its keys: " + keys + (js.members().size() > 6 ? ", ..." : "")) +
              what_else(js));
    }
    RawPerson p;
    if (coco_person(path, js, 0, false, p)) im.people.push_back(std::move(p));
  } else {
    bad(path, "neither a COCO keypoint list, an mmpose prediction, a COCO results list nor an OpenPose file");
  }
  return {im};
}

// The last digit run of a name (cam01.0042: 42, at 6, 4 digits); false when there is none or
// it is too long for a number (over 15 digits).
struct NameNumber {
  size_t first = 0, digits = 0;
  long long value = 0;
};
bool last_number(const std::string& n, NameNumber* out) {
  const size_t last = n.find_last_of("0123456789");
  if (last == std::string::npos) return false;
  size_t first = last;
  while (first > 0 && std::isdigit(static_cast<unsigned char>(n[first - 1]))) --first;
  const size_t digits = last - first + 1;
  if (digits > 15) return false;
  *out = {first, digits, std::stoll(n.substr(first, digits))};
  return true;
}

// Items numbered as a video's frames with some numbers missing (numbers[i] is items[i]'s):
// when the numbers rise strictly and span at most twice their count plus 10 (the subject
// found in about half the frames or more, or a short clip with a run of empty ones), each
// missing number gets the item missing(its digits, zero-padded to width), in order.
// Returns how many were filled (0: left as they are).
template <typename T, typename Missing>
int fill_numbered_gaps(std::vector<T>& items, const std::vector<long long>& numbers, int width, Missing missing) {
  if (numbers.size() < 2) return 0;
  for (size_t i = 1; i < numbers.size(); ++i)
    if (numbers[i] <= numbers[i - 1]) return 0;  // repeated (the names are in natural order)
  const long long count = static_cast<long long>(numbers.size()), span = numbers.back() - numbers.front() + 1;
  if (span == count || span > 2 * count + 10) return 0;
  std::vector<T> out;
  out.reserve(size_t(span));
  size_t next = 0;
  for (long long id = numbers.front(); id <= numbers.back(); ++id) {
    if (numbers[next] == id) {
      out.push_back(std::move(items[next++]));
      continue;
    }
    char digits[32];
    std::snprintf(digits, sizeof digits, "%0*lld", width, id);
    out.push_back(missing(std::string(digits)));
  }
  items = std::move(out);
  return int(span - count);
}

// A many-image file's images as a video's frames when the ids are its frame numbers:
// detectors leave out the images with nobody (COCO results from Detectron2 or AlphaPose,
// mmpose's video predictions), so ids 0, 1, 2, 4 are five frames of which frame 3 had nobody,
// not four neighbours for the sequence stage. The ids are frame numbers when every one is a
// whole number (digits only: a JSON integer, or an image name such as 000123.jpg) and they
// pass fill_numbered_gaps' rule. A COCO image set's ids are far sparser (val2017: 5,000 ids
// over 139 to 581,781, a span of 116 times the count) and stay as they are. Each missing id
// becomes a frame with nobody (as OpenPose's "people": []), named like the others
// (zero-padded alike when every name has the same length); returns how many were filled.
int fill_missing_ids(std::vector<RawImage>& images, const std::string& path) {
  std::vector<long long> ids;
  const size_t width = images.empty() ? 0 : images[0].name.size();
  bool same_width = true;
  for (const RawImage& im : images) {
    const std::string& n = im.name;
    if (n.empty() || n.size() > 15 || n.find_first_not_of("0123456789") != std::string::npos) return 0;
    ids.push_back(std::stoll(n));
    same_width = same_width && n.size() == width;
  }
  return fill_numbered_gaps(images, ids, same_width ? int(width) : 0, [&](const std::string& name) {
    return RawImage{name, path + "#" + name, {}};
  });
}

// A folder of one file per frame whose names number the frames (cam01.0000, frame_12,
// 000123_keypoints) with some numbers missing: a pipeline that writes a file only where it
// found someone, or frames deleted by hand. When the names are alike but for their last run
// of digits and those pass fill_numbered_gaps' rule, each missing number becomes a frame
// with nobody, named like the others, so that the video keeps its timing (the sequence
// stage's neighbours, the animation's frames). Returns how many were filled.
int fill_missing_files(std::vector<std::vector<RawImage>>& files, const std::string& dir) {
  std::string head, tail;
  std::vector<long long> numbers;
  size_t width = 0;
  bool same_width = true;
  for (const auto& f : files) {
    if (f.size() != 1) return 0;  // a file of several images (their own ids decide)
    const std::string& n = f[0].name;
    NameNumber num;
    if (!last_number(n, &num)) return 0;
    const size_t end = num.first + num.digits;
    if (numbers.empty()) head = n.substr(0, num.first), tail = n.substr(end), width = num.digits;
    if (n.substr(0, num.first) != head || n.substr(end) != tail) return 0;
    numbers.push_back(num.value);
    same_width = same_width && num.digits == width;
  }
  return fill_numbered_gaps(files, numbers, same_width ? int(width) : 0, [&](const std::string& digits) {
    const std::string name = head + digits + tail;
    return std::vector<RawImage>{RawImage{name, dir + "/" + name + " (no file)", {}}};
  });
}

// Above this a video's largest confidence is a percent. Scores a little above 1 are shares
// that overshoot (RTMPose's SimCC scores reach 1.1, Detectron2's normalised heatmap scores 5
// and more: mmpose issues 2755, 3122; detectron2 4422), while a percent video's best point is
// well above 50 (the real OpenPose videos in examples/ and ../shared score 0.72 to 0.85 at best).
constexpr float kPercentAbove = 50;

// Every confidence as a share of 1, decided per video (a folder, or one file) from the
// largest of the body points' (body_points): up to 1 as it is; up to kPercentAbove a share
// that overshoots, read as 1; up to 100, with most seen body points above 1 too, a percent
// (OpenPose-like exporters that write 0-100), divided by 100 (a few stray ones up to 100 in
// a video of shares: read as 1); above 100 an error naming the file. The note says what was
// done ("" when nothing).
std::string confidences_to_shares(std::vector<std::vector<RawImage>>& files) {
  float top = 0;
  std::string where;
  long long positive = 0, above_one = 0;
  for (const auto& f : files)
    for (const RawImage& im : f)
      for (const RawPerson& p : im.people)
        for (size_t k = 0; k < body_points(p.xyc.size() / 3); ++k) {
          const float c = p.xyc[3 * k + 2];
          positive += c > 0;
          above_one += c > 1;
          if (c > top) {
            top = c;
            where = im.source + ": person " + std::to_string(p.index) + " point " + std::to_string(k);
          }
        }
  if (top <= 1) return "";
  if (top > 100)
    throw nn::IoError(where + " has the confidence " + nn::number_text(top) +
                      ": above 100, neither a share of 1 nor a percent (confidences are in [0, 1], or [0, 100] as percent)");
  // Percent when most seen points are above 1 too (in percent every point that is seen
  // is); a few stray ones above 50 in a video of shares are shares that overshoot.
  const bool percent = top > kPercentAbove && 2 * above_one >= positive;
  for (auto& f : files)
    for (RawImage& im : f)
      for (RawPerson& p : im.people)
        for (size_t k = 2; k < p.xyc.size(); k += 3) p.xyc[k] = percent ? p.xyc[k] / 100 : std::min(p.xyc[k], 1.f);
  return percent ? "confidences read as percent (the largest is " + nn::number_text(top) + "), divided by 100"
                 : std::to_string(above_one) + " confidences above 1 (the largest is " + nn::number_text(top) + ") read as 1";
}

// No detector writes a point this far from its image: pixels of the largest sensors run to
// 1e4-1e5, normalised coordinates to about 1.
constexpr double kFarCoordinate = 1e7;

// An IoError naming the first seen point (confidence > 0) of any person beyond
// kFarCoordinate on either axis: a corrupt file (or a wrong unit), which as data would throw
// the body anywhere and, before that, the person's box and the layout's geometry with it.
void refuse_far_points(const std::vector<std::vector<RawImage>>& files) {
  for (const auto& f : files)
    for (const RawImage& im : f)
      for (const RawPerson& p : im.people)
        for (size_t k = 0; k + 2 < p.xyc.size(); k += 3)
          if (p.xyc[k + 2] > 0 && (std::fabs(p.xyc[k]) > kFarCoordinate || std::fabs(p.xyc[k + 1]) > kFarCoordinate))
            bad(im.source, "person " + std::to_string(p.index) + " point " + std::to_string(k / 3) + " is at (" +
                               nn::number_text(p.xyc[k]) + ", " + nn::number_text(p.xyc[k + 1]) +
                               "), beyond 1e7 from any image (a corrupt file, or not pixels?)");
}

// The layouts a person of this many points can be in (two for 25).
KeypointFormat format_of_count(const std::string& path, int points) {
  switch (points) {
    case 17: return KeypointFormat::Coco17;
    case 18: return KeypointFormat::Coco18;
    case 25: return KeypointFormat::Auto;  // BODY_25 or BODY_25B: the geometry tells
    case 26: return KeypointFormat::Halpe26;
    case 33: return KeypointFormat::BlazePose33;
    case 133: return KeypointFormat::WholeBody133;
    case 134: return KeypointFormat::OpenPose134;
    case 136: return KeypointFormat::Halpe136;
    default:
      bad(path, "a person has " + std::to_string(points * 3) + " numbers (" + std::to_string(points) +
                    " keypoints); expected 51 (COCO-17), 54 (OpenPose COCO-18), 75 (OpenPose BODY_25 / BODY_25B), 78 (Halpe-26), "
                    "99 (MediaPipe Pose / BlazePose, 33 keypoints), 399 (COCO-WholeBody, 133 keypoints), 402 (its OpenPose order, 134: "
                    "DWPose / rtmlib to_openpose) or 408 "
                    "(Halpe-136)");
  }
}

// +1: the person looks like BODY_25, -1: like BODY_25B, 0: cannot tell. Three cues, each
// decisive where its points are seen, and each a ratio of distances, so that pixels and
// coordinates normalised to the image read alike:
//   BODY_25's 15, 16 are the eyes by the nose (0), BODY_25B's the ankles;
//   BODY_25's 8 is the mid-hip between the hips 9 and 12, BODY_25B's 8 an elbow;
//   BODY_25B's 17 is the neck between the shoulders 5 and 6 (0.4 shoulder widths off at most
//   in the real Pose2Sim videos), BODY_25's 17 an ear, far from the middle of the upper arm
//   5-6 (1.2 upper arms and more): the cue an upper body alone (legs out of the frame) gives.
int body25_vote(const RawPerson& p) {
  const auto at = [&](int i) { return &p.xyc[size_t(i) * 3]; };
  const auto seen = [&](int i) { return at(i)[2] > 0.3f; };
  float lo[2] = {1e30f, 1e30f}, hi[2] = {-1e30f, -1e30f};
  int n = 0;
  for (int i = 0; i < 25; ++i)
    if (seen(i))
      for (int d = 0; d < 2; ++d) lo[d] = std::min(lo[d], at(i)[d]), hi[d] = std::max(hi[d], at(i)[d]), n += d == 0;
  const double scale = std::max(hi[0] - lo[0], hi[1] - lo[1]);
  // Too small to tell: under 10 pixels, or 1 % of the image (10 pixels of a 1000-pixel
  // image) when every seen point lies in the normalised window (normalised_coordinates).
  const bool unit = lo[0] >= kNormalisedLo && lo[1] >= kNormalisedLo && hi[0] <= kNormalisedHi && hi[1] <= kNormalisedHi;
  if (n < 6 || !(scale > (unit ? 0.01 : 10))) return 0;
  const auto dist = [&](int a, const float* b) { return std::hypot(double(at(a)[0] - b[0]), double(at(a)[1] - b[1])); };
  const auto mid = [&](int a, int b, float m[2]) {
    for (int d = 0; d < 2; ++d) m[d] = 0.5f * (at(a)[d] + at(b)[d]);
  };
  int vote = 0;
  double eye = 0;
  int eyes = 0;
  for (int j : {15, 16})
    if (seen(0) && seen(j)) eye += dist(j, at(0)) / scale, ++eyes;
  if (eyes) vote += eye / eyes < 0.25 ? 1 : eye / eyes > 0.45 ? -1 : 0;
  float m[2];
  if (seen(8) && seen(9) && seen(12)) {
    mid(9, 12, m);
    const double h = dist(8, m) / scale;
    vote += h < 0.1 ? 1 : h > 0.2 ? -1 : 0;
  }
  if (seen(17) && seen(5) && seen(6) && dist(5, at(6)) > 0.1 * scale) {  // the shoulders (or upper arm) not seen end-on
    mid(5, 6, m);
    const double neck = dist(17, m) / dist(5, at(6));
    vote += neck < 0.6 ? -1 : neck > 0.9 ? 1 : 0;
  }
  return vote > 0 ? 1 : vote < 0 ? -1 : 0;
}

// The layout of a set of files (a folder is decided as a whole); note says how.
KeypointFormat decide_format(const std::vector<std::vector<RawImage>>& files, KeypointFormat requested, std::string* note) {
  KeypointFormat counted = KeypointFormat::Coco17;
  bool any = false, usable = false;  // usable: a person with two points seen, as convert needs
  std::string first_source;
  int first_points = 0;
  for (const auto& f : files)
    for (const RawImage& im : f)
      for (const RawPerson& p : im.people) {
        int seen = 0;
        for (size_t k = 2; k < p.xyc.size(); k += 3) seen += p.xyc[k] > 0;
        usable = usable || seen >= 2;
        const KeypointFormat c = format_of_count(im.source, int(p.xyc.size() / 3));
        if (any && c != counted)
          bad(im.source, "person " + std::to_string(p.index) + " has " + std::to_string(p.xyc.size()) + " numbers where " + first_source +
                             " has another layout: one layout per video");
        if (!any) first_source = im.source, first_points = int(p.xyc.size() / 3);
        counted = c;
        any = true;
      }
  if (!any) {  // nobody in any frame: nothing to decide
    *note = requested == KeypointFormat::Auto ? "no person in any frame" : format_name(requested);
    return requested == KeypointFormat::Auto ? KeypointFormat::Coco17 : requested;
  }
  if (requested != KeypointFormat::Auto) {
    const bool fits = counted == KeypointFormat::Auto ? (requested == KeypointFormat::Body25 || requested == KeypointFormat::Body25B)
                                                      : counted == requested;
    if (!fits) {
      const int n = layout(requested).points;
      const std::string fit = counted == KeypointFormat::Auto ? "body25 or body25b" : format_name(counted);
      bad(first_source, std::string("--keypoint-format ") + format_name(requested) + " needs " + std::to_string(n) + " keypoints (" +
                            std::to_string(3 * n) + " numbers) per person; this file's have " + std::to_string(first_points) +
                            ", which is " + fit + " (give auto or " + fit + ")");
    }
    *note = std::string(format_name(requested)) + " (as given)";
    return requested;
  }
  if (counted != KeypointFormat::Auto) {
    *note = std::string(format_name(counted)) + " (from the number of keypoints)";
    return counted;
  }
  // BODY_25 or BODY_25B: each file votes with its people, the majority decides.
  int v25 = 0, v25b = 0;
  std::string first25, first25b;
  for (const auto& f : files)
    for (const RawImage& im : f) {
      int v = 0;
      for (const RawPerson& p : im.people) v += body25_vote(p);
      if (v > 0 && v25++ == 0) first25 = im.source;
      if (v < 0 && v25b++ == 0) first25b = im.source;
    }
  if (v25 == 0 && v25b == 0 && !usable) {
    // Every person all zeros, or one point at most (OpenPose writes nobody so too): no person
    // in any frame, which the fit says naming the folder, rather than a layout nothing could tell.
    *note = "OpenPose, 75 numbers: no person in any frame (none with two keypoints seen), no layout to tell (read as body25)";
    return KeypointFormat::Body25;
  }
  if (v25 == 0 && v25b == 0)
    bad(first_source,
        "75 numbers per person, but no frame shows whether they are OpenPose BODY_25 or BODY_25B (neither nose and eyes, hips, nor "
        "neck and shoulders seen): give --keypoint-format body25 or body25b");
  const bool is25 = v25 > v25b;
  const int minority = is25 ? v25b : v25;
  if (minority > (v25 + v25b) / 20)  // 5 % of the files may be too odd to read
    bad(is25 ? first25b : first25, std::string("looks like OpenPose ") + (is25 ? "BODY_25B" : "BODY_25") + " where " +
                                       std::to_string(is25 ? v25 : v25b) + " other files look like " + (is25 ? "BODY_25" : "BODY_25B") +
                                       ": give --keypoint-format body25 or body25b");
  char buf[160];
  std::snprintf(buf, sizeof buf, "%s (OpenPose, 75 numbers; told from the geometry: %d of %d files with the body seen)",
                is25 ? "body25" : "body25b", is25 ? v25 : v25b, v25 + v25b);
  *note = buf;
  return is25 ? KeypointFormat::Body25 : KeypointFormat::Body25B;
}

// The tight box of the points with positive confidence; false if fewer than 2.
bool points_box(const float* xyc, int n, float box[4]) {
  float lo[2] = {1e30f, 1e30f}, hi[2] = {-1e30f, -1e30f};
  int count = 0;
  for (int i = 0; i < n; ++i) {
    if (!(xyc[3 * i + 2] > 0)) continue;
    ++count;
    for (int d = 0; d < 2; ++d) lo[d] = std::min(lo[d], xyc[3 * i + d]), hi[d] = std::max(hi[d], xyc[3 * i + d]);
  }
  if (count < 2) return false;
  box[0] = lo[0], box[1] = lo[1], box[2] = hi[0] - lo[0], box[3] = hi[1] - lo[1];
  return true;
}

// NumPy keypoints (.npy, or an .npz with one array or a "keypoints" one, and optionally
// "scores" / "confidence" / "keypoint_scores"): [frames, K, 2 or 3], [frames, people, K, 2
// or 3], or [K, 2 or 3] for one image; confidences 1 where the array has none. A point with
// a non-finite number is absent (NumPy's way of writing a missing point), and so is one at
// exactly (0, 0) when there is no confidence to say otherwise: detectors write (0, 0) for a
// point they did not find (OpenPose with confidence 0), and read as seen it would pull the
// body to the image corner. A person with none present is nobody. Frames are named by their
// index, zero-padded to six digits.
std::vector<RawImage> array_images(const std::string& path) {
  npz::Array xy, conf;
  bool has_conf = false;
  const bool is_npz = path.size() > 4 && path.compare(path.size() - 4, 4, ".npz") == 0;
  if (is_npz) {
    const npz::NpzFile z = npz::NpzFile::load(path);
    const std::vector<std::string> keys = z.keys();
    std::string names;
    for (const std::string& k : keys) names += (names.empty() ? "" : ", ") + k;
    const npz::Array* a = keys.size() == 1 ? z.find(keys[0]) : nullptr;
    for (const char* k : {"keypoints", "keypoints_2d", "kpts", "poses_2d"})
      if (!a) a = z.find(k);
    if (!a) bad(path, "no keypoint array: give one array, or one named \"keypoints\" (it holds " + names + ")");
    xy = *a;
    for (const char* k : {"scores", "confidence", "keypoint_scores"})
      if (const npz::Array* c = z.find(k); c && !has_conf) conf = *c, has_conf = true;
  } else {
    xy = npz::parse_npy(nn::read_file(path), path);
  }
  // A mask (np.save of `kp > 0`, say) holds no coordinates: read as 0 and 1 it looked normalised.
  if (xy.dtype == npz::DType::b1 || (has_conf && conf.dtype == npz::DType::b1))
    bad(path, "a boolean array holds no keypoints: give the coordinates (and confidences) as numbers");
  std::vector<int64_t> sh = xy.shape;
  if (sh.size() == 2) sh.insert(sh.begin(), 1);      // one image
  if (sh.size() == 3) sh.insert(sh.begin() + 1, 1);  // one person per frame
  auto shape_text = [&] {
    std::string t;
    for (int64_t d : xy.shape) t += (t.empty() ? "" : ", ") + std::to_string(d);
    return "(" + t + ")";
  };
  // MediaPipe's landmarks saved whole are 33 x (x, y, z, visibility): z is not read.
  const bool mediapipe = sh.size() == 4 && sh[3] == 4 && sh[2] == 33;
  if (sh.size() != 4 || (sh[3] != 2 && sh[3] != 3 && !mediapipe) || sh[2] < 1)
    bad(path,
        "a keypoint array is [frames, K, 2 or 3] or [frames, people, K, 2 or 3] (or MediaPipe's [frames, 33, 4]: x, y, z, "
        "visibility); this one is " +
            shape_text());
  const int64_t T = sh[0], P = sh[1], K = sh[2], C = sh[3];
  if (T * P * K > (int64_t(1) << 28)) bad(path, "the keypoint array " + shape_text() + " is too large");
  if (has_conf && conf.numel() != T * P * K)
    bad(path, "the confidences hold " + std::to_string(conf.numel()) + " numbers for " + std::to_string(T * P * K) + " points");
  // One confidence per point in the points' order: the keypoints' shape but its last axis,
  // axes of 1 aside ([frames, 1, K] or [frames, K, 1] for [frames, K, 2]). The same count in
  // another shape ([K, frames]: a transposed array) would give each point another's confidence.
  std::vector<int64_t> per_point(xy.shape.begin(), xy.shape.end() - 1);
  const auto squeezed = [](std::vector<int64_t> s) {
    s.erase(std::remove(s.begin(), s.end(), int64_t(1)), s.end());
    return s;
  };
  if (has_conf && squeezed(conf.shape) != squeezed(per_point)) {
    std::string want;
    for (int64_t d : per_point) want += (want.empty() ? "" : ", ") + std::to_string(d);
    std::string got;
    for (int64_t d : conf.shape) got += (got.empty() ? "" : ", ") + std::to_string(d);
    bad(path, "the confidences are (" + got + "), the keypoints " + shape_text() + ": one confidence per point is (" + want +
                  ") (a transposed array?)");
  }
  if (has_conf && C >= 3) bad(path, "both a third coordinate and a confidence array: give one");
  std::vector<float> v = xy.to_f32();
  // An integer array's third column is no confidence in [0, 1] (cast to int, every one would
  // be 0 or 1): it is read as COCO's visibility flag (0 not labelled, 1 labelled but hidden,
  // 2 seen), every labelled point at confidence 1; other values are refused.
  const bool integer = xy.dtype != npz::DType::f4 && xy.dtype != npz::DType::f8;
  if (integer && C == 4) bad(path, "an integer array of MediaPipe landmarks (x, y, z, visibility): store them as floats");
  if (integer && C == 3)
    for (size_t i = 2; i < v.size(); i += 3) {
      if (v[i] != 0 && v[i] != 1 && v[i] != 2)
        bad(path, "an integer keypoint array's third column holds " + std::to_string(long(v[i])) +
                      ": it is read as a visibility flag (0, 1 or 2); store confidences as floats");
      v[i] = v[i] > 0 ? 1.f : 0.f;
    }
  // MediaPipe's landmarks saved as x, y, z (its visibility left out), over the whole array.
  if (K == 33 && C == 3 && !integer) {
    std::vector<double> thirds;
    for (size_t i = 2; i < v.size(); i += 3) thirds.push_back(v[i]);
    refuse_xyz_landmarks(path, thirds, "", "Save x, y, z, visibility ([frames, 33, 4]) or x, y, visibility");
  }
  const std::vector<float> cv = has_conf ? conf.to_f32() : std::vector<float>();
  std::vector<RawImage> out(static_cast<size_t>(T));
  for (int64_t t = 0; t < T; ++t) {
    char name[32];
    std::snprintf(name, sizeof name, "%06lld", static_cast<long long>(t));
    out[size_t(t)].name = name;
    out[size_t(t)].source = path + "#" + name;
    for (int64_t p = 0; p < P; ++p) {
      RawPerson r;
      r.index = int(p);
      r.xyc.assign(size_t(K) * 3, 0.f);
      int present = 0;
      for (int64_t k = 0; k < K; ++k) {
        const int64_t i = (t * P + p) * K + k;
        const float x = v[size_t(i * C)], y = v[size_t(i * C + 1)];
        const float c = C >= 3 ? v[size_t(i * C + C - 1)] : has_conf ? cv[size_t(i)] : 1.f;
        if (!std::isfinite(x) || !std::isfinite(y) || !std::isfinite(c)) continue;  // absent
        if (C == 2 && !has_conf && x == 0 && y == 0) continue;                      // undetected, not the corner
        r.xyc[size_t(k) * 3] = x, r.xyc[size_t(k) * 3 + 1] = y, r.xyc[size_t(k) * 3 + 2] = float(seen_score(c));
        present += c > 0;
      }
      if (present > 0) out[size_t(t)].people.push_back(std::move(r));
    }
  }
  return out;
}

// Two files of a folder for one image (000002.json beside OpenPose's 000002_keypoints.json,
// or the same image id in two results files): the video would show that frame twice.
void refuse_repeated_frames(const std::vector<std::vector<RawImage>>& files) {
  std::map<std::string, std::string> source_of;
  for (const auto& f : files)
    for (const RawImage& im : f) {
      const auto [at, fresh] = source_of.emplace(im.name, im.source);
      if (!fresh)
        bad(im.source, "a second file for image " + im.name + " (the first: " + at->second +
                           "): one file per frame (a copy, or two videos in one folder?)");
    }
}

// The frame in the common layout; people with no confident point are dropped.
Keypoints2D convert(const RawImage& im, KeypointFormat f) {
  const Layout& L = layout(f);
  Keypoints2D k;
  k.source = im.source;
  k.image = im.name;
  k.unreadable = im.unreadable;
  k.format = f;
  for (const RawPerson& r : im.people) {
    Person p;
    for (int c = 0; c < smpl::kCocoKeypoints; ++c)
      for (int d = 0; d < 3; ++d) p.coco[3 * c + d] = r.xyc[size_t(L.coco[c]) * 3 + size_t(d)];
    for (int c = 0; c < kFeet; ++c)
      for (int d = 0; d < 3; ++d) p.feet[3 * c + d] = L.feet[c] < 0 ? 0.f : r.xyc[size_t(L.feet[c]) * 3 + size_t(d)];
    for (int d = 0; d < 3; ++d) p.head_top[d] = L.head_top < 0 ? 0.f : r.xyc[size_t(L.head_top) * 3 + size_t(d)];
    float box[4];
    if (!points_box(p.coco, smpl::kCocoKeypoints, box)) continue;  // nobody usable
    p.detector_bbox = r.has_bbox;
    std::copy(r.has_bbox ? r.bbox : box, (r.has_bbox ? r.bbox : box) + 4, p.bbox);
    double mean = 0;
    for (int c = 0; c < smpl::kCocoKeypoints; ++c) mean += p.coco[3 * c + 2] / smpl::kCocoKeypoints;
    p.score = float(std::isnan(r.score) ? mean : r.score);
    p.detector_score = !std::isnan(r.score);
    p.index = r.index;
    k.people.push_back(p);
  }
  k.select_highest();
  return k;
}

}  // namespace

bool keypoints_on_a_line(const float* coco) {
  double n = 0, mx = 0, my = 0;
  for (int c = 0; c < smpl::kCocoKeypoints; ++c)
    if (coco[3 * c + 2] > 0) ++n, mx += coco[3 * c], my += coco[3 * c + 1];
  if (n < 5) return false;
  mx /= n, my /= n;
  double sxx = 0, syy = 0, sxy = 0;
  for (int c = 0; c < smpl::kCocoKeypoints; ++c) {
    if (!(coco[3 * c + 2] > 0)) continue;
    const double dx = coco[3 * c] - mx, dy = coco[3 * c + 1] - my;
    sxx += dx * dx, syy += dy * dy, sxy += dx * dy;
  }
  const double mean = 0.5 * (sxx + syy), root = std::sqrt(0.25 * (sxx - syy) * (sxx - syy) + sxy * sxy);
  const double major = mean + root, minor = std::max(0.0, mean - root);
  return minor <= 0.02 * 0.02 * major;
}

bool natural_less(const std::string& a, const std::string& b) {
  size_t i = 0, j = 0;
  while (i < a.size() && j < b.size()) {
    if (std::isdigit(static_cast<unsigned char>(a[i])) && std::isdigit(static_cast<unsigned char>(b[j]))) {
      size_t i2 = i, j2 = j;
      while (i2 < a.size() && std::isdigit(static_cast<unsigned char>(a[i2]))) ++i2;
      while (j2 < b.size() && std::isdigit(static_cast<unsigned char>(b[j2]))) ++j2;
      const std::string da = a.substr(i, i2 - i), db = b.substr(j, j2 - j);
      const std::string ta = da.substr(std::min(da.find_first_not_of('0'), da.size())),
                        tb = db.substr(std::min(db.find_first_not_of('0'), db.size()));
      if (ta.size() != tb.size()) return ta.size() < tb.size();
      if (ta != tb) return ta < tb;
      i = i2;
      j = j2;
    } else {
      if (a[i] != b[j]) return a[i] < b[j];
      ++i;
      ++j;
    }
  }
  return a.size() - i < b.size() - j;
}

const char* format_name(KeypointFormat f) { return f == KeypointFormat::Auto ? "auto" : layout(f).name; }

KeypointFormat parse_format(const std::string& s) {
  if (s == "auto") return KeypointFormat::Auto;
  for (const Layout& l : kLayouts)
    if (s == l.name) return l.format;
  std::string names = "auto";
  for (const Layout& l : kLayouts) names += std::string(", ") + l.name;
  throw std::invalid_argument("unknown keypoint format \"" + s + "\" (" + names + ")");
}

bool normalised_coordinates(const std::vector<Keypoints2D>& frames) {
  int seen = 0;
  auto inside = [&](const float* pts, int n) {
    for (int k = 0; k < n; ++k) {
      const float* p = pts + k * 3;
      if (!(p[2] > 0)) continue;
      if (!(p[0] >= kNormalisedLo && p[0] <= kNormalisedHi && p[1] >= kNormalisedLo && p[1] <= kNormalisedHi)) return false;
      ++seen;
    }
    return true;
  };
  for (const Keypoints2D& f : frames)
    for (const Person& p : f.people)
      if (!inside(p.coco, smpl::kCocoKeypoints) || !inside(p.feet, kFeet) || !inside(p.head_top, 1)) return false;
  return seen > 0;
}

void scale_coordinates(std::vector<Keypoints2D>& frames, double sx, double sy) {
  auto scale = [&](float* pts, int n) {
    for (int k = 0; k < n; ++k) {
      pts[k * 3] = float(pts[k * 3] * sx);
      pts[k * 3 + 1] = float(pts[k * 3 + 1] * sy);
    }
  };
  auto scale_box = [&](float* b) {
    b[0] = float(b[0] * sx), b[2] = float(b[2] * sx);
    b[1] = float(b[1] * sy), b[3] = float(b[3] * sy);
  };
  for (Keypoints2D& f : frames) {
    for (Person& p : f.people) {
      scale(p.coco, smpl::kCocoKeypoints);
      scale(p.feet, kFeet);
      scale(p.head_top, 1);
      scale_box(p.bbox);
    }
    scale(f.coco, smpl::kCocoKeypoints);
    scale(f.feet, kFeet);
    scale(f.head_top, 1);
    scale_box(f.bbox);
  }
}

void Keypoints2D::select(int person) {
  subject = person;
  std::fill(coco, coco + smpl::kCocoKeypoints * 3, 0.f);
  std::fill(feet, feet + kFeet * 3, 0.f);
  std::fill(head_top, head_top + 3, 0.f);
  std::fill(bbox, bbox + 4, 0.f);
  has_bbox = false;
  score = 0;
  if (person < 0) return;
  const Person& p = people.at(size_t(person));
  std::copy(p.coco, p.coco + smpl::kCocoKeypoints * 3, coco);
  std::copy(p.feet, p.feet + kFeet * 3, feet);
  std::copy(p.head_top, p.head_top + 3, head_top);
  std::copy(p.bbox, p.bbox + 4, bbox);
  has_bbox = p.detector_bbox;
  score = p.score;
}

void Keypoints2D::select_highest() {
  int best = -1;
  for (size_t i = 0; i < people.size(); ++i)
    if (best < 0 || people[i].score > people[size_t(best)].score) best = int(i);
  select(best);
}

std::vector<Keypoints2D> parse_keypoint_frames(const std::string& text, const std::string& source, KeypointFormat format) {
  std::vector<std::vector<RawImage>> files = {raw_images(text, source)};
  fill_missing_ids(files[0], source);
  refuse_far_points(files);
  confidences_to_shares(files);
  std::string note;
  const KeypointFormat f = decide_format(files, format, &note);
  std::vector<Keypoints2D> out;
  for (const RawImage& im : files[0]) out.push_back(convert(im, f));
  return out;
}

Keypoints2D parse_keypoints(const std::string& text, const std::string& source, KeypointFormat format) {
  std::vector<Keypoints2D> frames = parse_keypoint_frames(text, source, format);
  if (frames.size() != 1) bad(source, "holds " + std::to_string(frames.size()) + " images where one frame was expected");
  return std::move(frames[0]);
}

Keypoints2D read_keypoints_file(const std::string& path, KeypointFormat format) {
  return parse_keypoints(nn::read_file(path), path, format);
}

KeypointSequence read_keypoint_sequence(const std::string& path, KeypointFormat format) {
  std::vector<std::string> files;
  if (nn::is_dir(path)) {
    // Every *.json (any case of the extension) but hidden files, which no detector writes:
    // macOS's "._000001.json" beside each file copied to a USB disk or a zip, an editor's
    // backups. A folder named *.json is no file either.
    int pictures = 0;  // PNG / JPEG files: said when there is no .json (the video's frames given instead)
    for (const std::string& n : nn::list_dir(path)) {
      const size_t dot = n.find_last_of('.');
      std::string ext = dot == std::string::npos ? "" : n.substr(dot);
      for (char& c : ext) c = char(std::tolower(static_cast<unsigned char>(c)));
      if (ext == ".json" && n[0] != '.' && !nn::is_dir(path + "/" + n)) files.push_back(path + "/" + n);
      pictures += ext == ".png" || ext == ".jpg" || ext == ".jpeg";
    }
    std::sort(files.begin(), files.end(), natural_less);  // frame_2 before frame_10: the video's order
    if (files.empty()) {
      throw nn::IoError(
          path + ": no .json keypoint files in the folder" +
          (pictures > 0 ? " (it holds " + std::to_string(pictures) + " images, the video's frames?" + kNotPictures + ")" : std::string()));
    }
  } else {
    files.push_back(path);
  }
  std::vector<std::vector<RawImage>> raw;
  int filled = 0, unreadable_files = 0;
  std::string first_unreadable;
  for (const std::string& f : files) {
    const std::string ext = f.size() > 4 ? f.substr(f.size() - 4) : "";
    try {
      raw.push_back(ext == ".npy" || ext == ".npz" ? array_images(f) : raw_images(nn::read_file(f), f));
    } catch (const MalformedJson& e) {
      // One file of a folder of frames that is not JSON at all (a detector stopped in the
      // middle of writing it, an empty file): that frame is read as one with nobody, so that
      // one broken file does not stop the video; the frame is skipped and says why. Not
      // when it is most of the folder (a folder of something else): then an error.
      if (files.size() < 2) throw;
      raw.push_back({RawImage{stem(f), f, {}, e.what()}});
      if (unreadable_files++ == 0) first_unreadable = e.what();
      continue;
    }
    filled += fill_missing_ids(raw.back(), f);
  }
  if (2 * unreadable_files > int(files.size()))
    throw nn::IoError(first_unreadable + "; " + std::to_string(unreadable_files) + " of the folder's " + std::to_string(files.size()) +
                      " .json files are not JSON: not a folder of keypoint files?");
  if (nn::is_dir(path)) refuse_repeated_frames(raw);
  const int filled_files = nn::is_dir(path) ? fill_missing_files(raw, path) : 0;
  KeypointSequence seq;
  refuse_far_points(raw);
  const std::string confidence_note = confidences_to_shares(raw);
  seq.format = decide_format(raw, format, &seq.format_note);
  if (filled > 0)
    seq.format_note += "; " + std::to_string(filled) +
                       (filled == 1 ? " missing image id filled as a frame" : " missing image ids filled as frames") +
                       " with nobody (the detector leaves them out)";
  if (filled_files > 0)
    seq.format_note += "; " + std::to_string(filled_files) +
                       (filled_files == 1 ? " frame number missing among the files filled as a frame"
                                          : " frame numbers missing among the files filled as frames") +
                       " with nobody";
  if (!confidence_note.empty()) seq.format_note += "; " + confidence_note;
  if (unreadable_files > 0)
    seq.format_note +=
        "; " + std::to_string(unreadable_files) +
        (unreadable_files == 1 ? " file is not JSON (cut short or empty) and is read as a frame with nobody: "
                               : " files are not JSON (cut short or empty) and are read as frames with nobody, the first: ") +
        first_unreadable;
  for (const auto& f : raw)
    for (const RawImage& im : f) seq.frames.push_back(convert(im, seq.format));
  return seq;
}

std::vector<Keypoints2D> read_keypoints(const std::string& path, KeypointFormat format) {
  return read_keypoint_sequence(path, format).frames;
}

std::vector<uint8_t> frame_number_gaps(const std::vector<Keypoints2D>& frames) {
  std::vector<uint8_t> gaps(frames.size(), 0);
  std::vector<long long> numbers;
  for (const Keypoints2D& k : frames) {
    NameNumber num;
    if (!last_number(k.image, &num)) return gaps;
    numbers.push_back(num.value);
    if (numbers.size() > 1 && numbers.back() <= numbers[numbers.size() - 2]) return gaps;
  }
  if (numbers.size() < 3) return gaps;
  std::vector<long long> steps;
  for (size_t i = 1; i < numbers.size(); ++i) steps.push_back(numbers[i] - numbers[i - 1]);
  std::vector<long long> sorted = steps;
  std::sort(sorted.begin(), sorted.end());
  long long step = sorted[0];
  size_t best = 0;
  for (size_t i = 0; i < sorted.size();) {  // the most common step (the smallest of equals)
    size_t j = i;
    while (j < sorted.size() && sorted[j] == sorted[i]) ++j;
    if (j - i > best) best = j - i, step = sorted[i];
    i = j;
  }
  for (size_t i = 0; i < steps.size(); ++i) gaps[i + 1] = steps[i] > step;
  return gaps;
}

bool all_zero_confidence(const Keypoints2D& k) {
  for (int i = 0; i < smpl::kCocoKeypoints; ++i)
    if (k.coco[3 * i + 2] > 0) return false;
  return true;
}

void write_coco_keypoints(const std::string& path, const float kp[smpl::kCocoKeypoints * 3], const float bbox[4], float score) {
  json::Value person = json::Value::object();
  person.set("keypoints", json::Value::array(kp, kp + smpl::kCocoKeypoints * 3));
  person.set("bbox", json::Value::array(bbox, bbox + 4));
  person.set("score", score);
  json::Value list = json::Value::array();
  list.push_back(person);
  nn::write_file_atomic(path, list.dump() + "\n");
}

void write_openpose_keypoints(const std::string& path, const float kp[75]) {
  json::Value person = json::Value::object();
  person.set("pose_keypoints_2d", json::Value::array(kp, kp + 75));
  json::Value people = json::Value::array();
  people.push_back(person);
  json::Value root = json::Value::object();
  root.set("version", 1.3);
  root.set("people", people);
  nn::write_file_atomic(path, root.dump() + "\n");
}

namespace {

const char* const kMatrixKeys[] = {"K", "camera_matrix", "intrinsics", "intrinsic_matrix", "matrix"};

// The camera object's 3 x 3 intrinsic matrix under one of kMatrixKeys, or null.
const json::Value* intrinsic_matrix(const json::Value& js) {
  for (const char* k : kMatrixKeys)
    if (const json::Value* m = js.find(k)) return m;
  return nullptr;
}
const char* const kSizeKeys[] = {"size", "image_size", "resolution"};

bool is_camera_object(const json::Value& v) {
  if (!v.is_object()) return false;
  for (const char* k : {"fx", "focal"})
    if (v.find(k)) return true;
  for (const char* k : kMatrixKeys)
    if (v.find(k)) return true;
  return false;
}

// The nine numbers of a 3 x 3 matrix: nested rows, nine numbers, or OpenCV's {"rows": 3, "cols": 3, "data": [...]}.
std::vector<double> matrix3(const std::string& where, const json::Value& m) {
  const json::Value* data = &m;
  if (m.is_object()) {
    data = m.find("data");
    if (!data) bad(where, "the intrinsic matrix object has no \"data\"");
  }
  std::vector<double> out;
  auto add = [&](const json::Value& x) {
    if (!x.is_number() || !std::isfinite(x.as_number())) bad(where, "the intrinsic matrix holds something other than finite numbers");
    out.push_back(x.as_number());
  };
  if (!data->is_array()) bad(where, "the intrinsic matrix is not an array");
  for (size_t i = 0; i < data->size(); ++i) {
    const json::Value& r = (*data)[i];
    if (r.is_array())
      for (size_t j = 0; j < r.size(); ++j) add(r[j]);
    else
      add(r);
  }
  if (out.size() != 9) bad(where, "the intrinsic matrix has " + std::to_string(out.size()) + " numbers, expected 3 x 3");
  if (out[1] != 0 || out[3] != 0 || out[6] != 0 || out[7] != 0 || out[8] != 1)
    bad(where, "the intrinsic matrix is not [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] (skew or a scaled last row are not read)");
  return out;
}

// One camera's object (where: the file, and "#name" in a file of several).
smpl::Camera camera_from(const std::string& where, const json::Value& js) {
  auto num = [&](const json::Value* v, const std::string& key) {
    if (!v->is_number() || !std::isfinite(v->as_number())) bad(where, "\"" + key + "\" is not a finite number");
    return v->as_number();
  };
  auto opt = [&](const char* key, double fallback) {
    const json::Value* v = js.find(key);
    return v ? num(v, key) : fallback;
  };
  double w = -1, h = -1;
  for (const char* k : kSizeKeys)
    if (const json::Value* v = js.find(k)) {
      if (!v->is_array() || v->size() != 2) bad(where, std::string("\"") + k + "\" must be [width, height]");
      w = num(&(*v)[0], k), h = num(&(*v)[1], k);
    }
  if (w < 0) {
    const json::Value* vw = js.find("width") ? js.find("width") : js.find("image_width");
    const json::Value* vh = js.find("height") ? js.find("height") : js.find("image_height");
    if (!vw) bad(where, "missing \"width\" (or \"size\": [width, height])");
    if (!vh) bad(where, "missing \"height\" (or \"size\": [width, height])");
    w = num(vw, "width"), h = num(vh, "height");
  }
  if (w < 1 || h < 1 || w > 65536 || h > 65536 || w != std::floor(w) || h != std::floor(h))
    bad(where, "\"width\" and \"height\" must be whole numbers of pixels in [1, 65536]");
  if (w * h > double(1 << 30)) bad(where, "the image is above 2^30 pixels (" + nn::number_text(w) + " x " + nn::number_text(h) + ")");
  smpl::Camera K;
  K.width = int(w);
  K.height = int(h);
  K.cx = 0.5 * (K.width - 1);
  K.cy = 0.5 * (K.height - 1);
  const json::Value* m = intrinsic_matrix(js);
  if (m) {
    const std::vector<double> a = matrix3(where, *m);
    K.fx = a[0], K.fy = a[4], K.cx = a[2], K.cy = a[5];
  } else {
    const bool has_focal = js.find("focal") != nullptr;
    const double f = has_focal ? opt("focal", 0) : 0;
    if (!has_focal && !js.find("fx")) bad(where, "missing \"fx\" (or \"focal\", or an intrinsic matrix \"K\")");
    K.fx = opt("fx", f);
    K.fy = opt("fy", has_focal ? f : K.fx);
    K.cx = opt("cx", K.cx);
    K.cy = opt("cy", K.cy);
  }
  check_camera(K, where);
  return K;
}

// Letters and digits only, lower case: "cam_01" and ".../Cam01/..." compare.
std::string alnum_lower(const std::string& s) {
  std::string out;
  for (char c : s)
    if (std::isalnum(static_cast<unsigned char>(c))) out += char(std::tolower(static_cast<unsigned char>(c)));
  return out;
}

bool is_toml(const std::string& path, const std::string& text) {
  if (path.size() > 5 && alnum_lower(path.substr(path.size() - 5)) == "toml") return true;
  const size_t first = text.find_first_not_of(" \t\r\n");
  return first != std::string::npos && text[first] == '[' && text.find("\n") != std::string::npos && text.find('=') != std::string::npos &&
         text.compare(first, 2, "[{") != 0 && text.compare(first, 2, "[[") != 0 && text.find('{') == std::string::npos;
}

}  // namespace

void check_camera(const smpl::Camera& K, const std::string& where) {
  if (K.width < 1 || K.height < 1)
    bad(where, "the image size must be positive, got " + std::to_string(K.width) + "x" + std::to_string(K.height));
  if (!(K.fx >= 1e-3 && K.fx <= 1e6) || !(K.fy >= 1e-3 && K.fy <= 1e6))
    bad(where, "the focal length must be in [0.001, 1e6] pixels, got " + nn::number_text(K.fx) + " / " + nn::number_text(K.fy));
  // A pinhole camera's focal length below a tenth of the image's larger side would see more
  // than 157 degrees: intrinsics normalised to the image size (fx 1.2, cx 0.5), or a fisheye.
  const double side = std::max(K.width, K.height);
  if (K.fx < 0.1 * side || K.fy < 0.1 * side)
    bad(where, "the focal length (" + nn::number_text(K.fx) + " / " + nn::number_text(K.fy) + " px) is under a tenth of the " +
                   std::to_string(K.width) + "x" + std::to_string(K.height) +
                   " image's side, a field of view over 157 degrees: give the intrinsics in pixels (normalised ones times the "
                   "image size); fisheye lenses are not modelled");
  // Pixels are square to a few per cent in every camera made today; a factor 2 is a typing
  // error (fy = 3 fx puts the body metres off without a warning).
  if (!(K.fy <= 2 * K.fx && K.fx <= 2 * K.fy))
    bad(where, "fx and fy (" + nn::number_text(K.fx) + " / " + nn::number_text(K.fy) + " px) differ by more than a factor 2");
  // The principal point within ten image sizes of the image (beyond, a projection overflows nothing but means nothing).
  if (std::fabs(K.cx) > 10.0 * K.width || std::fabs(K.cy) > 10.0 * K.height)
    bad(where, "the principal point (" + nn::number_text(K.cx) + ", " + nn::number_text(K.cy) + ") lies far outside the image");
}

std::vector<std::string> camera_doubts(const smpl::Camera& K) {
  std::vector<std::string> out;
  if (K.cx < -0.5 * K.width || K.cx > 1.5 * K.width || K.cy < -0.5 * K.height || K.cy > 1.5 * K.height)
    out.push_back("the principal point (" + nn::number_text(K.cx) + ", " + nn::number_text(K.cy) + ") lies more than half the " +
                  std::to_string(K.width) + "x" + std::to_string(K.height) +
                  " image outside it: right for a crop of a larger image, otherwise the intrinsics are another image size's");
  const double aspect = K.fy / K.fx;
  if (!(aspect >= 0.9 && aspect <= 1.1))
    out.push_back("fy / fx = " + nn::number_text(aspect) + ": pixels this far from square are rare (is one focal length mistyped?)");
  return out;
}

// The lens distortion coefficients a camera object holds, in OpenCV's order (k1, k2, p1,
// p2, k3, ...), under the key *key; empty when there are none.
std::vector<double> distortion_of(const json::Value& js, std::string* key) {
  std::vector<double> out;
  for (const char* k : {"dist", "distortion", "distortions", "dist_coeffs", "distortion_coefficients", "D"}) {
    const json::Value* v = js.find(k);
    if (!v) continue;
    std::vector<const json::Value*> todo{v};  // depth first, in order: nested rows, {"data": [...]}
    while (!todo.empty()) {
      const json::Value* x = todo.back();
      todo.pop_back();
      if (x->is_number()) out.push_back(x->as_number());
      if (x->is_array())
        for (size_t i = x->size(); i-- > 0;) todo.push_back(&(*x)[i]);
      if (x->is_object() && x->find("data")) todo.push_back(x->find("data"));
    }
    *key = k;
    return out;
  }
  for (const char* k : {"k1", "k2", "p1", "p2", "k3"}) {
    const json::Value* v = js.find(k);
    out.push_back(v && v->is_number() ? v->as_number() : 0.0);
    if (v) *key = k;
  }
  return out;
}

// How far (pixels) the distortion moves the image's farthest corner, roughly: the radial
// terms exactly, the tangential ones bounded.
double distortion_shift_px(const std::vector<double>& d, const smpl::Camera& K) {
  auto at = [&](size_t i) { return i < d.size() && std::isfinite(d[i]) ? d[i] : 0.0; };
  const double x = std::max(K.cx, K.width - K.cx) / K.fx, y = std::max(K.cy, K.height - K.cy) / K.fy, r2 = x * x + y * y;
  const double radial = at(0) * r2 + at(1) * r2 * r2 + at(4) * r2 * r2 * r2;
  const double tangential = 2 * std::fabs(at(2)) * x * y + std::fabs(at(3)) * (r2 + 2 * x * x);
  return K.fx * (std::sqrt(r2) * std::fabs(radial) + tangential);
}

void camera_notes(const std::string& where, const json::Value& js, const smpl::Camera& K, std::vector<std::string>* notes) {
  if (!notes) return;
  std::string key;
  const std::vector<double> d = distortion_of(js, &key);
  const double shift = distortion_shift_px(d, K);
  // A fisheye calibration (Pose2Sim's and Anipose's "fisheye = true"): its coefficients are
  // another model's (k1 to k4 of the angle), so the shift above would be wrong too.
  const json::Value* fisheye = js.find("fisheye");
  if (fisheye && fisheye->is_bool() && fisheye->as_bool())
    notes->push_back(where +
                     ": fisheye = true: the fisheye lens model is not read, and the keypoints are taken as pinhole pixels; "
                     "far from the image centre the fit is off (undistort the keypoints first)");
  else if (!(shift <= 2))  // under 2 pixels at the corners: below a detector's own error
    notes->push_back(where + ": lens distortion (\"" + key + "\") moves the image's corners by about " +
                     nn::number_text(std::round(shift)) +
                     " px and is not modelled: the keypoints are taken as undistorted pixels (undistort them first for a wide-angle lens)");
  if (!intrinsic_matrix(js) && (!js.find("cx") || !js.find("cy")))
    notes->push_back(where + ": no principal point (cx, cy): the image centre assumed");
  for (const std::string& doubt : camera_doubts(K)) notes->push_back(where + ": " + doubt);
}

smpl::Camera read_camera(const std::string& path, const CameraChoice& choice, std::string* chosen, std::vector<std::string>* notes) {
  const std::string text = nn::read_file(path);
  // OpenCV's FileStorage (cv::FileStorage, calibrateCamera samples, ROS and many rigs) writes
  // YAML or XML: not read, said so with what to write instead.
  const size_t start = std::min(text.find_first_not_of(" \t\r\n\xEF\xBB\xBF"), text.size());
  if (text.compare(start, 5, "%YAML") == 0 || text.compare(start, 5, "<?xml") == 0 || text.compare(start, 15, "<opencv_storage") == 0 ||
      text.find("!!opencv-matrix") != std::string::npos)
    bad(path,
        "an OpenCV FileStorage file (YAML / XML), which is not read: give the camera as JSON, {\"width\": W, \"height\": H, \"K\": "
        "[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]} (camera_matrix's data row by row, the image size as image_width / image_height)");
  json::Value js;
  if (is_toml(path, text)) {
    try {
      js = nn::parse_toml(text, path);
    } catch (const json::Error& e) {
      throw nn::IoError(e.what());
    }
  } else {
    js = parse_text(text, path);
  }
  if (!js.is_object()) bad(path, "a camera file is a JSON object (or a calibration TOML)");
  if (chosen) chosen->clear();
  if (is_camera_object(js) || js.find("width") || js.find("size")) {
    if (!choice.name.empty()) bad(path, "holds one camera; --camera-name " + choice.name + " names none");
    const smpl::Camera K = camera_from(path, js);
    camera_notes(path, js, K, notes);
    return K;
  }
  // Several cameras: the tables / members that are cameras, by their key or their "name".
  std::vector<std::pair<std::string, const json::Value*>> cams;
  for (const json::Value::Member& m : js.members()) {
    if (!is_camera_object(m.second)) continue;
    const json::Value* n = m.second.find("name");
    cams.push_back({n && n->is_string() ? n->as_string() : m.first, &m.second});
  }
  if (cams.empty()) bad(path, "no camera in the file (an object with \"fx\" or \"focal\", or an intrinsic matrix)");
  std::string names;
  for (const auto& c : cams) names += (names.empty() ? "" : ", ") + c.first;
  int pick = cams.size() == 1 ? 0 : -1;
  if (!choice.name.empty()) {
    pick = -1;
    for (size_t i = 0; i < cams.size(); ++i)
      if (cams[i].first == choice.name || alnum_lower(cams[i].first) == alnum_lower(choice.name)) pick = int(i);
    if (pick < 0) bad(path, "no camera named " + choice.name + " (it holds " + names + ")");
  } else if (pick < 0 && !choice.hint.empty()) {  // exactly one camera's name in the hint (the keypoint path)
    const std::string hint = alnum_lower(choice.hint);
    for (size_t i = 0; i < cams.size(); ++i) {
      const std::string n = alnum_lower(cams[i].first);
      if (n.empty() || hint.find(n) == std::string::npos) continue;
      if (pick >= 0) {
        pick = -2;
        break;
      }
      pick = int(i);
    }
  }
  if (pick < 0)
    bad(path,
        "holds " + std::to_string(cams.size()) + " cameras (" + names + "): name one with --camera-name" +
            (choice.hint.empty() ? std::string() : " (the keypoint path names " + std::string(pick == -2 ? "several" : "none") + ")"));
  if (chosen) *chosen = cams[size_t(pick)].first;
  const std::string where = path + "#" + cams[size_t(pick)].first;
  const smpl::Camera K = camera_from(where, *cams[size_t(pick)].second);
  camera_notes(where, *cams[size_t(pick)].second, K, notes);
  return K;
}

json::Value camera_json(const smpl::Camera& K) {
  json::Value js = json::Value::object();
  js.set("width", K.width);
  js.set("height", K.height);
  js.set("fx", K.fx);
  js.set("fy", K.fy);
  js.set("cx", K.cx);
  js.set("cy", K.cy);
  return js;
}

void write_camera(const std::string& path, const smpl::Camera& K) { nn::write_file_atomic(path, camera_json(K).dump(2) + "\n"); }

namespace {

// A subject file's measurement `key`, which must be a number in (lo, hi) of `unit`; else an
// error saying what it is (a height of 175 or 1750: its metres).
double measurement(const std::string& path, const json::Value& v, const char* key, double lo, double hi, const char* unit) {
  const double x = v.is_number() ? v.as_number() : std::nan("");
  if (x > lo && x < hi) return x;
  std::string is = v.is_number() ? nn::number_text(x) : v.is_null() ? "null" : "not a number";
  if (v.is_string()) is = "the text \"" + v.as_string() + "\", not a number";
  if (std::string(key) == "height" && ((x > 50 && x < 260) || (x > 500 && x < 2600)))
    is += x < 260 ? " (centimetres? give " + nn::number_text(x / 100) + ")" : " (millimetres? give " + nn::number_text(x / 1000) + ")";
  bad(path,
      "\"" + std::string(key) + "\" must be in " + unit + ", in (" + nn::number_text(lo) + ", " + nn::number_text(hi) + "); it is " + is);
}

}  // namespace

Subject read_subject(const std::string& path) {
  const json::Value js = parse_text(nn::read_file(path), path);
  if (!js.is_object()) bad(path, "a subject file is a JSON object");
  Subject s{std::nan(""), std::nan("")};
  if (const json::Value* h = js.find("height")) s.height = measurement(path, *h, "height", 0.5, 2.6, "metres");
  if (const json::Value* w = js.find("weight")) s.weight = measurement(path, *w, "weight", 10, 400, "kilograms");
  return s;
}

void write_subject(const std::string& path, const Subject& s) {
  json::Value js = json::Value::object();
  if (std::isfinite(s.height)) js.set("height", s.height);
  if (std::isfinite(s.weight)) js.set("weight", s.weight);
  nn::write_file_atomic(path, js.dump(2) + "\n");
}

}  // namespace phd
