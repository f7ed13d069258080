// eval/evaluate.h — runs fitting methods on a benchmark folder and measures them the way
// the paper's tables do (docs/method.md §11), in millimetres on the 24 skeleton joints.
//
//   Table 1 (pelvis-aligned): MPJPE, PA-MPJPE, MVE, PA-MVE
//   Table 2 (camera):         C-MPJPE, pelvis error
//   Table 3 (shape):          mean / max joint and vertex error of the zero-pose mesh
//   Table 6 (ablations):      shape source, point distillation, initialisation
// plus the 2D reprojection error (pixels, against the input keypoints), the acceleration
// errors (mm / frame^2: accel on pelvis-aligned joints, the literature's; accel_cam on
// camera-space joints; the truth's own as a reference row), seconds per frame, and
//   Table 7 (temporal):       per-frame fitting, previous-frame init, the sequence stage
// (phd/fit/sequence.h) and its ablations; and accel by subject (clip), beside the truth's own.
#pragma once

#include <functional>
#include <string>
#include <vector>

#include "eval/benchmark.h"
#include "nn/io/json.h"
#include "phd/fit/fit.h"
#include "phd/fit/sequence.h"
#include "phd/model/prior.h"
#include "smpl/body_model.h"

namespace eval {

enum class ShapeSource { Zero, Mean, ShapifyNoMeasurements, Shapify, Truth };
// Which fitter runs a method: phd::Fitter (phd/fit/fit.h) or phd::SmplifyFitter (eval/baselines/smplify.h).
enum class Fitting { PriorGuided, SmplifyBaseline };
const char* shape_source_name(ShapeSource s);

struct Method {
  std::string name, description;
  ShapeSource shape = ShapeSource::Shapify;
  bool optimise = true;  // false: the initialisation alone (a prior sample through the point fitter)
  bool prior = true;     // point distillation
  bool angle_term = true;
  phd::InitSource init = phd::InitSource::PriorSample;
  bool noisy_truth_init = false;  // init = the truth with independent Gaussian rotation noise (see evaluate.cpp)
  bool structured_init = false;   // init = the truth with a regressor's structured errors (structured_truth)
  Fitting fitting = Fitting::PriorGuided;
  bool sequence = false;  // the per-frame fits then the sequence stage (phd::SequenceFitter) over each subject's frames
  bool sequence_smooth = true, sequence_depth = true;  // its acceleration terms (SequenceOptions::smooth, depth)
};

// The named methods phd_eval knows (see Method::description).
const std::vector<Method>& known_methods();
// Comma-separated names -> methods ("all": every known method); throws
// std::invalid_argument naming an unknown one.
std::vector<Method> parse_methods(const std::string& list);

struct EvalOptions {
  int iterations = 100;                                 // fitting iterations
  int batch = 32;                                       // frames per batch
  int refresh_every = phd::FitOptions{}.refresh_every;  // iterations between distillation rounds
  double guidance = phd::FitOptions{}.guidance;         // classifier-free guidance (1: one pass)
  uint64_t seed = 1;
  int shape_dims = 10;
  std::string gmm = "weights/gmm_pose.npz";  // the pose mixture of the smplify methods
  // The prior-guided methods' other settings (weights, rates, hypotheses, ...): each
  // method starts from these, then sets its own (prior, angle term, init) and the fields
  // above. A method without optimisation (`sample`) keeps one hypothesis; the sequence
  // methods' per-frame fits take sequence.per_frame_hypotheses (as phd_fit under the stage).
  phd::FitOptions fit;
  // The sequence methods' stage (phd-seq*): these, then each method's own smooth / depth.
  phd::SequenceOptions sequence;
};

// name=value into the fitting settings (phd_eval --fit-set): lambda_data, lambda_prior,
// lambda_p, lambda_phi, lambda_theta, lr_theta, lr_phi, lr_p, angle_term (0/1; 0 turns
// L_a off for every method), renoise_level, robust_sigma, hypotheses,
// hypothesis_warmup, min_chain, keypoint_schedule (0/1), resolve_pelvis (0/1),
// resolve_rounds (-1: every refresh). Throws std::invalid_argument naming an unknown name
// or a bad value.
void set_fit_option(phd::FitOptions& fo, const std::string& assignment);
// The settings that differ from the defaults, as "name=value, ..." (empty: none).
std::string fit_option_changes(const phd::FitOptions& fo);
// name=value into the sequence stage's settings (phd_eval --seq-set): window, overlap,
// iterations, lr_theta, lr_phi, lr_p, lr_final, lambda_data, robust_sigma, lambda_joints,
// lambda_theta, lambda_pelvis, lambda_smooth, smooth_limbs, lambda_smooth_rel, still_boost, still_speed, eps_smooth,
// lambda_depth, eps_depth, cut_fraction (phd/fit/sequence.h). Throws std::invalid_argument as set_fit_option (window -
// overlap >= 3 is the caller's to check once all are set).
void set_sequence_option(phd::SequenceOptions& so, const std::string& assignment);
std::string sequence_option_changes(const phd::SequenceOptions& so);

// A regressor-like start with structured errors (docs/method.md §11), from the true pose
// [72] (camera axes): 10 body parts (hips, knees, spine, neck, shoulders, elbows) each
// turned 10-20 degrees about a random axis, the root turned about the camera's vertical by
// N(0, 10 deg), and with probability 0.1 one limb pair's rotations (arms or legs) swapped
// left for right (mirrored). Deterministic in seed.
void structured_truth(const double truth[72], uint64_t seed, double out[72]);

struct MethodResult {
  std::string name, description;
  int frames = 0;
  double mpjpe = 0, pa_mpjpe = 0, mve = 0, pa_mve = 0, c_mpjpe = 0, pelvis = 0;  // mm
  double depth = 0, depth_abs = 0;  // the pelvis's depth (camera z) minus the truth's: mean, mean of |.| (mm)
  // The pelvis-aligned joints' error split along the camera's axes: the mean over joints of
  // the image-plane part |(dx, dy)| and of the part along the view |dz| (mm). A 2D fit that
  // over-fits the keypoints trades the first for the second (a limb turned out of the plane).
  double rel_plane = 0, rel_view = 0;
  double reprojection_px = 0;
  double accel = 0, accel_cam = 0;    // mm / frame^2: pelvis-aligned joints (VIBE / TCMR / WHAM), camera-space joints
  int accel_frames = 0;               // the frames the accelerations average over (both neighbours fitted too)
  std::vector<double> subject_accel;  // accel of each subject's sequence (mm / frame^2), in benchmark order
  // Each subject's MPJPE and C-MPJPE (mm, the mean over its fitted frames; 0 for none), in
  // benchmark order: a comparison's spread over subjects (results.json).
  std::vector<double> subject_mpjpe, subject_c_mpjpe;
  double seconds_per_frame = 0, network_share = 0;
};

struct ShapeResult {
  std::string name;
  double joint_mean = 0, joint_max = 0, vertex_mean = 0, vertex_max = 0;  // mm, mean over subjects
};

struct Report {
  std::string bench_dir, split, weights;
  uint64_t bench_seed = 0;
  int subjects = 0, frames_per_subject = 0;
  EvalOptions options;
  std::vector<ShapeResult> shapes;
  std::vector<MethodResult> methods;
  double truth_accel = 0, truth_accel_cam = 0;  // the truth's own mean acceleration (mm / frame^2), the same two ways
  std::vector<std::string> subject_clips;       // each subject's motion clip
  std::vector<double> subject_truth_accel;      // each subject's own pelvis-aligned mean acceleration (mm / frame^2)
};

// progress(done, total) after each (method, subject).
Report evaluate(const Benchmark& bench, const smpl::BodyModel& model, const phd::PointPrior* prior, const std::vector<Method>& methods,
                const EvalOptions& opt, const std::function<void(int, int)>& progress = nullptr);

json::Value to_json(const Report& r);
std::string markdown(const Report& r, const std::string& command);

// Shape error (mm) of the zero-pose shaped meshes of a against b (each any length <= B).
ShapeResult shape_error(const smpl::BodyModel& model, const std::vector<double>& a, const std::vector<double>& b);

}  // namespace eval
