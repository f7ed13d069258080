// eval/benchmark.h — reads a benchmark folder (format: eval/README.md) back: per subject
// the camera, measurements, calibration frame, sequence keypoints and the truth.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "phd/data/keypoints_io.h"
#include "phd/data/synth.h"
#include "phd/fit/shapify.h"

namespace eval {

struct TruthFrame {
  double pose[72];
  double transl[3];
  float joints24[72];  // camera coordinates
};

// A subject's truth.json: the true shape and measurements, and the pose of the calibration
// frame and of every sequence frame.
struct SubjectTruth {
  std::vector<double> beta;
  double height = 0, weight = 0;
  std::string clip;
  phd::RestPose rest = phd::RestPose::TPose;
  TruthFrame calibration;  // without joints24
  std::vector<TruthFrame> frames;
};

struct BenchSubject {
  std::string name, dir, clip;
  smpl::Camera K;
  phd::Subject measured;  // height, weight as "measured"
  double true_height = 0, true_weight = 0;
  std::vector<double> beta;  // the true shape
  phd::RestPose rest = phd::RestPose::TPose;
  float calibration[51];  // COCO-17 of the rest-pose frame
  TruthFrame calibration_truth;
  std::vector<phd::Keypoints2D> frames;
  std::vector<TruthFrame> truth;
};

struct Benchmark {
  std::string dir;
  uint64_t seed = 0;  // phd_data benchmark --seed: up to LONG_MAX
  std::string split;
  std::vector<BenchSubject> subjects;
};

// Throws nn::IoError naming the file and the problem. max_frames > 0 keeps the first
// frames of each subject; max_subjects > 0 the first subjects.
Benchmark load_benchmark(const std::string& dir, int max_subjects = 0, int max_frames = 0);
// One truth.json (the same errors); max_frames > 0 keeps the first frames.
SubjectTruth read_truth(const std::string& path, int max_frames = 0);

}  // namespace eval
