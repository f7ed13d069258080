// tools/app/fit_app.cpp — phd_fit: the options into a FitJob, the run (inputs, shape, fit) and
// the writers (results.json, subject.obj, per-frame meshes, overlays, contact sheet).
#include "tools/app/fit_app.h"

#include <algorithm>
#include <array>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <limits>
#include <map>
#include <memory>

#include "eval/benchmark.h"
#include "eval/metrics.h"
#include "nn/io/io.h"
#include "nn/io/json.h"
#include "nn/io/parse.h"
#include "nn/io/staged.h"
#include "nn/parallel.h"
#include "nn/progress.h"
#include "phd/data/keypoints_io.h"
#include "phd/data/relabel.h"
#include "phd/data/upright.h"
#include "phd/fit/judge.h"
#include "phd/fit/sequence.h"
#include "smpl/body_layer.h"
#include "smpl/export/motion.h"
#include "smpl/render/render.h"
#include "tools/app/cli.h"
#include "tools/app/export_app.h"
#include "tools/app/jobs_app.h"

namespace app {

namespace {

const char* const kDemo = "examples/demo/subject_00";

// The options that name or describe an input: given none of them, phd_fit fits the demo.
const char* const kInputOptions[] = {"keypoints", "camera",  "camera-name", "focal",  "width",  "height-px", "calibration", "rest",
                                     "shape",     "subject", "height",      "weight", "frames", "init",      "truth"};

json::Value numbers(const double* x, int n) {
  json::Value a = json::Value::array();
  for (int i = 0; i < n; ++i) a.push_back(x[i]);
  return a;
}

// --shape: [beta...], {"beta": [...]} (subject.json of an earlier run) or {"betas": [...]}
// (the SMPL tools' name; a file with both must give them equal), the list also as one row
// [[beta...]] (a (1, n) array as NumPy's tolist writes it); at most the body model's B
// components (fewer are padded with zeros by the body model).
std::vector<double> read_shape_file(const std::string& path, int model_b) {
  std::vector<double> beta;
  std::string key = "beta";
  try {
    const json::Value v = json::Value::parse(nn::read_file(path), path);
    const json::Value* b = v.is_array() ? &v : v.find("beta");
    if (const json::Value* betas = v.is_object() ? v.find("betas") : nullptr) {
      if (b && b->dump() != betas->dump()) throw nn::IoError(path + ": \"beta\" and \"betas\" differ: give the shape once");
      if (!b) b = betas, key = "betas";
    }
    if (!b) b = &v.at("beta");  // the message names the missing key
    if (b->is_array() && b->size() == 1 && (*b)[0].is_array()) b = &(*b)[0];
    for (const json::Value& x : b->elements()) {
      const std::string component = key + "[" + std::to_string(beta.size()) + "]";
      if (!x.is_number() || !std::isfinite(x.as_number())) throw nn::IoError(path + ": " + component + " is not a finite number");
      if (std::fabs(x.as_number()) > 10)
        throw nn::IoError(path + ": " + component + " = " + nn::number_text(x.as_number()) + " is outside [-10, 10]");
      beta.push_back(x.as_number());
    }
  } catch (const json::Error& e) {
    throw nn::IoError(json::in_source(path, e));
  }
  if (beta.empty()) throw nn::IoError(path + ": " + key + " is empty");
  if (int(beta.size()) > model_b)
    throw nn::IoError(path + ": " + std::to_string(beta.size()) + " shape components, the body model has " + std::to_string(model_b));
  return beta;
}

// The external initialisation: a JSON list (one per frame) or {"frames": [...]}, each
// {"theta": [69], "phi": [3]} or {"pose": [72]}. Any other JSON (a camera file given by
// mistake, say) is an error naming the file and what an init file holds.
std::vector<std::vector<double>> read_init_file(const std::string& path, size_t frames) {
  const json::Value v = json::Value::parse(nn::read_file(path), path);
  const char* const expected =
      "an init file is a JSON list of per-frame poses or {\"frames\": [...]}, each {\"phi\", \"theta\"} or {\"pose\"}";
  const json::Value* frames_member = v.is_object() ? v.find("frames") : nullptr;
  if (!v.is_array() && !(frames_member && frames_member->is_array()))
    throw nn::IoError(path + ": not an init file (" + (v.is_object() ? "no \"frames\" list" : std::string("not a list")) + "; " + expected +
                      ")");
  const json::Value& list = v.is_array() ? v : *frames_member;
  if (list.size() != frames)
    throw nn::IoError(path + ": " + std::to_string(list.size()) + " initial poses for " + std::to_string(frames) + " frames");
  std::vector<std::vector<double>> out;
  for (size_t i = 0; i < list.size(); ++i) {
    const json::Value& f = list[i];
    const std::string where = path + ": frame " + std::to_string(i);
    std::vector<double> pose;
    auto append = [&](const json::Value& a, size_t n, const char* what) {
      if (!a.is_array() || a.size() != n) throw nn::IoError(where + ": " + what + " must have " + std::to_string(n) + " numbers");
      for (const json::Value& x : a.elements()) {
        // Axis-angle radians: anything beyond +-100 is no rotation anyone meant (and 1e300 is inf as a float).
        if (!x.is_number() || !(std::fabs(x.as_number()) <= 100))
          throw nn::IoError(where + ": " + what + " must hold finite numbers in [-100, 100]");
        pose.push_back(x.as_number());
      }
    };
    const json::Value* p = f.is_object() ? f.find("pose") : nullptr;
    const json::Value* phi = f.is_object() ? f.find("phi") : nullptr;
    const json::Value* theta = f.is_object() ? f.find("theta") : nullptr;
    if (p) {
      append(*p, 72, "pose");
    } else if (phi && theta) {
      append(*phi, 3, "phi");
      append(*theta, 69, "theta");
    } else {
      throw nn::IoError(where + ": neither \"pose\" nor both \"phi\" and \"theta\" (" + expected + ")");
    }
    out.push_back(pose);
  }
  return out;
}

render::Image overlay(const smpl::BodyLayer<float>& layer, const std::vector<double>& beta, const phd::FrameFit& fit, const smpl::Camera& K,
                      const float* coco, const render::Image* frame, const std::string& note) {
  const smpl::BodyModel& m = layer.model();
  render::Image bg = frame && !frame->empty() ? *frame : render::Image(K.width, K.height, render::Color{236, 236, 230});
  render::Canvas canvas(bg);
  if (fit.ok) {
    nn::Tape<float> tp(size_t(8) << 20);
    tp.set_grad_enabled(false);
    std::vector<float> b(beta.begin(), beta.end()), p(fit.pose, fit.pose + 72), t(fit.transl, fit.transl + 3);
    const nn::Tensor<float> tt = tp.constant(nn::Shape{1, 3}, t.data());
    const nn::Tensor<float> V =
        layer.vertices(tp, tp.constant(nn::Shape{1, int(b.size())}, b.data()), tp.constant(nn::Shape{1, 24, 3}, p.data()), &tt);
    render::MeshStyle style;
    style.color = render::Color{90, 150, 230};
    style.opacity = 0.6f;
    canvas.draw_mesh(smpl::Camera{K.fx, K.fy, K.cx, K.cy, canvas.width(), canvas.height()}, render::Mesh{V.data, m.V, m.faces.data(), m.F},
                     style);
  }
  float xy[34], conf[17];
  for (int k = 0; k < 17; ++k) {
    xy[2 * k] = coco[3 * k];
    xy[2 * k + 1] = coco[3 * k + 1];
    conf[k] = coco[3 * k + 2];
  }
  render::KeypointStyle ks;
  ks.radius = std::max(2.0, K.width / 400.0);
  ks.thickness = std::max(1.0, K.width / 800.0);
  render::draw_keypoints(canvas.image(), xy, conf, 17, phd::kCocoEdges, ks);
  if (!note.empty()) render::draw_text(canvas.image(), 8, 8, note, render::Color{200, 30, 30}, 2);
  return canvas.image();
}

// ---- the options ------------------------------------------------------------------

Cli fit_cli() {
  Cli cli("phd_fit",
          "Fit a personalised 3D body to every frame of a video's 2D keypoints: the shape once from a rest-pose frame "
          "(SHAPify, with the person's height and weight if known), then each frame's pose and position in camera "
          "space guided by the PointDiT point prior. Without arguments: the shipped demo (examples/demo). Many videos: "
          "phd_fit --jobs FILE [--shard I/N] [options for every job] (phd_fit --jobs FILE --help; tools/app/jobs_app.h).");
  cli.option("keypoints", "",
             "a folder of per-frame keypoint JSON files, or one file (one image, or many: COCO results, AlphaPose, mmpose video; "
             "or a NumPy .npy / .npz array [frames, (people,) K, 2 or 3]): COCO-17 (mmpose, ViTPose), OpenPose BODY_25 / BODY_25B / "
             "COCO-18, Halpe-26, MediaPipe Pose (BlazePose 33); whole body: COCO-WholeBody 133 (RTMPose / RTMW, DWPose) and its OpenPose "
             "order (134), Halpe-136 (AlphaPose)")
      .option("keypoint-format", "auto",
              "auto (from the content; BODY_25 vs BODY_25B from the geometry), coco17, body25, body25b, coco18, halpe26, wholebody133, "
              "openpose134, halpe136 or blazepose33")
      .option("person-index", "",
              "the subject is this person (its place in the file) of the first frame that has it; default: the most "
              "confident and largest, then followed from frame to frame")
      .option("person-box", "", "the subject is the person overlapping this box x0,y0,x1,y1 (pixels) in the first frame")
      .option("camera", "",
              "camera file: JSON with width, height, fx, fy, cx, cy (pixels) or a 3x3 intrinsic matrix \"K\" and the size; or "
              "a calibration of several cameras (JSON, or Pose2Sim / Anipose Calib.toml)")
      .option("camera-name", "",
              "the camera of a calibration of several (its table or \"name\"); default: the one whose name is in the --keypoints path")
      .option("focal", "",
              "instead of --camera: the focal length in pixels (needs --width and --height-px; the centre is the image centre); "
              "without either, it is assumed from the image size (0.75 x its diagonal), which --width / --height-px or --frames give")
      .option("width", "", "image width in pixels (with --focal, or alone for an assumed focal length)")
      .option("height-px", "", "image height in pixels (with --focal, or alone for an assumed focal length)")
      .option("calibration", "auto",
              "the rest-pose frame's keypoint file for SHAPify (JSON of one image, or a .npy / .npz of one frame), or auto: the "
              "video's frame closest to a rest pose")
      .option("rest", "auto", "the calibration frame's pose: T (T-pose), I (arms down) or auto (both tried)")
      .option("shape", "", "instead of --calibration: a known shape, JSON [beta...], {\"beta\": [...]} or {\"betas\": [...]}")
      .option("subject", "", "subject JSON with height (m) and weight (kg), instead of --height / --weight")
      .option("height", "", "the person's height in metres (optional; improves the shape)")
      .option("weight", "", "the person's weight in kg (optional, with --height)")
      .option("frames", "", "a folder of the video frames (PNG/JPEG named like the keypoint files) for the overlays")
      .option("init", "", "initial poses (a regressor's output): JSON list per frame of {phi, theta} or {pose}")
      .option("truth", "", "a benchmark truth.json: print MPJPE, PA-MPJPE, C-MPJPE and pelvis error")
      .option("body-model", "weights/body/phd_neutral.npz", "body model .npz (ours or your own SMPL file)")
      .option("weights", "weights/pointdit.safetensors", "PointDiT weights")
      .option("out", "out/fit", "output folder")
      .option("threads", "0", "OpenMP threads (0: the default)")
      .option("iterations", "100", "fitting iterations per frame")
      .option("refresh-every", std::to_string(phd::FitOptions{}.refresh_every), "iterations between point-distillation rounds")
      .option("guidance", nn::number_text(phd::FitOptions{}.guidance),
              "classifier-free guidance weight of the prior (1: one network pass per step)")
      .option("sampler-steps", std::to_string(phd::FitOptions{}.sampler_steps),
              "steps of the prior's sampler from noise; a re-noised round runs the share its level leaves (docs/method.md §4)")
      .option("batch", std::to_string(phd::FitOptions{}.batch), "frames fitted together (one network call per sampler step)")
      .option("shape-dims", "10", "shape components fitted by SHAPify")
      .option("seed", "1", "random seed (prior samples and re-noising)")
      .option("hypotheses", std::to_string(phd::FitOptions{}.hypotheses),
              "prior samples per frame, each fitted, the fits averaged (1: one start); under the sequence stage one unless given")
      .option("bvh", "", "also write the motion as BVH (the subject's skeleton, Y-up world, centimetres)")
      .option("gltf", "", "also write the mesh, its skin and the motion as binary glTF 2.0 (.glb), with the video camera")
      .option("npz", "", "also write the motion as SMPL parameters (.npz: poses, trans, betas, mocap_framerate, valid; Y-up world)")
      .option("fps", "30", "the video's frame rate: the animations' frame time")
      .option("smoothing", "1",
              "the sequence stage's smoothing over time: its acceleration terms' weights times this, from 0.1 to 100 (below 1: "
              "each frame nearer its own keypoints, jitter and all; 2-4: steadier, for an animation of slow motion, fast motion "
              "loses detail; --per-frame: no stage)");
  cli.flag("per-frame", "fit every frame on its own (no sequence stage; the default for 3 or more frames smooths them over time)")
      .flag("no-prior", "fit the 2D keypoints only (no point distillation)")
      .flag("no-angle", "point distillation with the point term only (no angle term)")
      .flag("previous-init", "start each frame from the previous frame's result")
      .flag("obj", "also write meshes/NNNNNN.obj per frame")
      .flag("no-images", "skip the overlay pictures and the contact sheet")
      .flag("keep-labels",
            "keep the detector's left and right as they are (default: a part whose labels the frames around contradict, a "
            "knee or ankle pair swapped or a mirrored body, is swapped back)")
      .flag("strict", "fail (exit 1, nothing written) when any frame is flagged (skipped, subject_lost, high_reprojection, ...)");
  return cli;
}

void parse(Cli& cli, std::vector<std::string> args) {
  std::vector<char*> argv{const_cast<char*>("phd_fit")};
  for (std::string& a : args) argv.push_back(&a[0]);
  cli.parse(int(argv.size()), argv.data());
}

// The PNG / JPEG files of a folder, in the natural order of their names; hidden files (macOS's
// "._000001.png" beside each image copied to a USB disk) and folders are none.
std::vector<std::string> image_files(const std::string& dir) {
  std::vector<std::string> out;
  for (const std::string& n : nn::list_dir(dir)) {
    if (n[0] == '.' || nn::is_dir(dir + "/" + n)) continue;
    const size_t dot = n.rfind('.');
    std::string ext = dot == std::string::npos ? "" : n.substr(dot + 1);
    for (char& c : ext) c = char(std::tolower(static_cast<unsigned char>(c)));
    if (ext == "png" || ext == "jpg" || ext == "jpeg") out.push_back(n);
  }
  std::sort(out.begin(), out.end(), phd::natural_less);
  for (std::string& n : out) n = dir + "/" + n;
  return out;
}

// The size of the first PNG or JPEG in a folder of video frames whose header reads (they
// all have one size: find_images checks each against the camera); false when there is none,
// the first one's error when none reads.
bool first_image_size(const std::string& dir, int* width, int* height) {
  if (!nn::is_dir(dir)) throw nn::IoError(dir + ": no such folder");
  const std::vector<std::string> all = image_files(dir);
  if (all.empty()) return false;
  std::string first_error;
  for (const std::string& p : all) {
    try {
      render::Image::info(p, width, height);
      return true;
    } catch (const nn::IoError& e) {
      if (first_error.empty()) first_error = e.what();
    }
  }
  throw nn::IoError(first_error + " (and every other image in the folder)");
}

smpl::Camera read_job_camera(const Cli& cli, bool* focal_assumed, std::string* camera_name, std::vector<std::string>* notes) {
  smpl::Camera K;
  *focal_assumed = false;
  auto size_options = [&] {
    K.width = int(cli.integer("width", 1, 16384));
    K.height = int(cli.integer("height-px", 1, 16384));
    if (double(K.width) * K.height > double(1 << 30)) throw UsageError("--width x --height-px is above 2^30 pixels");
  };
  if (!cli.str("camera").empty()) {
    K = phd::read_camera(cli.str("camera"), {cli.str("camera-name"), cli.str("keypoints")}, camera_name, notes);
  } else if (!cli.str("focal").empty()) {
    if (cli.str("width").empty() || cli.str("height-px").empty()) throw UsageError("--focal needs --width and --height-px");
    K.fx = K.fy = cli.num("focal", 1e-3, 1e6);
    size_options();
  } else {
    // No camera: the image size from --width / --height-px or the video frames, the focal
    // length assumed from it (kAssumedFocalPerDiagonal, fit_app.h).
    if (!cli.str("width").empty() && !cli.str("height-px").empty())
      size_options();
    else if (cli.str("frames").empty() || !first_image_size(cli.str("frames"), &K.width, &K.height))
      throw UsageError(
          "give --camera FILE, --focal F --width W --height-px H, or the image size alone (--width W --height-px H, or --frames "
          "DIR) for an assumed focal length");
    K.fx = K.fy = kAssumedFocalPerDiagonal * std::hypot(double(K.width), double(K.height));
    *focal_assumed = true;
  }
  if (cli.str("camera").empty()) {
    K.cx = 0.5 * (K.width - 1);
    K.cy = 0.5 * (K.height - 1);
  }
  // A file's camera is checked as it is read; the others here, by the same rules.
  if (cli.str("camera").empty()) phd::check_camera(K, *focal_assumed ? "the assumed camera" : "--focal");
  return K;
}

// The person's height and weight: a subject file, overridden by --height / --weight.
void read_job_measurements(const Cli& cli, FitJob& job) {
  double& height = job.height;
  double& weight = job.weight;
  if (!cli.str("subject").empty()) {
    const phd::Subject s = phd::read_subject(cli.str("subject"));
    height = s.height;
    weight = s.weight;
    // read_subject checks the ranges of those given; --subject needs both (a file with one
    // of them, or an empty one, is no subject, whatever --height / --weight add).
    if (!(height > 0) || !(weight > 0))
      throw nn::IoError(cli.str("subject") + ": a subject file needs both \"height\" (metres) and \"weight\" (kilograms); it has " +
                        (height > 0   ? "no \"weight\""
                         : weight > 0 ? "no \"height\""
                                      : "neither"));
  }
  // The ranges of a subject file (phd::read_subject): metres and kilograms.
  if (!cli.str("height").empty()) height = cli.height_m("height");
  if (!cli.str("weight").empty()) weight = cli.num("weight", 10, 400);
  if ((height > 0) != (weight > 0)) throw UsageError("give both --height and --weight, or neither");
}

// ---- the run ------------------------------------------------------------------------

// The names of the parts in a phd::fix_left_right_swaps mask.
json::Value swapped_parts(uint32_t mask) {
  json::Value names = json::Value::array();
  for (int p = 0; p < phd::kSwapPartCount; ++p)
    if (mask & (1u << p)) names.push_back(phd::swap_part_name(p));
  return names;
}

// "phd_fit: left/right swapped back in 3 frames (knees 2, ankles 1) ..." when any was
// (frames: those of swapped not 0).
void print_swaps(const std::vector<uint32_t>& swapped, int frames) {
  if (!frames) return;
  int per_part[phd::kSwapPartCount] = {};
  for (uint32_t x : swapped)
    for (int p = 0; p < phd::kSwapPartCount; ++p) per_part[p] += (x >> p) & 1;
  std::string parts;
  for (int p = 0; p < phd::kSwapPartCount; ++p)
    if (per_part[p]) parts += (parts.empty() ? "" : ", ") + std::string(phd::swap_part_name(p)) + " " + std::to_string(per_part[p]);
  std::fprintf(stderr,
               "phd_fit: the detector's left and right swapped back where the frames around contradict them: %d frame%s (%s; "
               "results.json: left_right_swapped; --keep-labels keeps them)\n",
               frames, frames == 1 ? "" : "s", parts.c_str());
}

// The subject's COCO-17 points of every frame.
std::vector<const float*> subject_points(const std::vector<phd::Keypoints2D>& kps) {
  std::vector<const float*> out;
  for (const phd::Keypoints2D& k : kps) out.push_back(k.coco);
  return out;
}

// The frames with the subject's points turned k quarter turns (phd/data/upright.h).
std::vector<phd::Keypoints2D> turned(std::vector<phd::Keypoints2D> kps, const smpl::Camera& K, int k) {
  for (phd::Keypoints2D& f : kps) {
    phd::turn_points(f.coco, smpl::kCocoKeypoints, K, k);
    phd::turn_points(f.feet, phd::kFeet, K, k);
    phd::turn_points(f.head_top, 1, K, k);
  }
  return kps;
}

void print_turns(const phd::UprightVote& v, const std::string& source) {
  std::fprintf(stderr,
               "phd_fit: %s: the person's torso points %s in %d of the %d frames where it is seen: the video is turned (a "
               "phone's rotation not applied?); fitted in the camera turned upright by %d degrees clockwise, the results in the "
               "video's own camera\n",
               source.c_str(),
               v.turns == 1   ? "to the image's left"
               : v.turns == 2 ? "down"
                              : "to the image's right",
               v.votes[v.turns], v.voting, 90 * v.turns);
}

constexpr double kMaxUsualBeta = 5;  // shape components beyond this many standard deviations: warned about
constexpr double kRestRollDeg = 5;   // a rest frame's torso slanted more than this: SHAPify in the camera rolled upright too

// Everything read and checked before the work starts.
struct FitInputs {
  std::vector<phd::Keypoints2D> kps;  // every frame, the subject selected (phd/data/track.h)
  std::string format_note;            // how the keypoint layout was decided
  bool normalised = false;            // the coordinates were read as shares of the image size
  bool no_rest_frame = false;         // --calibration auto found no frame showing the whole body
  std::string image_note;             // a warning: many keypoints outside the camera's image
  phd::TrackSummary track;
  std::vector<uint32_t> swapped;   // per frame: the parts whose left and right were swapped back (phd/data/relabel.h)
  int swapped_frames = 0;          // the frames of swapped not 0
  std::vector<uint8_t> on_a_line;  // per frame: the subject's keypoints all on one line (skipped)
  smpl::BodyModel model;
  std::unique_ptr<phd::PointPrior> prior;
  std::vector<std::vector<double>> init;  // empty: none given
  phd::Keypoints2D cal;                   // the calibration frame (without --shape)
  // The video turned by quarter turns (a phone's rotation not applied; phd/data/upright.h):
  // fitted in the camera turned upright, the results turned back. cal_turns: the calibration
  // frame's own (its torso's, else the video's).
  phd::UprightVote upright;
  int cal_turns = 0;
  std::vector<std::string> images;  // per frame the video frame's file; "" where there is none
  int missing_images = 0;
  eval::SubjectTruth truth;  // --truth, read and checked before the fit
};

// People whose keypoints all lie on one line are no body (an exporter's fault): dropped
// before the tracking, the frame's skip saying why when nobody is left.
void drop_line_people(FitInputs& in) {
  in.on_a_line.assign(in.kps.size(), 0);
  for (size_t i = 0; i < in.kps.size(); ++i) {
    std::vector<phd::Person>& people = in.kps[i].people;
    const size_t n = people.size();
    people.erase(std::remove_if(people.begin(), people.end(), [](const phd::Person& p) { return phd::keypoints_on_a_line(p.coco); }),
                 people.end());
    if (people.size() == n) continue;
    in.on_a_line[i] = 1;
    in.kps[i].select_highest();  // as read (the tracker chooses again)
  }
}

// The video frame named like each keypoint frame (OpenPose's <image>_keypoints.json is
// <image>); when no name matches and the folder holds one image per keypoint frame (a COCO
// results file's numeric image ids, say), the images in the order of their names, with a
// note. Each is checked for its size without decoding it: the overlays decode one at a time.
// One whose header does not read (a file cut short, not an image) is drawn on grey like a
// missing one, with a note; an error only when no image found reads.
std::vector<std::string> find_images(const FitJob& job, const std::vector<phd::Keypoints2D>& kps, int* missing, std::string* note) {
  std::vector<std::string> images(kps.size());
  *missing = 0;
  if (job.images.empty() || !job.overlays) return images;
  const std::string& dir = job.images;
  if (!nn::is_dir(dir)) throw nn::IoError(dir + ": no such folder");
  // Each image under its name without the extension (any case of .png, .jpg, .jpeg) and
  // under its whole name: a frame's name may come with its extension (a COCO file_name).
  const std::vector<std::string> all = image_files(dir);
  std::map<std::string, std::string> by_name;
  for (const std::string& p : all) {
    const std::string name = p.substr(dir.size() + 1);
    by_name.emplace(name, p);
    by_name.emplace(name.substr(0, name.rfind('.')), p);
  }
  for (size_t i = 0; i < kps.size(); ++i) {
    const auto it = by_name.find(kps[i].image);
    if (it != by_name.end()) images[i] = it->second;
    *missing += images[i].empty();
  }
  if (*missing == int(kps.size())) {
    if (all.size() != kps.size())
      throw nn::IoError(dir + ": no image named like the keypoint frames (looked for " + dir + "/" + kps[0].image +
                        ".png or .jpg), and its " + std::to_string(all.size()) + " images are not one per keypoint frame (" +
                        std::to_string(kps.size()) + ")");
    images = all;
    *missing = 0;
    *note = dir + ": no image named like the keypoint frames; its " + std::to_string(all.size()) +
            " images taken in the order of their names, one per frame";
  }
  int turned = 0, orientation = 1;  // frames with an EXIF orientation; the first one's
  std::string first_turned, first_broken;
  int broken = 0, present = 0;  // images whose header does not read: drawn on grey, as a missing one
  for (std::string& p : images) {
    if (p.empty()) continue;
    ++present;
    int w = 0, h = 0, o = 1;
    try {
      render::Image::info(p, &w, &h, &o);
    } catch (const nn::IoError& e) {
      if (broken++ == 0) first_broken = e.what();
      p.clear();
      ++*missing;
      continue;
    }
    if (o != 1 && turned++ == 0) first_turned = p, orientation = o;
    if (w != job.K.width || h != job.K.height)
      throw nn::IoError(p + ": the image is " + std::to_string(w) + "x" + std::to_string(h) + (o >= 5 ? " as shown" : "") +
                        ", the camera says " + std::to_string(job.K.width) + "x" + std::to_string(job.K.height) +
                        (o != 1 ? " (its EXIF orientation " + std::to_string(o) + " is applied, as OpenCV and image viewers do)" : ""));
  }
  if (broken > 0 && broken == present) throw nn::IoError(first_broken + " (and every other video frame found: not images?)");
  if (broken > 0)
    *note += (note->empty() ? "" : "; ") + std::to_string(broken) +
             (broken == 1 ? " video frame does not read as an image (drawn on grey): "
                          : " video frames do not read as images (drawn on grey), the first: ") +
             first_broken;
  if (turned > 0)
    *note += (note->empty() ? "" : "; ") + first_turned + (turned > 1 ? " and " + std::to_string(turned - 1) + " more frames" : "") +
             ": EXIF orientation " + std::to_string(orientation) +
             (orientation >= 5 ? " (stored turned by 90 degrees)" : " (stored turned or mirrored)") +
             ", applied as OpenCV and image viewers do: the overlays show the picture upright, as a detector reading it with OpenCV "
             "saw it (keypoints from one that read the stored pixels land beside the body)";
  return images;
}

// One keypoint frame of a file: JSON of one image, or a NumPy array (.npy / .npz, as
// --keypoints reads them) of exactly one frame.
phd::Keypoints2D read_one_frame(const std::string& path, phd::KeypointFormat f) {
  const size_t dot = path.rfind('.');
  const std::string ext = dot == std::string::npos ? "" : path.substr(dot);
  if (ext != ".npy" && ext != ".npz") return phd::read_keypoints_file(path, f);
  const std::vector<phd::Keypoints2D> frames = phd::read_keypoint_sequence(path, f).frames;
  if (frames.size() != 1)
    throw nn::IoError(path + ": " + std::to_string(frames.size()) +
                      " frames of keypoints; the calibration is one rest-pose frame ([K, 2 or 3], [1, K, 2 or 3] or [1, people, K, 2 "
                      "or 3])");
  return frames[0];
}

// The calibration frame, in the video's layout when the video's was told from geometry
// (both come from the same detector).
phd::Keypoints2D read_calibration(const FitJob& job, phd::KeypointFormat video) {
  const bool openpose75 = video == phd::KeypointFormat::Body25 || video == phd::KeypointFormat::Body25B;
  const phd::KeypointFormat f = job.format != phd::KeypointFormat::Auto ? job.format : openpose75 ? video : phd::KeypointFormat::Auto;
  try {
    return read_one_frame(job.calibration, f);
  } catch (const nn::IoError&) {
    if (f == phd::KeypointFormat::Auto) throw;
    return read_one_frame(job.calibration, phd::KeypointFormat::Auto);  // another layout after all: its own
  }
}

// Detectors place keypoints inside the image they saw (a few beyond its edge, for a limb
// the edge cut off). When more than 1 in 50 of the confident ones lie beyond it by more than
// 2 % of its side, the camera may not be this video's (a portrait video with a landscape
// camera, say: the principal point is then elsewhere too, and the fit puts the body metres
// from where the video shows it), or limbs are out of view: a warning (returned). So is
// every one of them in the image's top-left quarter (a downscaled copy's pixels). Never an
// error: a crop's keypoints in the full image's coordinates are as real.
std::string check_keypoints_in_image(const std::vector<phd::Keypoints2D>& frames, const smpl::Camera& K, const std::string& source) {
  int seen = 0, far = 0, beyond = 0;
  double x_lo = INFINITY, x_hi = -INFINITY, y_lo = INFINITY, y_hi = -INFINITY;
  auto outside = [&](const float* p, double margin) {
    const double mx = margin * K.width, my = margin * K.height;
    return p[0] < -mx || p[0] > K.width + mx || p[1] < -my || p[1] > K.height + my;
  };
  auto count = [&](const float* pts, int n) {
    for (int k = 0; k < n; ++k) {
      const float* p = pts + 3 * k;
      if (!(p[2] >= 0.3f) || !std::isfinite(p[0]) || !std::isfinite(p[1])) continue;  // the confident ones
      ++seen;
      x_lo = std::min(x_lo, double(p[0])), x_hi = std::max(x_hi, double(p[0]));
      y_lo = std::min(y_lo, double(p[1])), y_hi = std::max(y_hi, double(p[1]));
      far += outside(p, 0.1);
      beyond += outside(p, 0.02);
    }
  };
  for (const phd::Keypoints2D& f : frames)
    for (const phd::Person& p : f.people) count(p.coco, smpl::kCocoKeypoints), count(p.feet, phd::kFeet), count(p.head_top, 1);
  if (seen < 10) return "";
  char buf[400];
  // Every one in the top-left quarter (or ninth, ...) of the image, over the whole video:
  // detections on a downscaled copy of the frames, read as pixels of the full size, put the
  // person where the overlay shows nobody and twice as far (or more) from the camera.
  const double share = std::max((x_hi + 1) / K.width, (y_hi + 1) / K.height);  // of the image's side
  if (beyond == 0 && share <= 0.5) {
    std::snprintf(buf, sizeof buf,
                  ": every one of the %d confident keypoints lies in the top-left quarter of the camera's %dx%d image (x up to %.0f, "
                  "y up to %.0f px): were they detected on a downscaled copy of the frames (%dx%d or smaller)?",
                  seen, K.width, K.height, x_hi, y_hi, K.width / 2, K.height / 2);
    return source + buf +
           " Then the camera is not theirs: scale them to its size, or give the copy's camera; the depths and positions are off if so";
  }
  if (beyond * 50 <= seen) return "";
  std::snprintf(buf, sizeof buf,
                ": %d of the %d confident keypoints lie outside the camera's %dx%d image (they span x %.0f to %.0f, y %.0f to %.0f px)",
                beyond, seen, K.width, K.height, x_lo, x_hi, y_lo, y_hi);
  if (far * 10 > seen)
    return source + buf +
           ", far beyond it: the camera is not this video's (width and height swapped, a portrait video with a landscape camera?), "
           "or the keypoints are not in its pixels; the depths and positions are off if so";
  return source + buf + ": is the camera this video's (width and height swapped?), or are limbs out of view?";
}

FitInputs load_inputs(const FitJob& job, bool quiet) {
  FitInputs in;
  phd::KeypointSequence seq = phd::read_keypoint_sequence(job.keypoints, job.format);
  in.kps = std::move(seq.frames);
  in.format_note = seq.format_note;
  if (!quiet) std::fprintf(stderr, "phd_fit: %zu frames of keypoints: %s\n", in.kps.size(), in.format_note.c_str());
  // Coordinates in [0, 1] are a share of the image size, never pixels (a whole person inside one pixel).
  in.normalised = phd::normalised_coordinates(in.kps);
  if (in.normalised) {
    phd::scale_coordinates(in.kps, job.K.width, job.K.height);
    if (!quiet)
      std::fprintf(
          stderr,
          "phd_fit: %s: every keypoint lies in [0, 1] x [0, 1] (or a little beyond): read as normalised, scaled by the image size %dx%d\n",
          job.keypoints.c_str(), job.K.width, job.K.height);
  }
  in.image_note = check_keypoints_in_image(in.kps, job.K, job.keypoints);
  if (!quiet && !job.size_note.empty()) std::fprintf(stderr, "phd_fit: %s\n", job.size_note.c_str());
  if (!quiet && !job.camera_name.empty())
    std::fprintf(stderr, "phd_fit: camera %s of %s\n", job.camera_name.c_str(), job.camera_file.c_str());
  if (!quiet && job.focal_assumed)
    std::fprintf(stderr,
                 "phd_fit: no camera given: focal length assumed %.0f px (%.2f x the %dx%d image's diagonal); the depths are only as "
                 "right as that (give --camera or --focal)\n",
                 job.K.fx, kAssumedFocalPerDiagonal, job.K.width, job.K.height);
  drop_line_people(in);
  try {
    in.track = phd::track_subject(in.kps, job.track);
  } catch (const std::invalid_argument& e) {
    throw UsageError(e.what());
  }
  if (in.track.first < 0)
    throw nn::IoError(
        job.keypoints + ": no person in any frame (" +
        (in.kps.size() == 1 ? std::string("its one frame has") : "none of its " + std::to_string(in.kps.size()) + " frames has") +
        " a person with two keypoints seen)");
  if (job.relabel) in.swapped = phd::fix_left_right_swaps(in.kps, phd::frame_number_gaps(in.kps));
  in.swapped.resize(in.kps.size(), 0);
  in.swapped_frames = int(in.swapped.size()) - int(std::count(in.swapped.begin(), in.swapped.end(), 0u));
  if (!quiet) print_swaps(in.swapped, in.swapped_frames);
  in.upright = phd::upright_turns(subject_points(in.kps));
  if (!quiet && in.upright.turns) print_turns(in.upright, job.keypoints);
  in.model = smpl::BodyModel::load(job.body_model);
  const bool prior_needed = job.fit.prior || (job.init.empty() && !job.previous_init);
  if (prior_needed) in.prior.reset(new phd::PointPrior(phd::PointPrior::load(job.weights)));
  if (!job.init.empty()) in.init = read_init_file(job.init, in.kps.size());
  if (job.shape.empty() && job.calibration != "auto") {
    in.cal = read_calibration(job, seq.format);
    std::vector<phd::Keypoints2D> cal = {in.cal};
    if (phd::normalised_coordinates(cal)) {
      phd::scale_coordinates(cal, job.K.width, job.K.height);
      in.cal = cal[0];
    }
    if (in.image_note.empty()) in.image_note = check_keypoints_in_image(cal, job.K, job.calibration);
  }
  if (job.shape.empty() && job.calibration == "auto") {  // the video's frame closest to a rest pose
    const int f = phd::pick_rest_frame(in.upright.turns ? turned(in.kps, job.K, in.upright.turns) : in.kps);
    if (f >= 0) in.cal = in.kps[size_t(f)];
    in.no_rest_frame = f < 0;  // make_shape falls back to the mean shape (scaled to the height when given)
  }
  if (job.shape.empty() && !in.no_rest_frame) {
    const phd::UprightVote own = phd::upright_turns({in.cal.coco});
    in.cal_turns = own.voting ? own.turns : in.upright.turns;
  }
  std::string images_note;
  in.images = find_images(job, in.kps, &in.missing_images, &images_note);
  if (!quiet && !images_note.empty()) std::fprintf(stderr, "phd_fit: %s\n", images_note.c_str());
  if (!job.truth.empty()) {
    in.truth = eval::read_truth(job.truth);
    if (in.truth.frames.size() != in.kps.size())
      throw nn::IoError(job.truth + ": " + std::to_string(in.truth.frames.size()) + " truth frames for " + std::to_string(in.kps.size()) +
                        " keypoint frames");
  }
  return in;
}

struct FitShape {
  std::vector<double> beta;
  std::vector<std::string> warnings;
  json::Value subject = json::Value::object();  // results.json's "subject"
};

// The shape from --shape, else SHAPify of the calibration frame.
FitShape make_shape(const FitJob& job, const FitInputs& in, bool quiet) {
  FitShape s;
  const smpl::BodyModel& model = in.model;
  if (!job.shape.empty()) {
    s.beta = read_shape_file(job.shape, model.B);
    s.subject.set("source", job.shape);
  } else if (in.no_rest_frame) {  // e.g. a webcam's upper body: no frame to calibrate from
    if (job.shape_dims > model.B)
      throw UsageError("--shape-dims " + std::to_string(job.shape_dims) + ": the body model has " + std::to_string(model.B) +
                       " components");
    s.beta = phd::height_shape(model, job.height, job.shape_dims);
    const std::string what = job.height > 0 ? "the mean shape scaled to the given height" : "the mean shape (no height given)";
    s.subject.set("source", what + "; --calibration auto: no frame shows the whole body");
    s.warnings.push_back(job.keypoints + ": --calibration auto: no frame shows the whole body (every limb's keypoints); the shape is " +
                         what + " (give --calibration FILE or --shape FILE for the subject's own)");
  } else {
    if (job.shape_dims > model.B)
      throw UsageError("--shape-dims " + std::to_string(job.shape_dims) + ": the body model has " + std::to_string(model.B) +
                       " components");
    const phd::Keypoints2D& cal = in.cal;
    if (phd::all_zero_confidence(cal)) throw nn::IoError(cal.source + ": the calibration frame has no keypoint with confidence");
    phd::ShapifyOptions so;
    so.shape_dims = job.shape_dims;
    phd::ShapifyInput si;
    std::copy(cal.coco, cal.coco + 51, si.coco);
    si.K = phd::turn_camera(job.K, in.cal_turns);  // the shape does not depend on the camera's roll
    phd::turn_points(si.coco, smpl::kCocoKeypoints, job.K, in.cal_turns);
    si.rest = job.rest;
    si.height = job.height;
    si.weight = job.weight;
    phd::ShapifyResult sr;
    double roll = 0;
    try {
      const phd::Shapifier shapifier(model, so);
      sr = shapifier.run(si);
      // A rest frame slanted by more than kRestRollDeg (a tilted camera, a high one's
      // perspective) is fitted again in the camera rolled upright (SHAPify's own roll moves a
      // few degrees at most), and the fit of the lower keypoint error kept.
      double theta = 0;
      if (phd::torso_roll(si.coco, &theta) && std::fabs(theta) > kRestRollDeg * M_PI / 180) {
        phd::ShapifyInput rolled = si;
        phd::roll_points(rolled.coco, smpl::kCocoKeypoints, si.K, theta);
        rolled.K = phd::roll_camera(si.K);
        phd::ShapifyResult r = shapifier.run(rolled);
        const double both = sr.seconds + r.seconds;  // the time reported is the two fits'
        if (r.loss_rep < sr.loss_rep) sr = std::move(r), roll = theta;
        sr.seconds = both;
      }
    } catch (const std::invalid_argument& e) {
      throw nn::IoError(cal.source + ": " + std::string(e.what()).substr(std::string("shapify: ").size()));
    }
    s.beta = sr.shape();
    s.subject.set("source", "SHAPify of " + cal.source + (job.height > 0 ? " with height and weight" : " without measurements") +
                                (sr.poor ? "; the fit was poor: the mean shape scaled to the height instead" : ""));
    json::Value c = json::Value::object();
    c.set("reprojection_px", sr.loss_rep);
    c.set("poor", sr.poor);
    c.set("poor_threshold_px", sr.poor_threshold_px);
    c.set("rest", sr.rest == phd::RestPose::IPose ? "I" : "T");
    c.set("start_yaw_deg", sr.start_yaw * 180 / M_PI);
    c.set("rolled_deg", roll * 180 / M_PI + 90 * in.cal_turns);  // the camera turned this much for the fit
    c.set("beta_term", sr.loss_beta);
    c.set("height_term", sr.loss_height);
    c.set("weight_term", sr.loss_weight);
    c.set("seconds", sr.seconds);
    s.subject.set("calibration", c);
    c.set("box_px", sr.box_px);
    const std::string why = sr.too_small ? "the person is " + nn::number_text(sr.box_px) + " px tall, too small to tell a build from"
                                         : "keypoint error " + nn::number_text(sr.loss_rep) + " px";
    if (!quiet)
      std::fprintf(stderr, "phd_fit: SHAPify of %s %.2f s: height %.3f m, weight %.1f kg, keypoint error %.1f px%s\n", cal.source.c_str(),
                   sr.seconds, sr.height, sr.weight, sr.loss_rep,
                   sr.poor ? ("; the fit is poor (" + why + "): using the mean shape scaled to the given height instead").c_str() : "");
    if (sr.poor)
      s.warnings.push_back(cal.source + ": the calibration fit is poor (" + why + "); the shape is the mean shape scaled to the height");
    // Shape components beyond about +-5 lie outside the body model's population (the
    // components are in standard deviations): a height and weight met there, a very heavy
    // or very light build for the height, give a mesh that may look unlike the person.
    double largest = 0;
    for (double b : s.beta) largest = std::max(largest, std::fabs(b));
    if (!sr.poor && largest > kMaxUsualBeta)
      s.warnings.push_back(cal.source + (job.height > 0 ? ": the shape meeting the given height and weight" : ": the fitted shape") +
                           " lies far outside the body model's population (a " + "component at " +
                           nn::number_text(std::round(largest * 10) / 10) + " standard deviations): the mesh may look unlike the person");
  }
  const smpl::VolumePolynomial vol(model, int(s.beta.size()));
  s.subject.set("beta", numbers(s.beta.data(), int(s.beta.size())));
  s.subject.set("height", smpl::body_height(model, s.beta.data(), int(s.beta.size())));
  s.subject.set("weight", vol.weight(s.beta.data()));
  if (job.height > 0) {
    s.subject.set("given_height", job.height);
    s.subject.set("given_weight", job.weight);
  }
  return s;
}

struct FitRun {
  std::vector<phd::FrameFit> fits;
  std::vector<uint8_t> interpolated;  // per frame: filled in by the sequence stage, not fitted
  std::vector<uint32_t> rejected;     // per frame: the flags of a per-frame fit the stage rejected (filled instead)
  std::vector<uint32_t> flags;        // per frame (phd/fit/judge.h)
  double sequence_seconds = -1;       // the sequence stage's time (-1: per-frame fitting)
  int segments = 0;                   // the sequence stage's (a cut or a gap in the frame numbers starts one)
  int gaps = 0;                       // frames after a gap in the frame numbers
  phd::FitTiming timing;
  // Per fitted frame: the 45 joints in camera coordinates (the tail of the prior's points; the
  // 238 surface points before them are not kept: 5.7 KB a frame, 600 MB over an hour of video).
  std::vector<std::vector<double>> joints;
};

FitRun fit_frames(const FitJob& job, const FitInputs& in, const std::vector<double>& beta, bool quiet) {
  std::vector<phd::FrameInput> frames(in.kps.size());
  const int turns = in.upright.turns;
  const smpl::Mat3 R_turn = phd::quarter_turn_rotation(turns);
  const std::vector<uint8_t> gaps = phd::frame_number_gaps(in.kps);
  FitRun run;
  for (size_t i = 0; i < in.kps.size(); ++i) {
    std::copy(in.kps[i].coco, in.kps[i].coco + 51, frames[i].coco);
    std::copy(in.kps[i].feet, in.kps[i].feet + phd::kFeet * 3, frames[i].feet);
    std::copy(in.kps[i].head_top, in.kps[i].head_top + 3, frames[i].head_top);
    frames[i].K = job.K;
    frames[i].gap_before = gaps[i];
    run.gaps += gaps[i];
    if (!in.init.empty()) {
      frames[i].has_init = true;
      std::copy(in.init[i].begin(), in.init[i].end(), frames[i].init_pose);
    }
    if (turns) {  // fitted in the camera turned upright
      phd::turn_points(frames[i].coco, smpl::kCocoKeypoints, job.K, turns);
      phd::turn_points(frames[i].feet, phd::kFeet, job.K, turns);
      phd::turn_points(frames[i].head_top, 1, job.K, turns);
      frames[i].K = phd::turn_camera(job.K, turns);
      if (frames[i].has_init) phd::rotate_root(frames[i].init_pose, R_turn);
    }
  }
  std::unique_ptr<nn::ProgressBar> bar;
  if (!quiet) bar.reset(new nn::ProgressBar("fitting", long(frames.size()), "frames"));
  const auto progress = [&](int done, int) {
    if (bar) bar->update(done);
  };
  if (job.sequence && frames.size() >= 3) {  // a video: the per-frame fits, then the sequence stage over them
    const phd::SequenceFitter sf(in.model, in.prior.get(), beta, job.fit, job.seq);
    std::unique_ptr<nn::ProgressBar> stage;  // the per-frame fits' bar ends, the stage's starts
    const auto stage_progress = [&](int done, int total) {
      if (quiet) return;
      if (!stage) {
        if (bar) bar->finish();
        stage.reset(new nn::ProgressBar("sequence stage", total, "frames"));
      }
      stage->update(done);
    };
    phd::SequenceFit sq = sf.fit(frames, &run.timing, progress, stage_progress);
    if (bar) bar->finish();
    if (stage) stage->finish();
    run.fits = std::move(sq.frames);
    run.interpolated = std::move(sq.interpolated);
    run.rejected = std::move(sq.rejected);
    run.sequence_seconds = sq.seconds;
    for (int s : sq.segment) run.segments = std::max(run.segments, s + 1);
  } else {
    run.fits = phd::Fitter(in.model, in.prior.get(), beta, job.fit).fit(frames, &run.timing, progress);
    if (bar) bar->finish();
  }
  if (turns) {  // back into the video's camera
    const std::vector<double> J0 = in.model.shaped_joints(beta.data(), int(beta.size()));
    for (phd::FrameFit& f : run.fits)
      if (f.ok) phd::rotate_fit(f, R_turn, J0.data());
  }
  run.interpolated.resize(run.fits.size(), 0);
  run.rejected.resize(run.fits.size(), 0);
  const phd::PointFitter pf(in.model, int(beta.size()));
  std::vector<phd::FrameEvidence> evidence(run.fits.size());
  for (size_t i = 0; i < run.fits.size(); ++i) evidence[i] = {in.kps[i].coco, bool(in.track.lost[i]), bool(run.interpolated[i])};
  run.flags = phd::judge_frames(run.fits, evidence, job.K, smpl::body_height(in.model, beta.data(), int(beta.size())));
  const auto finite = [](const std::vector<double>& v) {
    for (double x : v)
      if (!std::isfinite(x)) return false;
    return true;
  };
  run.joints.resize(run.fits.size());
  for (size_t i = 0; i < run.fits.size(); ++i) {
    if (run.fits[i].ok) {
      const std::vector<double> points = pf.points(run.fits[i].pose, run.fits[i].transl, beta);
      if (!finite(points)) run.flags[i] |= phd::kNonFinite;
      run.joints[i].assign(points.begin() + smpl::kSurface * 3, points.end());
    }
    if (run.flags[i] & phd::kNonFinite) run.fits[i].ok = false;  // a non-finite result is a failure, never ok
  }
  return run;
}

// ---- the writers ------------------------------------------------------------------

// Why a frame was not fitted, for results.json and the warnings.
std::string skip_reason(const phd::Keypoints2D& kp, uint32_t flags, bool on_a_line) {
  if (on_a_line && kp.people.empty())
    return "the person's keypoints all lie on one line or at one spot: no body (an exporter that wrote one coordinate for both?)";
  if (flags & phd::kNonFinite) return "the fit is not finite";
  if (flags & phd::kSubjectLost) return "the subject is not among the people detected";
  if (!kp.unreadable.empty()) return "the file could not be read: " + kp.unreadable;
  if (kp.people.empty()) return "no person in the frame";
  return "fewer than 2 keypoints with confidence and finite coordinates";
}

json::Value frame_json(const FitInputs& in, size_t i, const phd::FrameFit& r, uint32_t flags, uint32_t rejected,
                       const std::vector<double>& joints45) {
  const phd::Keypoints2D& kp = in.kps[i];
  const uint32_t swapped = in.swapped[i];
  json::Value f = json::Value::object();
  f.set("file", kp.source);
  f.set("ok", r.ok);
  json::Value fl = json::Value::array();
  for (const std::string& n : phd::flag_names(flags)) fl.push_back(n);
  f.set("flags", fl);
  f.set("people", int(kp.people.size()));
  if (swapped) f.set("left_right_swapped", swapped_parts(swapped));  // the detector's labels, swapped back
  if (!r.ok) {
    f.set("skipped", skip_reason(kp, flags, in.on_a_line[i]));
    return f;
  }
  f.set("phi", numbers(r.pose, 3));
  f.set("theta", numbers(r.pose + 3, 69));
  f.set("pelvis", numbers(r.pelvis, 3));
  f.set("transl", numbers(r.transl, 3));
  f.set("joints24", numbers(joints45.data(), 72));
  f.set("joints45", numbers(joints45.data(), 135));
  if (flags & phd::kInterpolated) {  // no keypoints were fitted: no losses, and why
    std::string why = skip_reason(kp, flags, in.on_a_line[i]);
    if (rejected) {
      why.clear();
      for (const std::string& n : phd::flag_names(rejected)) why += (why.empty() ? "" : ", ") + n;
      why = "its own fit was flagged " + why + ": filled from the neighbouring frames instead";
    }
    f.set("interpolated", why);
    return f;
  }
  json::Value l = json::Value::object();
  l.set("reprojection_px", r.reprojection_px);
  l.set("reprojection_trimmed_px", r.reprojection_trimmed_px);  // without the worst keypoint: what high_reprojection judges
  l.set("data", r.data);
  l.set("point", r.point_loss);
  l.set("angle", r.angle_loss);
  f.set("losses", l);
  return f;
}

// How many frames carry each flag.
std::vector<int> flag_counts(const std::vector<uint32_t>& flags) {
  std::vector<int> n(phd::kFrameFlagCount, 0);
  for (uint32_t f : flags)
    for (int b = 0; b < phd::kFrameFlagCount; ++b) n[size_t(b)] += (f >> b) & 1u;
  return n;
}

// "2 skipped, 1 subject_lost" ("" when no frame is flagged).
std::string flag_summary(const std::vector<uint32_t>& flags) {
  const std::vector<int> n = flag_counts(flags);
  std::string s;
  for (int b = 0; b < phd::kFrameFlagCount; ++b)
    if (n[size_t(b)]) s += (s.empty() ? "" : ", ") + std::to_string(n[size_t(b)]) + " " + phd::flag_name(b);
  return s;
}

json::Value settings_json(const FitJob& job) {
  const phd::FitOptions& fo = job.fit;
  json::Value settings = json::Value::object();
  settings.set("keypoints", job.keypoints);
  settings.set("body_model", job.body_model);
  settings.set("weights", job.weights);
  settings.set("iterations", fo.iterations);
  settings.set("refresh_every", fo.refresh_every);
  settings.set("guidance", fo.guidance);
  settings.set("sampler_steps", fo.sampler_steps);
  settings.set("batch", fo.batch);
  settings.set("prior", fo.prior);
  settings.set("angle_term", fo.angle_term);
  const bool given = fo.init == phd::InitSource::Given, previous = fo.init == phd::InitSource::Previous;
  settings.set("init", given ? "given" : previous ? "previous frame" : "prior sample");
  settings.set("seed", double(fo.seed));
  settings.set("hypotheses", fo.hypotheses);  // without the sequence stage; under it sequence.per_frame_hypotheses
  settings.set("hypothesis_mean", fo.hypothesis_mean);
  json::Value seq = json::Value::object();
  seq.set("on", job.sequence);
  seq.set("smoothing", job.smoothing);
  seq.set("per_frame_hypotheses", job.seq.per_frame_hypotheses);
  seq.set("window", job.seq.window);
  seq.set("overlap", job.seq.overlap);
  seq.set("iterations", job.seq.iterations);
  seq.set("lambda_smooth", job.seq.lambda_smooth);
  seq.set("lambda_smooth_rel", job.seq.lambda_smooth_rel);
  seq.set("still_boost", job.seq.still_boost);
  seq.set("still_speed", job.seq.still_speed);
  seq.set("lambda_depth", job.seq.lambda_depth);
  settings.set("sequence_stage", seq);
  json::Value camera = phd::camera_json(job.K);
  camera.set("focal_assumed", job.focal_assumed);
  if (!job.camera_name.empty()) camera.set("name", job.camera_name);
  settings.set("camera", camera);
  return settings;
}

json::Value timing_json(const phd::FitTiming& timing) {
  json::Value tj = json::Value::object();
  tj.set("seconds", timing.total);
  tj.set("network_seconds", timing.network);
  tj.set("network_calls", timing.network_calls);
  tj.set("network_rows", double(timing.network_rows));
  tj.set("point_fitter_seconds", timing.point_fitter);
  tj.set("body_model_seconds", timing.body_model);
  tj.set("losses_seconds", timing.losses);
  tj.set("backward_seconds", timing.backward);
  tj.set("optimiser_seconds", timing.optimiser);
  tj.set("frames", timing.frames);
  return tj;
}

// results.json without its "frames" (write_results streams them after it).
json::Value results_json(const FitJob& job, const FitInputs& in, const FitShape& shape, const FitRun& run) {
  json::Value results = json::Value::object();
  results.set("settings", settings_json(job));
  json::Value kp = json::Value::object();
  kp.set("layout", in.format_note);
  kp.set("normalised_coordinates", in.normalised);
  kp.set("outside_image", in.image_note);  // "": the confident keypoints lie in the camera's image
  kp.set("subject_chosen_in_frame", in.track.first);
  kp.set("subject_lost_frames", in.track.lost_frames);
  kp.set("left_right_swapped_frames", in.swapped_frames);  // frames whose detector labels were swapped back (phd/data/relabel.h)
  kp.set("frame_number_gaps", run.gaps);                   // frames after missing frame numbers: no smoothing across
  kp.set("quarter_turns", in.upright.turns);               // the video fitted turned by this many quarter turns (phd/data/upright.h)
  results.set("keypoints", kp);
  if (run.sequence_seconds >= 0) results.set("sequence_segments", run.segments);
  json::Value counts = json::Value::object();
  const std::vector<int> n = flag_counts(run.flags);
  for (int b = 0; b < phd::kFrameFlagCount; ++b) counts.set(phd::flag_name(b), n[size_t(b)]);
  results.set("flag_counts", counts);
  results.set("subject", shape.subject);
  results.set("timing", timing_json(run.timing));
  return results;
}

// text with every line but the first indented by n more spaces.
std::string indented(const std::string& text, int n) {
  std::string out;
  out.reserve(text.size() + text.size() / 8);
  for (char c : text) {
    out += c;
    if (c == '\n') out.append(size_t(n), ' ');
  }
  return out;
}

// results.json: head's members, then "frames", one frame's JSON made, checked and written at
// a time (a DOM of every frame would cost about 90 KB of memory per frame). path lies in the
// staged output folder, so a failure part way leaves nothing that looks complete.
void write_results(const std::string& path, const std::string& shown, const json::Value& head, const FitInputs& in, const FitRun& run) {
  std::string where;
  if (json::find_nonfinite(head, &where)) throw nn::IoError(shown + ": not written: " + where + " is not finite");
  std::string text = head.dump(1);
  text.erase(text.find_last_of('}'));  // "{ ... members\n" open for one more
  while (!text.empty() && (text.back() == '\n' || text.back() == ' ')) text.pop_back();
  text += ",\n \"frames\": [";
  FILE* f = std::fopen(path.c_str(), "wb");
  if (!f) throw nn::IoError(path + ": cannot open for writing");
  bool ok = std::fwrite(text.data(), 1, text.size(), f) == text.size();
  for (size_t i = 0; i < run.fits.size() && ok; ++i) {
    const json::Value fr = frame_json(in, i, run.fits[i], run.flags[i], run.rejected[i], run.joints[i]);
    if (json::find_nonfinite(fr, &where)) {
      std::fclose(f);
      throw nn::IoError(shown + ": not written: .frames[" + std::to_string(i) + "]" + where + " is not finite");
    }
    text = (i ? ",\n  " : "\n  ") + indented(fr.dump(1), 2);
    ok = std::fwrite(text.data(), 1, text.size(), f) == text.size();
  }
  ok = ok && std::fputs("\n ]\n}\n", f) >= 0;
  ok = std::fclose(f) == 0 && ok;
  if (!ok) throw nn::IoError(path + ": cannot write (disk full?)");
}

// MPJPE, PA-MPJPE, C-MPJPE and the pelvis error of the fitted frames against a benchmark
// truth.json: the line phd_fit prints; the figures go to results["metrics"].
std::string score_against_truth(const std::string& path, const eval::SubjectTruth& truth, const FitRun& run, json::Value& results) {
  double mp = 0, pa = 0, cm = 0, pel = 0;
  int n = 0;
  for (size_t i = 0; i < run.fits.size(); ++i) {
    if (!run.fits[i].ok) continue;
    float a[72];
    const float* b = truth.frames[i].joints24;
    for (int k = 0; k < 72; ++k) a[k] = float(run.joints[i][size_t(k)]);
    mp += eval::mpjpe(a, b, 24);
    pa += eval::pa_mpjpe(a, b, 24);
    cm += eval::c_mpjpe(a, b, 24);
    pel += eval::point_error(a, b);
    ++n;
  }
  char line[256];
  std::snprintf(line, sizeof line, "against %s (%d frames): MPJPE %.1f mm, PA-MPJPE %.1f mm, C-MPJPE %.1f mm, pelvis %.1f mm", path.c_str(),
                n, 1e3 * mp / std::max(n, 1), 1e3 * pa / std::max(n, 1), 1e3 * cm / std::max(n, 1), 1e3 * pel / std::max(n, 1));
  json::Value m = json::Value::object();
  m.set("mpjpe_mm", 1e3 * mp / std::max(n, 1));
  m.set("pa_mpjpe_mm", 1e3 * pa / std::max(n, 1));
  m.set("c_mpjpe_mm", 1e3 * cm / std::max(n, 1));
  m.set("pelvis_mm", 1e3 * pel / std::max(n, 1));
  results.set("metrics", m);
  return line;
}

// meshes/NNNNNN.obj of every fitted frame (in double precision).
void write_meshes(const std::string& dir, const FitInputs& in, const std::vector<double>& beta, const FitRun& run) {
  nn::make_dirs(dir + "/meshes");
  const smpl::BodyLayer<double> dl(in.model);
  for (size_t i = 0; i < run.fits.size(); ++i) {
    if (!run.fits[i].ok) continue;
    nn::Tape<double> tp;
    nn::NoGrad<double> ng(tp);
    const nn::Tensor<double> tt = tp.constant(nn::Shape{1, 3}, run.fits[i].transl);
    const nn::Tensor<double> V =
        dl.vertices(tp, tp.constant(nn::Shape{1, int(beta.size())}, beta.data()), tp.constant(nn::Shape{1, 24, 3}, run.fits[i].pose), &tt);
    const std::vector<double> v(V.data, V.data + V.numel());
    for (double x : v)
      if (!std::isfinite(x)) throw nn::IoError(in.kps[i].source + ": the fitted mesh is not finite (nothing written)");
    smpl::write_obj(dir + "/meshes/" + in.kps[i].image + ".obj", v, in.model.faces);
  }
}

// overlays/NNNNNN.png of every frame and a contact sheet of up to 12 of them. A video frame
// that does not decode (a JPEG cut short: its header, checked before the fit, is whole) gets
// its overlay on grey and a line in warnings (the first 5, then a count), not the loss of the fit.
void write_overlays(const FitJob& job, const std::string& dir, const FitInputs& in, const std::vector<double>& beta, const FitRun& run,
                    std::vector<std::string>& warnings) {
  nn::make_dirs(dir + "/overlays");
  const smpl::BodyLayer<float> layer(in.model);
  std::vector<render::Image> tiles;
  const size_t step = std::max<size_t>(1, run.fits.size() / 12);
  int undecoded = 0;
  for (size_t i = 0; i < run.fits.size(); ++i) {
    // One video frame decoded at a time: memory stays flat in the video's length.
    render::Image frame;
    try {
      if (!in.images[i].empty()) frame = render::Image::load(in.images[i]);
    } catch (const nn::IoError& e) {
      if (undecoded++ < 5) warnings.push_back(std::string(e.what()) + ": its overlay drawn on grey");
    }
    std::string note = run.fits[i].ok ? "" : "skipped: " + skip_reason(in.kps[i], run.flags[i], in.on_a_line[i]);
    if (run.fits[i].ok && run.flags[i])
      for (const std::string& n : phd::flag_names(run.flags[i])) note += (note.empty() ? "" : ", ") + n;
    const render::Image im = overlay(layer, beta, run.fits[i], job.K, in.kps[i].coco, frame.empty() ? nullptr : &frame, note);
    im.save_png(dir + "/overlays/" + in.kps[i].image + ".png");
    if (i % step == 0 && tiles.size() < 12) {
      render::Image t = im.resized(std::min(480, im.width));
      render::draw_text(t, 4, 4, in.kps[i].image, render::Color{20, 20, 20}, 1);
      tiles.push_back(t);
    }
  }
  render::contact_sheet(tiles, 4, render::Color{255, 255, 255}, 4).save_png(dir + "/contact_sheet.png");
  if (undecoded > 5)
    warnings.push_back("... and " + std::to_string(undecoded - 5) + " more video frames that do not decode (drawn on grey)");
}

// The frames that need the user's attention, one line each (the first 5, then a count).
void collect_warnings(const FitInputs& in, const FitRun& run, std::vector<std::string>& out) {
  int listed = 0, more = 0;
  for (size_t i = 0; i < run.fits.size(); ++i) {
    if (!run.flags[i]) continue;
    if (listed == 5) {
      ++more;
      continue;
    }
    std::string names;
    for (const std::string& n : phd::flag_names(run.flags[i])) names += (names.empty() ? "" : ", ") + n;
    out.push_back(in.kps[i].source + ": " + names +
                  (run.fits[i].ok ? "" : " (" + skip_reason(in.kps[i], run.flags[i], in.on_a_line[i]) + ")"));
    ++listed;
  }
  if (more) out.push_back("... and " + std::to_string(more) + " more flagged frames (results.json lists every frame's flags)");
  if (!in.image_note.empty()) out.push_back(in.image_note);
  if (in.missing_images)
    out.push_back(std::to_string(in.missing_images) + " frames have no image in the --frames folder that reads (drawn on grey)");
}

// The run fails when no frame could be fitted, or with --strict when any frame is flagged.
void check_run(const FitJob& job, const FitInputs& in, const FitRun& run) {
  int ok = 0;
  for (const phd::FrameFit& f : run.fits) ok += f.ok;
  if (ok == 0) throw nn::IoError(job.keypoints + ": no frame could be fitted (" + flag_summary(run.flags) + ")");
  const std::string flagged = flag_summary(run.flags);
  if (job.strict && !flagged.empty())
    throw nn::IoError(job.keypoints + ": --strict: frames flagged: " + flagged + " (first: " + [&] {
      for (size_t i = 0; i < run.flags.size(); ++i)
        if (run.flags[i]) return in.kps[i].source;
      return std::string();
    }() + ")");
}

// --bvh, --gltf and --npz: the fitted frames as an animation (skipped frames hold the last pose).
// path, or where it is until commit() when it lies inside the output folder.
// Compared normalised: "./OUT/motion.bvh" lies in OUT as much as "OUT/motion.bvh" (written
// beside the staged folder, it went with the old OUT at commit()).
std::string staged_file(const nn::StagedFolder& staged, const std::string& path) {
  const std::string out = normal_path(staged.target()), p = normal_path(path);
  return path_within(p, out) && p != out ? staged.path() + p.substr(out.size()) : path;
}

void write_animation(const FitJob& job, const nn::StagedFolder& staged, const FitInputs& in, const std::vector<double>& beta,
                     const FitRun& run) {
  if (job.bvh.empty() && job.gltf.empty() && job.npz.empty()) return;
  anim::Motion m;
  m.beta = beta;
  m.fps = job.fps;
  for (const phd::FrameFit& f : run.fits) {
    std::array<double, 72> pose{};
    std::array<double, 3> pelvis{};
    if (f.ok) std::copy(f.pose, f.pose + 72, pose.begin()), std::copy(f.pelvis, f.pelvis + 3, pelvis.begin());
    m.pose.push_back(pose);
    m.pelvis.push_back(pelvis);
    m.valid.push_back(f.ok);
  }
  // All made (and checked) before any is written. Their folders are made, as the --out folder is.
  for (const auto& [path, bytes] : animation_files(in.model, m, {}, &job.K, {job.bvh, job.gltf, job.npz})) {
    const std::string to = staged_file(staged, path);
    nn::make_parent_dirs(to);
    nn::write_file_atomic(to, bytes);
  }
}

void print_summary(const FitJob& job, const FitResult& res, const FitRun& run, const std::string& metrics) {
  for (const std::string& w : res.warnings) std::fprintf(stderr, "phd_fit: warning: %s\n", w.c_str());
  const phd::FitTiming& timing = run.timing;
  const int ok = timing.frames;
  const std::string& out = job.out;
  std::printf("phd_fit: %d of %zu frames fitted in %.2f s (%.0f ms per frame, PointDiT %.0f %%); results in %s/results.json%s\n", ok,
              run.fits.size(), timing.total, ok ? 1e3 * timing.total / ok : 0.0,
              timing.total > 0 ? 100 * timing.network / timing.total : 0.0, out.c_str(),
              job.overlays ? (", pictures in " + out + "/overlays and " + out + "/contact_sheet.png").c_str() : "");
  if (run.sequence_seconds >= 0) {
    int filled = 0, rejected = 0;
    for (uint8_t x : run.interpolated) filled += x;
    for (uint32_t x : run.rejected) rejected += x != 0;
    std::printf("phd_fit: sequence stage %.1f s (smoothed over time; %d frames interpolated%s; --per-frame to fit each frame alone)\n",
                run.sequence_seconds, filled,
                rejected ? (", " + std::to_string(rejected) + " of them for a per-frame fit the judge rejected").c_str() : "");
    if (run.segments > 1 || run.gaps > 0)
      std::printf(
          "phd_fit: sequence stage in %d segment%s, none smoothed across another (gaps in the frame numbers: %d; a cut "
          "also starts one)\n",
          run.segments, run.segments == 1 ? "" : "s", run.gaps);
  }
  const std::string flagged = flag_summary(run.flags);
  std::printf("phd_fit: frames flagged: %s\n", flagged.empty() ? "none" : flagged.c_str());
  if (!job.bvh.empty()) std::printf("phd_fit: motion as BVH in %s\n", job.bvh.c_str());
  if (!job.gltf.empty()) std::printf("phd_fit: mesh, skin and motion as glTF in %s\n", job.gltf.c_str());
  if (!job.npz.empty()) std::printf("phd_fit: SMPL parameters of the motion in %s\n", job.npz.c_str());
  if (!metrics.empty()) std::printf("phd_fit: %s\n", metrics.c_str());
}

// "x0,y0,x1,y1" in pixels, x1 > x0 and y1 > y0.
bool parse_box(const std::string& text, float box[4]) {
  size_t at = 0;
  for (int i = 0; i < 4; ++i) {
    const size_t comma = i < 3 ? text.find(',', at) : text.size();
    if (comma == std::string::npos) throw UsageError("--person-box needs four numbers x0,y0,x1,y1, got \"" + text + "\"");
    try {
      box[i] = float(nn::parse_number(text.substr(at, comma - at), -1e6, 1e6, "--person-box"));
    } catch (const std::invalid_argument& e) {
      throw UsageError(e.what());
    }
    at = comma + 1;
  }
  if (!(box[2] > box[0] && box[3] > box[1])) throw UsageError("--person-box: x1 must exceed x0 and y1 exceed y0");
  return true;
}

// What phd_fit writes in its --out folder (write_results, write_meshes, write_overlays,
// nn::StagedFolder's marker); the folders with everything in them.
const char* const kOutFiles[] = {"results.json", "subject.obj", "subject.json", "contact_sheet.png", nn::StagedFolder::kMarker};
const char* const kOutFolders[] = {"overlays", "meshes"};

// --bvh, --gltf and --npz must not overwrite each other, another output or an input, nor
// name what is no file to write: refused before any work (--bvh OUT/results.json wrote BVH
// text over the results, exit 0).
void refuse_overwrites(const FitJob& job) {
  const std::string out = normal_path(job.out);
  const std::pair<std::string, std::string> inputs[] = {
      {"--keypoints", job.keypoints}, {"--camera", job.camera_file},    {"--calibration", job.calibration},
      {"--shape", job.shape},         {"--frames", job.images},         {"--init", job.init},
      {"--truth", job.truth},         {"--body-model", job.body_model}, {"--weights", job.weights}};
  const AnimationPaths paths{job.bvh, job.gltf, job.npz};
  for (const auto& [option, path] : paths.options()) {
    if (path.empty()) continue;
    const std::string p = normal_path(path), what = option + " " + path + ": ";
    if (p == out) throw UsageError(what + "that is the --out folder (give the animation a file name)");
    for (const char* f : kOutFiles)
      if (p == out + "/" + f) throw UsageError(what + "phd_fit writes its " + f + " there (give the animation another name)");
    for (const char* f : kOutFolders)
      if (path_within(p, out + "/" + f)) throw UsageError(what + "phd_fit writes the " + f + " folder there (give another path)");
    for (const auto& [input, file] : inputs)
      if (!file.empty() && file != "auto" && p == normal_path(file)) throw UsageError(what + "that is the " + input + " input");
  }
  refuse_one_file(paths);
  // A target the write would refuse (a folder, a device, a pipe) is refused now, not after
  // the fit (--bvh to a pipe failed only then). One inside --out is written to the staged
  // folder, which replaces the old one whole.
  for (const auto& [option, path] : paths.options())
    if (!path.empty() && !path_within(normal_path(path), out)) nn::check_write_target(path);
}

// Options of which one would silently override or void the other are refused together (the
// --height / --weight over --subject override is meant: read_job_measurements).
void refuse_conflicts(const Cli& cli) {
  const std::pair<const char*, const char*> either[] = {
      {"shape", "calibration"}, {"camera", "focal"}, {"init", "previous-init"}, {"person-index", "person-box"}};
  for (const auto& [a, b] : either)
    if (cli.has(a) && cli.has(b)) throw UsageError(std::string("give --") + a + " or --" + b + ", not both");
  if (cli.has("shape"))
    for (const char* o : {"rest", "shape-dims"})
      if (cli.has(o)) throw UsageError(std::string("--") + o + " is for SHAPify of a calibration frame, which --shape replaces: give one");
  if (cli.has("camera"))
    for (const char* o : {"width", "height-px"})
      if (cli.has(o)) throw UsageError(std::string("--") + o + " with --camera: the camera file gives the image size");
}

}  // namespace

bool parse_fit_job(const std::vector<std::string>& args, FitJob& job) {
  Cli cli = fit_cli();
  parse(cli, args);
  if (cli.help_requested()) {
    std::fputs(cli.help().c_str(), stdout);
    return false;
  }
  bool demo = true;
  for (const char* name : kInputOptions) demo = demo && !cli.has(name);
  if (demo) {  // the demo's inputs, then the options as given
    const std::string d = nn::resource_path(kDemo);
    std::vector<std::string> with = {
        "--keypoints", d + "/frames",       "--camera", d + "/camera.json", "--calibration", d + "/calibration.json",
        "--subject",   d + "/subject.json", "--frames", d + "/images",      "--truth",       d + "/truth.json",
        "--out",       "out/demo"};
    with.insert(with.end(), args.begin(), args.end());
    cli = fit_cli();
    parse(cli, with);
    if (!nn::file_exists(d))
      throw nn::IoError(std::string(kDemo) + ": the demo is missing (run from the repository root, or give --keypoints)");
  }
  refuse_conflicts(cli);
  job.keypoints = cli.str("keypoints");
  if (job.keypoints.empty()) throw UsageError("--keypoints is required");
  job.threads = int(cli.integer("threads", 0, 1024));
  phd::FitOptions& fo = job.fit;
  fo.iterations = int(cli.integer("iterations", 0, 1000000));
  fo.refresh_every = int(cli.integer("refresh-every", 1, 1000000));
  fo.batch = int(cli.integer("batch", 1, 4096));
  fo.guidance = cli.num("guidance", 0, 20);
  fo.sampler_steps = int(cli.integer("sampler-steps", 1, 1000));
  if (!cli.str("camera-name").empty() && cli.str("camera").empty()) throw UsageError("--camera-name needs --camera");
  job.camera_file = cli.str("camera");
  job.K = read_job_camera(cli, &job.focal_assumed, &job.camera_name, &job.camera_notes);
  // A calibration's image size may carry a codec's padding to a multiple of 16 (1088 rows
  // for a 1080-pixel video): within 16 pixels, the video frames' own size is the image's.
  int fw = 0, fh = 0;
  if (!cli.str("frames").empty() && !job.focal_assumed && first_image_size(cli.str("frames"), &fw, &fh) &&
      (fw != job.K.width || fh != job.K.height) && std::abs(fw - job.K.width) < 16 && std::abs(fh - job.K.height) < 16) {
    job.size_note = "the frames are " + std::to_string(fw) + "x" + std::to_string(fh) + ", the camera says " + std::to_string(job.K.width) +
                    "x" + std::to_string(job.K.height) + " (padding): the frames' size taken";
    job.K.width = fw;
    job.K.height = fh;
  }
  read_job_measurements(cli, job);
  const std::string rest = cli.str("rest");
  if (rest != "T" && rest != "I" && rest != "auto") throw UsageError("--rest must be T, I or auto");
  job.rest = rest == "I" ? phd::RestPose::IPose : rest == "T" ? phd::RestPose::TPose : phd::RestPose::Auto;
  job.shape = cli.str("shape");
  job.calibration = cli.str("calibration");
  if (job.shape.empty()) {
    if (job.calibration.empty()) throw UsageError("give --calibration FILE (a rest-pose frame), --calibration auto or --shape FILE");
    job.shape_dims = int(cli.integer("shape-dims", 1, 300));  // and at most the body model's B (checked once it is read)
  }
  fo.prior = !cli.on("no-prior");
  fo.angle_term = !cli.on("no-angle");
  fo.seed = uint64_t(cli.integer("seed", 0, std::numeric_limits<long>::max()));
  fo.hypotheses = int(cli.integer("hypotheses", 1, 64));
  if (cli.has("hypotheses")) job.seq.per_frame_hypotheses = fo.hypotheses;  // else one under the sequence stage
  job.previous_init = cli.on("previous-init");
  job.sequence = !cli.on("per-frame");
  job.smoothing = cli.num("smoothing", 0.1, 100);
  job.seq.lambda_smooth *= job.smoothing;
  job.seq.lambda_smooth_rel *= job.smoothing;
  job.seq.lambda_depth *= job.smoothing;
  job.images = cli.str("frames");
  job.init = cli.str("init");
  job.truth = cli.str("truth");
  job.body_model = cli.input_path("body-model");
  job.weights = cli.input_path("weights");
  job.out = cli.output_path("out");
  try {
    job.format = phd::parse_format(cli.str("keypoint-format"));
  } catch (const std::invalid_argument& e) {
    throw UsageError(std::string("--keypoint-format: ") + e.what());
  }
  if (cli.has("person-index")) job.track.person_index = int(cli.integer("person-index", 0, 100000));
  if (cli.has("person-box")) job.track.has_box = parse_box(cli.str("person-box"), job.track.box);
  job.bvh = cli.str("bvh");
  job.gltf = cli.str("gltf");
  job.npz = cli.str("npz");
  refuse_overwrites(job);
  job.fps = cli.num("fps", 1e-3, 1000);
  job.strict = cli.on("strict");
  job.obj = cli.on("obj");
  job.overlays = !cli.on("no-images");
  job.relabel = !cli.on("keep-labels");
  return true;
}

FitResult fit_app(const std::vector<std::string>& args, bool quiet) {
  FitResult res;
  try {
    FitJob job;
    if (!parse_fit_job(args, job)) return res;
    if (job.threads > 0) nn::set_threads(job.threads);
    const FitInputs in = load_inputs(job, quiet);
    nn::StagedFolder staged(job.out);  // writable before any work; the outputs appear together at commit(), or the old ones stay
    const std::string& dir = staged.path();
    job.fit.init = !in.init.empty() ? phd::InitSource::Given : job.previous_init ? phd::InitSource::Previous : phd::InitSource::PriorSample;
    const FitShape shape = make_shape(job, in, quiet);
    res.warnings.insert(res.warnings.end(), job.camera_notes.begin(), job.camera_notes.end());
    res.warnings.insert(res.warnings.end(), shape.warnings.begin(), shape.warnings.end());
    FitRun run = fit_frames(job, in, shape.beta, quiet);
    collect_warnings(in, run, res.warnings);
    check_run(job, in, run);
    json::Value results = results_json(job, in, shape, run);
    const std::string metrics = job.truth.empty() ? "" : score_against_truth(job.truth, in.truth, run, results);
    write_results(dir + "/results.json", job.out + "/results.json", results, in, run);  // every number checked finite
    smpl::write_obj(dir + "/subject.obj", in.model.shaped_vertices(shape.beta.data(), int(shape.beta.size())), in.model.faces);
    nn::write_file_atomic(dir + "/subject.json", shape.subject.dump(1) + "\n");  // --shape reads it back
    if (job.obj) write_meshes(dir, in, shape.beta, run);
    if (job.overlays) write_overlays(job, dir, in, shape.beta, run, res.warnings);
    write_animation(job, staged, in, shape.beta, run);
    staged.commit();
    res.out_dir = job.out;
    if (!quiet) print_summary(job, res, run, metrics);
  } catch (const std::exception&) {
    const Failure f = current_failure(" (see phd_fit --help)");
    res.code = f.code;
    res.message = f.message;
  }
  return res;
}

int fit_main(int argc, char** argv) {
  if (is_jobs_run(std::vector<std::string>(argv + 1, argv + argc))) return jobs_main(std::vector<std::string>(argv + 1, argv + argc));
  const FitResult r = fit_app(std::vector<std::string>(argv + 1, argv + argc));
  return r.code == 0 ? 0 : report("phd_fit", {r.code, r.message});
}

}  // namespace app
