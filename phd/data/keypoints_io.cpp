#include "phd/data/keypoints_io.h"

#include <algorithm>
#include <cmath>
#include <dirent.h>

#include "nn/io/io.h"
#include "nn/io/json.h"

namespace phd {

const int kBody25OfCoco[smpl::kCocoKeypoints] = {0, 16, 15, 18, 17, 5, 2, 6, 3, 7, 4, 12, 9, 13, 10, 14, 11};

namespace {

[[noreturn]] void bad(const std::string& path, const std::string& what) { throw nn::IoError(path + ": " + what); }

json::Value parse_text(const std::string& text, const std::string& path) {
  try {
    return json::Value::parse(text, path, /*allow_nonfinite=*/true);
  } catch (const json::Error& e) {
    throw nn::IoError(std::string(e.what()) + " (malformed JSON)");
  }
}

// Reads an array of 3 * count numbers, checking every one.
std::vector<float> read_points(const std::string& path, const json::Value& arr, int count, const std::string& what) {
  if (!arr.is_array()) bad(path, what + " is not an array");
  if (arr.size() != size_t(count) * 3)
    bad(path, what + " has " + std::to_string(arr.size()) + " numbers, expected " + std::to_string(count * 3) + " (" +
                  std::to_string(count) + " keypoints x [x, y, score])");
  std::vector<float> out(arr.size());
  for (size_t i = 0; i < arr.size(); ++i) {
    if (!arr[i].is_number()) bad(path, what + ": value " + std::to_string(i) + " is not a number");
    const double v = arr[i].as_number();
    if (!std::isfinite(v))
      bad(path, what + ": keypoint " + std::to_string(i / 3) + " has a non-finite " + (i % 3 == 2 ? "score" : "coordinate") + " (" +
                    (std::isnan(v) ? "NaN" : "infinity") + ")");
    if (i % 3 == 2 && v < 0) bad(path, what + ": keypoint " + std::to_string(i / 3) + " has a negative score");
    out[i] = float(i % 3 == 2 ? std::min(v, 1.0) : v);
  }
  return out;
}

}  // namespace

Keypoints2D read_keypoints_file(const std::string& path) { return parse_keypoints(nn::read_file(path), path); }

Keypoints2D parse_keypoints(const std::string& text, const std::string& path) {
  const json::Value js = parse_text(text, path);
  Keypoints2D k;
  k.source = path;
  if (js.is_object() && js.find("people")) {  // OpenPose
    k.format = KeypointFormat::Body25;
    const json::Value& people = js.at("people");
    if (!people.is_array()) bad(path, "\"people\" is not an array");
    k.people = int(people.size());
    if (k.people == 0) bad(path, "no person in the file (\"people\" is empty)");
    double best = -1;
    for (size_t p = 0; p < people.size(); ++p) {
      const json::Value* arr = people[p].is_object() ? people[p].find("pose_keypoints_2d") : nullptr;
      if (!arr) bad(path, "person " + std::to_string(p) + " has no \"pose_keypoints_2d\"");
      std::vector<float> v = read_points(path, *arr, smpl::kBody25Keypoints, "person " + std::to_string(p) + " pose_keypoints_2d");
      double s = 0;
      for (int i = 0; i < smpl::kBody25Keypoints; ++i) s += v[size_t(i) * 3 + 2];
      if (s > best) {
        best = s;
        k.kp = v;
        k.score = float(s / smpl::kBody25Keypoints);
      }
    }
    for (int c = 0; c < smpl::kCocoKeypoints; ++c)
      for (int d = 0; d < 3; ++d) k.coco[3 * c + d] = k.kp[size_t(kBody25OfCoco[c]) * 3 + size_t(d)];
    return k;
  }
  // COCO: a list of people, or one person object.
  std::vector<const json::Value*> people;
  if (js.is_array()) {
    for (const json::Value& p : js.elements()) people.push_back(&p);
  } else if (js.is_object()) {
    people.push_back(&js);
  } else {
    bad(path, "neither a COCO keypoint list nor an OpenPose file");
  }
  k.people = int(people.size());
  if (people.empty()) bad(path, "no person in the file (empty list)");
  double best = -1;
  for (size_t p = 0; p < people.size(); ++p) {
    const json::Value& o = *people[p];
    const json::Value* arr = o.is_object() ? o.find("keypoints") : nullptr;
    if (!arr) bad(path, "person " + std::to_string(p) + " has no \"keypoints\"");
    std::vector<float> v = read_points(path, *arr, smpl::kCocoKeypoints, "person " + std::to_string(p) + " keypoints");
    double s = 0;
    if (const json::Value* sc = o.find("score")) {
      if (!sc->is_number() || !std::isfinite(sc->as_number())) bad(path, "person " + std::to_string(p) + ": \"score\" is not a number");
      s = sc->as_number();
    } else {
      for (int i = 0; i < smpl::kCocoKeypoints; ++i) s += v[size_t(i) * 3 + 2] / smpl::kCocoKeypoints;
    }
    if (s > best) {
      best = s;
      k.kp = v;
      k.score = float(s);
      k.has_bbox = false;
      if (const json::Value* bb = o.find("bbox")) {
        if (!bb->is_array() || bb->size() != 4) bad(path, "person " + std::to_string(p) + ": \"bbox\" must be [x, y, w, h]");
        for (int i = 0; i < 4; ++i) {
          const double x = (*bb)[size_t(i)].as_number();
          if (!std::isfinite(x)) bad(path, "person " + std::to_string(p) + ": \"bbox\" has a non-finite value");
          k.bbox[i] = float(x);
        }
        k.has_bbox = true;
      }
    }
  }
  std::copy(k.kp.begin(), k.kp.end(), k.coco);
  return k;
}

std::vector<Keypoints2D> read_keypoints(const std::string& path) {
  DIR* d = opendir(path.c_str());
  if (!d) return {read_keypoints_file(path)};
  std::vector<std::string> names;
  while (dirent* e = readdir(d)) {
    const std::string n = e->d_name;
    if (n.size() > 5 && n.compare(n.size() - 5, 5, ".json") == 0) names.push_back(n);
  }
  closedir(d);
  std::sort(names.begin(), names.end());
  if (names.empty()) throw nn::IoError(path + ": no .json keypoint files in the folder");
  std::vector<Keypoints2D> out;
  for (const std::string& n : names) out.push_back(read_keypoints_file(path + "/" + n));
  return out;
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

void write_openpose_keypoints(const std::string& path, const float kp[smpl::kBody25Keypoints * 3]) {
  json::Value person = json::Value::object();
  person.set("pose_keypoints_2d", json::Value::array(kp, kp + smpl::kBody25Keypoints * 3));
  json::Value people = json::Value::array();
  people.push_back(person);
  json::Value root = json::Value::object();
  root.set("version", 1.3);
  root.set("people", people);
  nn::write_file_atomic(path, root.dump() + "\n");
}

smpl::Camera read_camera(const std::string& path) {
  const json::Value js = parse_text(nn::read_file(path), path);
  if (!js.is_object()) bad(path, "a camera file is a JSON object");
  auto num = [&](const char* key, double fallback, bool required) {
    const json::Value* v = js.find(key);
    if (!v) {
      if (required) bad(path, std::string("missing \"") + key + "\"");
      return fallback;
    }
    if (!v->is_number() || !std::isfinite(v->as_number())) bad(path, std::string("\"") + key + "\" is not a finite number");
    return v->as_number();
  };
  smpl::Camera K;
  const double w = num("width", 0, true), h = num("height", 0, true);
  if (w < 1 || h < 1 || w > 65536 || h > 65536 || w != std::floor(w) || h != std::floor(h))
    bad(path, "\"width\" and \"height\" must be whole numbers of pixels in [1, 65536]");
  K.width = int(w);
  K.height = int(h);
  const bool has_focal = js.find("focal") != nullptr;
  const double f = has_focal ? num("focal", 0, true) : 0;
  K.fx = num("fx", f, !has_focal);
  K.fy = num("fy", has_focal ? f : K.fx, false);
  if (!(K.fx > 0) || !(K.fy > 0)) bad(path, "the focal length must be positive, got " + std::to_string(K.fx) + " / " + std::to_string(K.fy));
  K.cx = num("cx", 0.5 * (K.width - 1), false);
  K.cy = num("cy", 0.5 * (K.height - 1), false);
  return K;
}

void write_camera(const std::string& path, const smpl::Camera& K) {
  json::Value js = json::Value::object();
  js.set("width", K.width);
  js.set("height", K.height);
  js.set("fx", K.fx);
  js.set("fy", K.fy);
  js.set("cx", K.cx);
  js.set("cy", K.cy);
  nn::write_file_atomic(path, js.dump(2) + "\n");
}

Subject read_subject(const std::string& path) {
  const json::Value js = parse_text(nn::read_file(path), path);
  if (!js.is_object()) bad(path, "a subject file is a JSON object");
  Subject s{std::nan(""), std::nan("")};
  if (const json::Value* h = js.find("height")) {
    if (!h->is_number() || !(h->as_number() > 0.5 && h->as_number() < 2.6)) bad(path, "\"height\" must be in metres, in (0.5, 2.6)");
    s.height = h->as_number();
  }
  if (const json::Value* w = js.find("weight")) {
    if (!w->is_number() || !(w->as_number() > 10 && w->as_number() < 400)) bad(path, "\"weight\" must be in kilograms, in (10, 400)");
    s.weight = w->as_number();
  }
  return s;
}

void write_subject(const std::string& path, const Subject& s) {
  json::Value js = json::Value::object();
  if (std::isfinite(s.height)) js.set("height", s.height);
  if (std::isfinite(s.weight)) js.set("weight", s.weight);
  nn::write_file_atomic(path, js.dump(2) + "\n");
}

}  // namespace phd
