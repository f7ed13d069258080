// tools/app/fit_app.cpp — phd_fit: the options into a FitJob, the run (inputs, shape, fit) and
// the writers (results.json, subject.obj, per-frame meshes, overlays, contact sheet).
#include "tools/app/fit_app.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <memory>

#include "eval/benchmark.h"
#include "eval/metrics.h"
#include "nn/io/io.h"
#include "nn/io/json.h"
#include "nn/parallel.h"
#include "nn/progress.h"
#include "phd/data/keypoints_io.h"
#include "smpl/body_layer.h"
#include "smpl/render/render.h"
#include "tools/app/cli.h"

namespace app {

namespace {

const char* const kDemo = "examples/demo/subject_00";

// The options that name or describe an input: given none of them, phd_fit fits the demo.
const char* const kInputOptions[] = {"keypoints", "camera",  "focal",  "width",  "height-px", "calibration", "rest",
                                     "shape",     "subject", "height", "weight", "frames",    "init",        "truth"};

std::string stem(const std::string& path) {
  const size_t slash = path.find_last_of('/');
  std::string name = slash == std::string::npos ? path : path.substr(slash + 1);
  const size_t dot = name.rfind('.');
  return dot == std::string::npos ? name : name.substr(0, dot);
}

json::Value numbers(const double* x, int n) {
  json::Value a = json::Value::array();
  for (int i = 0; i < n; ++i) a.push_back(x[i]);
  return a;
}

std::vector<double> read_shape_file(const std::string& path) {
  const json::Value v = json::Value::parse(nn::read_file(path), path);
  const json::Value& b = v.is_array() ? v : v.at("beta");
  std::vector<double> beta;
  for (const json::Value& x : b.elements()) {
    if (!std::isfinite(x.as_number())) throw nn::IoError(path + ": beta has a non-finite value");
    beta.push_back(x.as_number());
  }
  if (beta.empty()) throw nn::IoError(path + ": beta is empty");
  return beta;
}

// The external initialisation: a JSON list (one per frame) or {"frames": [...]}, each
// {"theta": [69], "phi": [3]} or {"pose": [72]}.
std::vector<std::vector<double>> read_init_file(const std::string& path, size_t frames) {
  const json::Value v = json::Value::parse(nn::read_file(path), path);
  const json::Value& list = v.is_array() ? v : v.at("frames");
  if (list.size() != frames)
    throw nn::IoError(path + ": " + std::to_string(list.size()) + " initial poses for " + std::to_string(frames) + " frames");
  std::vector<std::vector<double>> out;
  for (size_t i = 0; i < list.size(); ++i) {
    const json::Value& f = list[i];
    std::vector<double> pose;
    auto append = [&](const json::Value& a, size_t n, const char* what) {
      if (!a.is_array() || a.size() != n)
        throw nn::IoError(path + ": frame " + std::to_string(i) + ": " + what + " must have " + std::to_string(n) + " numbers");
      for (const json::Value& x : a.elements()) {
        if (!std::isfinite(x.as_number())) throw nn::IoError(path + ": frame " + std::to_string(i) + ": non-finite " + what);
        pose.push_back(x.as_number());
      }
    };
    if (const json::Value* p = f.find("pose")) {
      append(*p, 72, "pose");
    } else {
      append(f.at("phi"), 3, "phi");
      append(f.at("theta"), 69, "theta");
    }
    out.push_back(pose);
  }
  return out;
}

render::Image overlay(const smpl::BodyLayer<float>& layer, const std::vector<double>& beta, const phd::FrameFit& fit, const smpl::Camera& K,
                      const float* coco, const render::Image* frame) {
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
  if (!fit.ok) render::draw_text(canvas.image(), 8, 8, "skipped: no usable keypoints", render::Color{200, 30, 30}, 2);
  return canvas.image();
}

// ---- the options ------------------------------------------------------------------

Cli fit_cli() {
  Cli cli("phd_fit",
          "Fit a personalised 3D body to every frame of a video's 2D keypoints: the shape once from a rest-pose frame "
          "(SHAPify, with the person's height and weight if known), then each frame's pose and position in camera "
          "space guided by the PointDiT point prior. Without arguments: the shipped demo (examples/demo).");
  cli.option("keypoints", "", "a folder of per-frame keypoint JSON files (COCO-17 or OpenPose BODY_25, told apart by content), or one file")
      .option("camera", "", "camera JSON: width, height, fx, fy, cx, cy (pixels)")
      .option("focal", "", "instead of --camera: the focal length in pixels (needs --width and --height; the centre is the image centre)")
      .option("width", "", "image width in pixels (with --focal)")
      .option("height-px", "", "image height in pixels (with --focal)")
      .option("calibration", "", "the rest-pose frame's keypoint file for SHAPify")
      .option("rest", "T", "the calibration frame's pose: T (T-pose) or I (arms down)")
      .option("shape", "", "instead of --calibration: a known shape, JSON [beta...] or {\"beta\": [...]}")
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
      .option("batch", std::to_string(phd::FitOptions{}.batch), "frames fitted together (one network call per sampler step)")
      .option("shape-dims", "10", "shape components fitted by SHAPify")
      .option("seed", "1", "random seed (prior samples and re-noising)");
  cli.flag("no-prior", "fit the 2D keypoints only (no point distillation)")
      .flag("no-angle", "point distillation with the point term only (no angle term)")
      .flag("previous-init", "start each frame from the previous frame's result")
      .flag("obj", "also write meshes/NNNNNN.obj per frame")
      .flag("no-images", "skip the overlay pictures and the contact sheet");
  return cli;
}

void parse(Cli& cli, std::vector<std::string> args) {
  std::vector<char*> argv{const_cast<char*>("phd_fit")};
  for (std::string& a : args) argv.push_back(&a[0]);
  cli.parse(int(argv.size()), argv.data());
}

smpl::Camera read_job_camera(const Cli& cli) {
  smpl::Camera K;
  if (!cli.str("camera").empty()) {
    K = phd::read_camera(cli.str("camera"));
  } else if (!cli.str("focal").empty()) {
    if (cli.str("width").empty() || cli.str("height-px").empty()) throw UsageError("--focal needs --width and --height-px");
    K.fx = K.fy = cli.num("focal");
    K.width = int(cli.integer("width"));
    K.height = int(cli.integer("height-px"));
    K.cx = 0.5 * (K.width - 1);
    K.cy = 0.5 * (K.height - 1);
  } else {
    throw UsageError("give --camera FILE or --focal F --width W --height-px H");
  }
  if (!(K.fx > 0) || !(K.fy > 0) || !std::isfinite(K.fx) || !std::isfinite(K.fy))
    throw nn::IoError((cli.str("camera").empty() ? std::string("--focal") : cli.str("camera")) + ": the focal length must be positive");
  if (K.width <= 0 || K.height <= 0)
    throw nn::IoError((cli.str("camera").empty() ? std::string("--width/--height-px") : cli.str("camera")) +
                      ": the image size must be positive");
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
    if (!(height > 0) || !(weight > 0)) throw nn::IoError(cli.str("subject") + ": height and weight must be positive");
  }
  if (!cli.str("height").empty()) height = cli.num("height");
  if (!cli.str("weight").empty()) weight = cli.num("weight");
  if (!(height >= 0) || !std::isfinite(height) || (cli.has("height") && height <= 0))
    throw UsageError("--height must be a positive number of metres");
  if (!(weight >= 0) || !std::isfinite(weight) || (cli.has("weight") && weight <= 0))
    throw UsageError("--weight must be a positive number of kg");
  if (height > 3) throw UsageError("--height is in metres (got " + cli.str("height") + ")");
  if ((height > 0) != (weight > 0)) throw UsageError("give both --height and --weight, or neither");
}

// ---- the run ------------------------------------------------------------------------

// Everything read and checked before the work starts.
struct FitInputs {
  std::vector<phd::Keypoints2D> kps;
  smpl::BodyModel model;
  std::unique_ptr<phd::PointPrior> prior;
  std::vector<std::vector<double>> init;  // empty: none given
  phd::Keypoints2D cal;                   // the calibration frame (without --shape)
  std::vector<render::Image> images;      // per frame; empty where there is none
};

// The video frame named like each keypoint file, when a frames folder is given.
std::vector<render::Image> read_images(const FitJob& job, const std::vector<phd::Keypoints2D>& kps) {
  std::vector<render::Image> images(kps.size());
  if (job.images.empty() || !job.overlays) return images;
  const std::string& dir = job.images;
  if (!nn::file_exists(dir)) throw nn::IoError(dir + ": no such folder");
  for (size_t i = 0; i < kps.size(); ++i)
    for (const char* ext : {".png", ".jpg", ".jpeg"}) {
      const std::string p = dir + "/" + stem(kps[i].source) + ext;
      if (nn::file_exists(p)) {
        images[i] = render::Image::load(p);
        if (images[i].width != job.K.width || images[i].height != job.K.height)
          throw nn::IoError(p + ": the image is " + std::to_string(images[i].width) + "x" + std::to_string(images[i].height) +
                            ", the camera says " + std::to_string(job.K.width) + "x" + std::to_string(job.K.height));
        break;
      }
    }
  return images;
}

FitInputs load_inputs(const FitJob& job) {
  FitInputs in;
  in.kps = phd::read_keypoints(job.keypoints);
  in.model = smpl::BodyModel::load(job.body_model);
  const bool prior_needed = job.fit.prior || (job.init.empty() && !job.previous_init);
  if (prior_needed) in.prior.reset(new phd::PointPrior(phd::PointPrior::load(job.weights)));
  if (!job.init.empty()) in.init = read_init_file(job.init, in.kps.size());
  if (job.shape.empty()) in.cal = phd::read_keypoints_file(job.calibration);
  in.images = read_images(job, in.kps);
  // The output folder must be writable before any work is done.
  nn::make_dirs(job.out);
  nn::write_file_atomic(job.out + "/.phd_fit_probe", "");
  std::remove((job.out + "/.phd_fit_probe").c_str());
  return in;
}

struct FitShape {
  std::vector<double> beta;
  json::Value subject = json::Value::object();  // results.json's "subject"
};

// The shape from --shape, else SHAPify of the calibration frame.
FitShape make_shape(const FitJob& job, const FitInputs& in, bool quiet) {
  FitShape s;
  const smpl::BodyModel& model = in.model;
  if (!job.shape.empty()) {
    s.beta = read_shape_file(job.shape);
    if (int(s.beta.size()) > model.B) s.beta.resize(size_t(model.B));
    s.subject.set("source", job.shape);
  } else {
    const phd::Keypoints2D& cal = in.cal;
    if (phd::all_zero_confidence(cal)) throw nn::IoError(cal.source + ": the calibration frame has no keypoint with confidence");
    phd::ShapifyOptions so;
    so.shape_dims = job.shape_dims;
    phd::ShapifyInput si;
    std::copy(cal.coco, cal.coco + 51, si.coco);
    si.K = job.K;
    si.rest = job.rest;
    si.height = job.height;
    si.weight = job.weight;
    phd::ShapifyResult sr;
    try {
      sr = phd::Shapifier(model, so).run(si);
    } catch (const std::invalid_argument& e) {
      throw nn::IoError(cal.source + ": " + std::string(e.what()).substr(std::string("shapify: ").size()));
    }
    s.beta = sr.beta;
    s.subject.set("source", "SHAPify of " + cal.source + (job.height > 0 ? " with height and weight" : " without measurements"));
    json::Value c = json::Value::object();
    c.set("reprojection_px", sr.loss_rep);
    c.set("beta_term", sr.loss_beta);
    c.set("height_term", sr.loss_height);
    c.set("weight_term", sr.loss_weight);
    c.set("seconds", sr.seconds);
    s.subject.set("calibration", c);
    if (!quiet)
      std::fprintf(stderr, "phd_fit: SHAPify %.2f s: height %.3f m, weight %.1f kg, keypoint error %.1f px\n", sr.seconds, sr.height,
                   sr.weight, sr.loss_rep);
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
  phd::FitTiming timing;
  std::vector<std::vector<double>> points;  // per fitted frame: the prior's points (surface, then the 45 joints)
};

FitRun fit_frames(const FitJob& job, const FitInputs& in, const std::vector<double>& beta, bool quiet) {
  std::vector<phd::FrameInput> frames(in.kps.size());
  for (size_t i = 0; i < in.kps.size(); ++i) {
    std::copy(in.kps[i].coco, in.kps[i].coco + 51, frames[i].coco);
    frames[i].K = job.K;
    if (!in.init.empty()) {
      frames[i].has_init = true;
      std::copy(in.init[i].begin(), in.init[i].end(), frames[i].init_pose);
    }
  }
  const phd::Fitter fitter(in.model, in.prior.get(), beta, job.fit);
  FitRun run;
  std::unique_ptr<nn::ProgressBar> bar;
  if (!quiet) bar.reset(new nn::ProgressBar("fitting", long(frames.size()), "frames"));
  run.fits = fitter.fit(frames, &run.timing, [&](int done, int) {
    if (bar) bar->update(done);
  });
  if (bar) bar->finish();
  const phd::PointFitter pf(in.model, int(beta.size()));
  run.points.resize(run.fits.size());
  for (size_t i = 0; i < run.fits.size(); ++i)
    if (run.fits[i].ok) run.points[i] = pf.points(run.fits[i].pose, run.fits[i].transl, beta);
  return run;
}

// ---- the writers ------------------------------------------------------------------

json::Value frame_json(const phd::Keypoints2D& kp, const phd::FrameFit& r, const std::vector<double>& points) {
  json::Value f = json::Value::object();
  f.set("file", kp.source);
  f.set("ok", r.ok);
  if (!r.ok) {
    f.set("skipped", "fewer than 2 keypoints with confidence and finite coordinates");
    return f;
  }
  f.set("phi", numbers(r.pose, 3));
  f.set("theta", numbers(r.pose + 3, 69));
  f.set("pelvis", numbers(r.pelvis, 3));
  f.set("transl", numbers(r.transl, 3));
  f.set("joints24", numbers(&points[size_t(smpl::kSurface) * 3], 72));
  f.set("joints45", numbers(&points[size_t(smpl::kSurface) * 3], 135));
  json::Value l = json::Value::object();
  l.set("reprojection_px", r.reprojection_px);
  l.set("data", r.data);
  l.set("point", r.point_loss);
  l.set("angle", r.angle_loss);
  f.set("losses", l);
  return f;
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
  settings.set("batch", fo.batch);
  settings.set("prior", fo.prior);
  settings.set("angle_term", fo.angle_term);
  const bool given = fo.init == phd::InitSource::Given, previous = fo.init == phd::InitSource::Previous;
  settings.set("init", given ? "given" : previous ? "previous frame" : "prior sample");
  settings.set("seed", double(fo.seed));
  json::Value camera = json::Value::object();
  camera.set("fx", job.K.fx);
  camera.set("fy", job.K.fy);
  camera.set("cx", job.K.cx);
  camera.set("cy", job.K.cy);
  camera.set("width", job.K.width);
  camera.set("height", job.K.height);
  settings.set("camera", camera);
  return settings;
}

json::Value timing_json(const phd::FitTiming& timing) {
  json::Value tj = json::Value::object();
  tj.set("seconds", timing.total);
  tj.set("network_seconds", timing.network);
  tj.set("network_calls", timing.network_calls);
  tj.set("point_fitter_seconds", timing.point_fitter);
  tj.set("body_model_seconds", timing.body_model);
  tj.set("losses_seconds", timing.losses);
  tj.set("backward_seconds", timing.backward);
  tj.set("optimiser_seconds", timing.optimiser);
  tj.set("frames", timing.frames);
  return tj;
}

json::Value results_json(const FitJob& job, const FitInputs& in, const FitShape& shape, const FitRun& run) {
  json::Value jframes = json::Value::array();
  for (size_t i = 0; i < run.fits.size(); ++i) jframes.push_back(frame_json(in.kps[i], run.fits[i], run.points[i]));
  json::Value results = json::Value::object();
  results.set("settings", settings_json(job));
  results.set("subject", shape.subject);
  results.set("timing", timing_json(run.timing));
  results.set("frames", jframes);
  return results;
}

// MPJPE, PA-MPJPE, C-MPJPE and the pelvis error of the fitted frames against a benchmark
// truth.json: the line phd_fit prints; the figures go to results["metrics"].
std::string score_against_truth(const std::string& path, const FitRun& run, json::Value& results) {
  const eval::SubjectTruth truth = eval::read_truth(path);
  if (truth.frames.size() != run.fits.size())
    throw nn::IoError(path + ": " + std::to_string(truth.frames.size()) + " truth frames for " + std::to_string(run.fits.size()) +
                      " fitted");
  double mp = 0, pa = 0, cm = 0, pel = 0;
  int n = 0;
  for (size_t i = 0; i < run.fits.size(); ++i) {
    if (!run.fits[i].ok) continue;
    float a[72];
    const float* b = truth.frames[i].joints24;
    for (int k = 0; k < 72; ++k) a[k] = float(run.points[i][size_t(smpl::kSurface * 3 + k)]);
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
void write_meshes(const FitJob& job, const FitInputs& in, const std::vector<double>& beta, const FitRun& run) {
  nn::make_dirs(job.out + "/meshes");
  const smpl::BodyLayer<double> dl(in.model);
  for (size_t i = 0; i < run.fits.size(); ++i) {
    if (!run.fits[i].ok) continue;
    nn::Tape<double> tp;
    nn::NoGrad<double> ng(tp);
    const nn::Tensor<double> tt = tp.constant(nn::Shape{1, 3}, run.fits[i].transl);
    const nn::Tensor<double> V =
        dl.vertices(tp, tp.constant(nn::Shape{1, int(beta.size())}, beta.data()), tp.constant(nn::Shape{1, 24, 3}, run.fits[i].pose), &tt);
    smpl::write_obj(job.out + "/meshes/" + stem(in.kps[i].source) + ".obj", std::vector<double>(V.data, V.data + V.numel()),
                    in.model.faces);
  }
}

// overlays/NNNNNN.png of every frame and a contact sheet of up to 12 of them.
void write_overlays(const FitJob& job, const FitInputs& in, const std::vector<double>& beta, const FitRun& run) {
  nn::make_dirs(job.out + "/overlays");
  const smpl::BodyLayer<float> layer(in.model);
  std::vector<render::Image> tiles;
  const size_t step = std::max<size_t>(1, run.fits.size() / 12);
  for (size_t i = 0; i < run.fits.size(); ++i) {
    const render::Image im = overlay(layer, beta, run.fits[i], job.K, in.kps[i].coco, in.images[i].empty() ? nullptr : &in.images[i]);
    im.save_png(job.out + "/overlays/" + stem(in.kps[i].source) + ".png");
    if (i % step == 0 && tiles.size() < 12) {
      render::Image t = im.resized(std::min(480, im.width));
      render::draw_text(t, 4, 4, stem(in.kps[i].source), render::Color{20, 20, 20}, 1);
      tiles.push_back(t);
    }
  }
  render::contact_sheet(tiles, 4, render::Color{255, 255, 255}, 4).save_png(job.out + "/contact_sheet.png");
}

void print_summary(const FitJob& job, const FitResult& res, const FitRun& run, const std::string& metrics) {
  for (const std::string& w : res.warnings) std::fprintf(stderr, "phd_fit: warning: %s\n", w.c_str());
  const phd::FitTiming& timing = run.timing;
  const int ok = timing.frames;
  const std::string& out = job.out;
  std::printf("phd_fit: %d of %zu frames fitted in %.1f s (%.0f ms per frame, PointDiT %.0f %%); results in %s/results.json%s\n", ok,
              run.fits.size(), timing.total, ok ? 1e3 * timing.total / ok : 0.0,
              timing.total > 0 ? 100 * timing.network / timing.total : 0.0, out.c_str(),
              job.overlays ? (", pictures in " + out + "/overlays and " + out + "/contact_sheet.png").c_str() : "");
  if (!metrics.empty()) std::printf("phd_fit: %s\n", metrics.c_str());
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
  job.keypoints = cli.str("keypoints");
  if (job.keypoints.empty()) throw UsageError("--keypoints is required");
  const long threads = cli.integer("threads");
  if (threads < 0) throw UsageError("--threads must be >= 0");
  job.threads = int(threads);
  phd::FitOptions& fo = job.fit;
  fo.iterations = int(cli.integer("iterations"));
  if (fo.iterations < 0) throw UsageError("--iterations must be >= 0");
  fo.refresh_every = int(cli.integer("refresh-every"));
  fo.batch = int(cli.integer("batch"));
  fo.guidance = cli.num("guidance");
  if (fo.refresh_every < 1) throw UsageError("--refresh-every must be >= 1");
  if (fo.batch < 1) throw UsageError("--batch must be >= 1");
  if (!(fo.guidance >= 0 && fo.guidance <= 20)) throw UsageError("--guidance must be in [0, 20]");
  job.K = read_job_camera(cli);
  read_job_measurements(cli, job);
  const std::string rest = cli.str("rest");
  if (rest != "T" && rest != "I") throw UsageError("--rest must be T or I");
  job.rest = rest == "I" ? phd::RestPose::IPose : phd::RestPose::TPose;
  job.shape = cli.str("shape");
  job.calibration = cli.str("calibration");
  if (job.shape.empty()) {
    if (job.calibration.empty()) throw UsageError("give --calibration FILE (a rest-pose frame) or --shape FILE");
    job.shape_dims = int(cli.integer("shape-dims"));
    if (job.shape_dims < 1) throw UsageError("--shape-dims must be >= 1");
  }
  fo.prior = !cli.on("no-prior");
  fo.angle_term = !cli.on("no-angle");
  fo.seed = uint64_t(cli.integer("seed"));
  job.previous_init = cli.on("previous-init");
  job.images = cli.str("frames");
  job.init = cli.str("init");
  job.truth = cli.str("truth");
  job.body_model = cli.input_path("body-model");
  job.weights = cli.input_path("weights");
  job.out = cli.str("out");
  job.obj = cli.on("obj");
  job.overlays = !cli.on("no-images");
  return true;
}

FitResult fit_app(const std::vector<std::string>& args, bool quiet) {
  FitResult res;
  try {
    FitJob job;
    if (!parse_fit_job(args, job)) return res;
    if (job.threads > 0) nn::set_threads(job.threads);
    const FitInputs in = load_inputs(job);
    job.fit.init = !in.init.empty() ? phd::InitSource::Given : job.previous_init ? phd::InitSource::Previous : phd::InitSource::PriorSample;
    const FitShape shape = make_shape(job, in, quiet);
    const FitRun run = fit_frames(job, in, shape.beta, quiet);
    for (size_t i = 0; i < run.fits.size(); ++i)
      if (!run.fits[i].ok)
        res.warnings.push_back(in.kps[i].source + ": skipped (fewer than 2 keypoints with confidence and finite coordinates)");
    json::Value results = results_json(job, in, shape, run);
    const std::string metrics = job.truth.empty() ? "" : score_against_truth(job.truth, run, results);
    nn::write_file_atomic(job.out + "/results.json", results.dump(1) + "\n");
    smpl::write_obj(job.out + "/subject.obj", in.model.shaped_vertices(shape.beta.data(), int(shape.beta.size())), in.model.faces);
    if (job.obj) write_meshes(job, in, shape.beta, run);
    if (job.overlays) write_overlays(job, in, shape.beta, run);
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
  const FitResult r = fit_app(std::vector<std::string>(argv + 1, argv + argc));
  return r.code == 0 ? 0 : report("phd_fit", {r.code, r.message});
}

}  // namespace app
