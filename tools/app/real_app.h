// tools/app/real_app.h — `phd_eval --real DIR[,DIR...]`: phd_fit run on a real recording's
// folder as a user would run it, then scored against the folder's 3D pseudo-truth
// (eval/real.h). A folder holds:
//   keypoints*/                 the detector's per-frame files, unchanged (any layout phd_fit reads)
//   camera.json                 the intrinsics (or a Calib*.toml here or in the folder above, of
//                               which phd_fit takes the camera named in the keypoint path)
//   calibration*.json           optional: a rest-pose frame for SHAPify (else the mean shape)
//   subject.json                optional: height (m) and weight (kg) (else --height / --weight)
//   frames/                     optional: the video frames, for the overlays
//   truth_markers_camera.json   the pseudo-truth: named 3D points per frame in the camera frame
#pragma once

#include <string>
#include <vector>

namespace app {

struct RealEvalJob {
  std::vector<std::string> dirs;
  std::string out = "out/eval";
  std::vector<std::string> fit_args;  // passed to phd_fit (iterations, seed, ...)
  double height = 0, weight = 0;      // 0: from the folder's subject.json, if any
  std::string rest = "I";
  std::string calibration;     // "auto": phd_fit picks the rest frame from the video (calibration*.json ignored)
  bool assumed_focal = false;  // phd_fit gets only camera.json's image size (its assumed focal length)
  bool overlays = false;
};

// Fits and scores every folder; writes OUT/real/<name>/ (phd_fit's outputs; OUT/real is
// replaced whole, with every folder's fit or, when one fails, none) and OUT/real_report.md;
// prints the table. Throws nn::IoError naming a folder that lacks a file, UsageError for two
// folders of one name; a run that throws leaves no folder it made (OUT, its parents).
int run_real_eval(const RealEvalJob& job);

}  // namespace app
