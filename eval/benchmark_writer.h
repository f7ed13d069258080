// eval/benchmark_writer.h — benchmark folders made from the pose dataset (eval/README.md).
//
// Per subject (a shape drawn from the prior, a phone camera, a clip of the split):
//   subject_XX/camera.json        intrinsics
//   subject_XX/subject.json       measured height (m) and weight (kg): the truth + N(0, 1 cm), N(0, 1 kg)
//   subject_XX/calibration.json   COCO-17 keypoints of a rest-pose frame (T-pose, or I-pose
//                                 for odd subjects), facing the camera
//   subject_XX/frames/NNNNNN.json COCO-17 keypoints of the sequence
//   subject_XX/truth.json         beta, the true measurements, the camera (R, C), per
//                                 frame the pose (72, camera axes), transl (3, camera) and
//                                 the 24 joints (camera coordinates); the calibration truth
//   benchmark.json                how it was made (seed, sizes, source clips)
//   contact_sheet.png             a few frames: the body rendered with its keypoints
// Deterministic from the seed.
#pragma once

#include <string>

#include "phd/data/synth.h"
#include "phd/train/motion_data.h"
#include "smpl/body_model.h"

namespace phd {

struct BenchmarkOptions {
  int split = 1;  // 0 train, 1 validation
  int subjects = 8;
  int frames = 60;
  uint64_t seed = 1;
  bool contact_sheet = true;
  CameraSampling cameras;      // where the phones stand (and how big their videos are)
  DetectorNoise noise;         // the detections (phd/data/synth.h; self_occlusion: phd_data benchmark --self-occlusion)
  bool render_frames = false;  // also subject_XX/images/NNNNNN.png: the body rendered as a video frame
  int first_subject = 0;       // subject numbering starts here (a demo picks one of a set)
};

struct BenchmarkSummary {
  int subjects = 0, frames = 0;
};

BenchmarkSummary write_benchmark(const std::string& dir, const PoseDataset& data, const smpl::BodyModel& model,
                                 const BenchmarkOptions& opt);

}  // namespace phd
