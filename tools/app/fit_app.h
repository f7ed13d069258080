// tools/app/fit_app.h — the phd_fit program (tools/phd_fit.cpp is its main): the options read
// into a FitJob, the run (read and check every input, the shape, every frame's fit) and the
// writers, together in fit_app() so that the tests can run it on bad inputs. Everything is
// read and checked, and every frame fitted, before the first output is written; each output
// file is written atomically.
#pragma once

#include <string>
#include <vector>

#include "phd/data/keypoints_io.h"
#include "phd/data/track.h"
#include "phd/fit/fit.h"
#include "phd/fit/sequence.h"
#include "phd/fit/shapify.h"
#include "smpl/camera.h"

namespace app {

// What phd_fit is asked to do: its options, read and checked.
struct FitJob {
  // The inputs.
  std::string keypoints;  // a folder of per-frame files, or one file
  phd::KeypointFormat format = phd::KeypointFormat::Auto;
  phd::TrackOptions track;  // which person is the subject
  smpl::Camera K;
  bool focal_assumed = false;             // no camera given: K's focal length is kAssumedFocalPerDiagonal's
  std::string camera_file, camera_name;   // --camera; the camera chosen in a calibration of several ("": one)
  std::string size_note;                  // the image size taken from the frames instead of the camera's ("": none)
  std::vector<std::string> camera_notes;  // what the camera file holds but is not used, or was assumed (phd::read_camera)
  std::string images;                     // --frames: the video frames behind the overlays ("": none)
  std::string init;                       // initial poses ("": none)
  std::string truth;                      // a benchmark truth.json to score the fit against ("": none)
  std::string body_model, weights;
  // The shape: a known one from a file, else SHAPify of a rest-pose frame, with the
  // person's height (m) and weight (kg) when height > 0.
  std::string shape;
  std::string calibration;
  phd::RestPose rest = phd::RestPose::TPose;
  int shape_dims = 10;
  double height = 0, weight = 0;
  // The fitting. fit.init is settled once the initial poses are read.
  phd::FitOptions fit;
  bool previous_init = false;
  bool relabel = true;  // undo the detector's left/right swaps over the video (phd/data/relabel.h)
  // A video (3 or more frames): the sequence stage after the per-frame fits
  // (phd/fit/sequence.h), unless --per-frame.
  bool sequence = true;
  phd::SequenceOptions seq;  // the acceleration terms' weights already times smoothing
  double smoothing = 1;      // --smoothing
  int threads = 0;           // OpenMP threads (0: the default)
  // The outputs.
  std::string out;
  bool obj = false;            // meshes/NNNNNN.obj per frame
  bool overlays = true;        // overlays/ and contact_sheet.png
  std::string bvh, gltf, npz;  // the motion as BVH / binary glTF / SMPL parameters (.npz) ("": not written)
  double fps = 30;             // the video's frame rate (the animations' frame time)
  bool strict = false;         // a flagged frame is an error
};

// Without --camera or --focal, the focal length in pixels is assumed to be this share of
// the image's diagonal (a 67-degree diagonal field of view, a 32 mm lens on full frame): the
// lab cameras of the real recordings here are at 0.76 (Pose2Sim, 1080x1920) and 0.81
// (Human3.6M), phones' main cameras at 0.60-0.65 (26-28 mm equivalent) before a video's
// crop, webcams near 0.62. The depth scales with the focal length's error; the pose much less
// (docs/RESULTS.md, "No camera").
constexpr double kAssumedFocalPerDiagonal = 0.75;

// args without the program name; none of the input options: the shipped demo (examples/demo,
// found from any working directory), with the other options as given. Returns false when
// --help was asked for (the help is on stdout). Throws UsageError, or nn::IoError for a bad
// camera or subject file.
bool parse_fit_job(const std::vector<std::string>& args, FitJob& job);

struct FitResult {
  int code = 0;                       // 0 ok, 1 bad input or failure, 2 bad usage
  std::string message;                // the one-line error (empty when ok)
  std::vector<std::string> warnings;  // e.g. skipped frames
  std::string out_dir;
};

// args without the program name. Progress goes to stderr unless quiet.
FitResult fit_app(const std::vector<std::string>& args, bool quiet = false);

// The program: fit_app() on argv, its error as "phd_fit: message" on stderr.
int fit_main(int argc, char** argv);

}  // namespace app
