#include "eval/benchmark.h"

#include <algorithm>
#include <cmath>

#include "nn/io/io.h"
#include "nn/io/json.h"

namespace eval {

namespace {

json::Value read_json(const std::string& path) {
  try {
    return json::Value::parse(nn::read_file(path), path);
  } catch (const json::Error& e) {
    throw nn::IoError(e.what());
  }
}

// n numbers (any count for n = 0), each within [-limit, limit]: a hand-edited joint of 1e300
// became infinity, and the fit failed at its end ("results.json: not written: .metrics.mpjpe_mm
// is not finite") instead of naming the truth.
std::vector<double> numbers(const json::Value& v, size_t n, const std::string& what, const std::string& path, double limit) {
  if (!v.is_array() || (n && v.size() != n))
    throw nn::IoError(path + ": " + what + " must be an array of " + std::to_string(n) + " numbers");
  std::vector<double> out;
  for (const json::Value& x : v.elements()) {
    out.push_back(x.as_number());
    if (!(std::fabs(out.back()) <= limit))
      throw nn::IoError(path + ": " + what + "[" + std::to_string(out.size() - 1) + "] = " + nn::number_text(out.back()) +
                        " is outside [-" + nn::number_text(limit) + ", " + nn::number_text(limit) + "]");
  }
  return out;
}

// The ranges of a truth (phd_fit's: radians as --init takes them, metres within 10 km).
constexpr double kAngleLimit = 100, kMetreLimit = 1e4, kBetaLimit = 10;

TruthFrame truth_frame(const json::Value& v, const std::string& path, const std::string& where, bool joints) {
  TruthFrame t{};
  const std::vector<double> pose = numbers(v.at("pose"), 72, where + "pose", path, kAngleLimit),
                            tr = numbers(v.at("transl"), 3, where + "transl", path, kMetreLimit);
  std::copy(pose.begin(), pose.end(), t.pose);
  std::copy(tr.begin(), tr.end(), t.transl);
  if (joints) {
    const std::vector<double> j = numbers(v.at("joints24"), 72, where + "joints24", path, kMetreLimit);
    for (int k = 0; k < 72; ++k) t.joints24[k] = float(j[size_t(k)]);
  }
  return t;
}

}  // namespace

SubjectTruth read_truth(const std::string& path, int max_frames) {
  SubjectTruth t;
  try {
    const json::Value truth = read_json(path);
    t.beta = numbers(truth.at("beta"), 0, "beta", path, kBetaLimit);
    t.height = truth.at("height").as_number();
    t.weight = truth.at("weight").as_number();
    t.clip = truth.at("clip").as_string();
    const json::Value& ct = truth.at("calibration");
    t.calibration = truth_frame(ct, path, "calibration.", false);
    t.rest = ct.at("rest_pose").as_string() == "I" ? phd::RestPose::IPose : phd::RestPose::TPose;
    const json::Value& frames = truth.at("frames");
    for (size_t f = 0; f < frames.size(); ++f) {
      if (max_frames > 0 && int(f) >= max_frames) break;
      t.frames.push_back(truth_frame(frames[f], path, "frames[" + std::to_string(f) + "].", true));
    }
  } catch (const json::Error& e) {
    throw nn::IoError(json::in_source(path, e));
  }
  return t;
}

Benchmark load_benchmark(const std::string& dir, int max_subjects, int max_frames) {
  Benchmark b;
  b.dir = dir;
  const std::string bpath = dir + "/benchmark.json";
  try {
    const json::Value meta = read_json(bpath);
    const double seed = meta.at("seed").as_number();
    if (!(seed >= 0 && seed < 18446744073709551616.0 && seed == std::floor(seed)))  // checked before it becomes an integer
      throw nn::IoError(bpath + ": \"seed\" is " + nn::number_text(seed) + ", not a whole number in [0, 2^64)");
    b.seed = uint64_t(seed);
    b.split = meta.at("split").as_string();
    const json::Value& subs = meta.at("subjects");
    for (size_t s = 0; s < subs.size(); ++s) {
      if (max_subjects > 0 && int(s) >= max_subjects) break;
      BenchSubject sub;
      const json::Value& sv = subs[s];
      sub.name = sv.is_string() ? sv.as_string() : sv.at("name").as_string();
      sub.dir = dir + "/" + sub.name;
      sub.K = phd::read_camera(sub.dir + "/camera.json");
      sub.measured = phd::read_subject(sub.dir + "/subject.json");
      const phd::Keypoints2D cal = phd::read_keypoints_file(sub.dir + "/calibration.json");
      std::copy(cal.coco, cal.coco + 51, sub.calibration);
      SubjectTruth truth = read_truth(sub.dir + "/truth.json", max_frames);
      sub.beta = std::move(truth.beta);
      sub.true_height = truth.height;
      sub.true_weight = truth.weight;
      sub.clip = truth.clip;
      sub.calibration_truth = truth.calibration;
      sub.rest = truth.rest;
      sub.truth = std::move(truth.frames);
      for (size_t f = 0; f < sub.truth.size(); ++f) {
        char fn[32];
        std::snprintf(fn, sizeof fn, "/frames/%06d.json", int(f));
        sub.frames.push_back(phd::read_keypoints_file(sub.dir + fn));
      }
      b.subjects.push_back(std::move(sub));
    }
  } catch (const json::Error& e) {
    throw nn::IoError(json::in_source(bpath, e));
  }
  return b;
}

}  // namespace eval
