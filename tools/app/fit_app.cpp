#include "tools/app/fit_app.h"

#include <cmath>
#include <cstdio>
#include <memory>

#include "eval/benchmark.h"
#include "eval/metrics.h"
#include "tools/app/cli.h"
#include "nn/io/io.h"
#include "nn/io/json.h"
#include "nn/parallel.h"
#include "nn/progress.h"
#include "phd/fit/fit.h"
#include "phd/data/keypoints_io.h"
#include "phd/fit/shapify.h"
#include "smpl/body_layer.h"
#include "smpl/render/render.h"

namespace phd {

namespace {

const char* const kDemo = "examples/demo/subject_00";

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
      if (!a.is_array() || a.size() != n) throw nn::IoError(path + ": frame " + std::to_string(i) + ": " + what + " must have " + std::to_string(n) + " numbers");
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

render::Image overlay(const smpl::BodyLayer<float>& layer, const std::vector<double>& beta, const FrameFit& fit, const smpl::Camera& K,
                      const float* coco, const render::Image* frame) {
  const smpl::BodyModel& m = layer.model();
  render::Image bg = frame && !frame->empty() ? *frame : render::Image(K.width, K.height, render::Color{236, 236, 230});
  render::Canvas canvas(bg);
  if (fit.ok) {
    nn::Tape<float> tp(size_t(8) << 20);
    tp.set_grad_enabled(false);
    std::vector<float> b(beta.begin(), beta.end()), p(fit.pose, fit.pose + 72), t(fit.transl, fit.transl + 3);
    const nn::Tensor<float> tt = tp.constant(nn::Shape{1, 3}, t.data());
    const nn::Tensor<float> V = layer.vertices(tp, tp.constant(nn::Shape{1, int(b.size())}, b.data()), tp.constant(nn::Shape{1, 24, 3}, p.data()), &tt);
    render::MeshStyle style;
    style.color = render::Color{90, 150, 230};
    style.opacity = 0.6f;
    canvas.draw_mesh(smpl::Camera{K.fx, K.fy, K.cx, K.cy, canvas.width(), canvas.height()}, render::Mesh{V.data, m.V, m.faces.data(), m.F}, style);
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
  render::draw_keypoints(canvas.image(), xy, conf, 17, kCocoEdges, ks);
  if (!fit.ok) render::draw_text(canvas.image(), 8, 8, "skipped: no usable keypoints", render::Color{200, 30, 30}, 2);
  return canvas.image();
}

}  // namespace

AppResult fit_app(const std::vector<std::string>& args_in, bool quiet) {
  AppResult res;
  app::Cli cli("phd_fit",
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
      .option("refresh-every", std::to_string(FitOptions{}.refresh_every), "iterations between point-distillation rounds")
      .option("guidance", nn::number_text(FitOptions{}.guidance), "classifier-free guidance weight of the prior (1: one network pass per step)")
      .option("batch", std::to_string(FitOptions{}.batch), "frames fitted together (one network call per sampler step)")
      .option("shape-dims", "10", "shape components fitted by SHAPify")
      .option("seed", "1", "random seed (prior samples and re-noising)");
  cli.flag("no-prior", "fit the 2D keypoints only (no point distillation)")
      .flag("no-angle", "point distillation with the point term only (no angle term)")
      .flag("previous-init", "start each frame from the previous frame's result")
      .flag("obj", "also write meshes/NNNNNN.obj per frame")
      .flag("no-images", "skip the overlay pictures and the contact sheet");
  std::vector<std::string> args = args_in;
  const bool demo = args.empty();
  if (demo) {
    const std::string d = kDemo;
    args = {"--keypoints", d + "/frames", "--camera", d + "/camera.json", "--calibration", d + "/calibration.json", "--subject",
            d + "/subject.json", "--frames", d + "/images", "--truth", d + "/truth.json", "--out", "out/demo"};
  }
  std::vector<char*> argv{const_cast<char*>("phd_fit")};
  for (std::string& a : args) argv.push_back(&a[0]);
  try {
    if (cli.parse_or_help(int(argv.size()), argv.data())) return res;
    if (demo && !nn::file_exists(kDemo)) throw nn::IoError(std::string(kDemo) + ": the demo is missing (run from the repository root, or give --keypoints)");
    if (cli.str("keypoints").empty()) throw app::UsageError("--keypoints is required");
    const long threads = cli.integer("threads");
    if (threads < 0) throw app::UsageError("--threads must be >= 0");
    if (threads > 0) nn::set_threads(int(threads));
    const int iterations = int(cli.integer("iterations"));
    if (iterations < 0) throw app::UsageError("--iterations must be >= 0");
    const int refresh_every = int(cli.integer("refresh-every")), batch = int(cli.integer("batch"));
    const double guidance = cli.num("guidance");
    if (refresh_every < 1) throw app::UsageError("--refresh-every must be >= 1");
    if (batch < 1) throw app::UsageError("--batch must be >= 1");
    if (!(guidance >= 0 && guidance <= 20)) throw app::UsageError("--guidance must be in [0, 20]");

    // ---- read and check everything ----------------------------------------------
    smpl::Camera K;
    if (!cli.str("camera").empty()) {
      K = read_camera(cli.str("camera"));
    } else if (!cli.str("focal").empty()) {
      if (cli.str("width").empty() || cli.str("height-px").empty()) throw app::UsageError("--focal needs --width and --height-px");
      K.fx = K.fy = cli.num("focal");
      K.width = int(cli.integer("width"));
      K.height = int(cli.integer("height-px"));
      K.cx = 0.5 * (K.width - 1);
      K.cy = 0.5 * (K.height - 1);
    } else {
      throw app::UsageError("give --camera FILE or --focal F --width W --height-px H");
    }
    if (!(K.fx > 0) || !(K.fy > 0) || !std::isfinite(K.fx) || !std::isfinite(K.fy))
      throw nn::IoError((cli.str("camera").empty() ? std::string("--focal") : cli.str("camera")) + ": the focal length must be positive");
    if (K.width <= 0 || K.height <= 0) throw nn::IoError((cli.str("camera").empty() ? std::string("--width/--height-px") : cli.str("camera")) + ": the image size must be positive");

    double height = 0, weight = 0;
    if (!cli.str("subject").empty()) {
      const Subject s = read_subject(cli.str("subject"));
      height = s.height;
      weight = s.weight;
      if (!(height > 0) || !(weight > 0)) throw nn::IoError(cli.str("subject") + ": height and weight must be positive");
    }
    if (!cli.str("height").empty()) height = cli.num("height");
    if (!cli.str("weight").empty()) weight = cli.num("weight");
    if (!(height >= 0) || !std::isfinite(height) || (cli.has("height") && height <= 0)) throw app::UsageError("--height must be a positive number of metres");
    if (!(weight >= 0) || !std::isfinite(weight) || (cli.has("weight") && weight <= 0)) throw app::UsageError("--weight must be a positive number of kg");
    if (height > 3) throw app::UsageError("--height is in metres (got " + cli.str("height") + ")");
    if ((height > 0) != (weight > 0)) throw app::UsageError("give both --height and --weight, or neither");

    const std::vector<Keypoints2D> kps = read_keypoints(cli.str("keypoints"));
    const smpl::BodyModel model = smpl::BodyModel::load(cli.str("body-model"));
    const bool prior_needed = !cli.on("no-prior") || (cli.str("init").empty() && !cli.on("previous-init"));
    std::unique_ptr<PointPrior> prior;
    if (prior_needed) prior.reset(new PointPrior(PointPrior::load(cli.str("weights"))));
    std::vector<std::vector<double>> init;
    if (!cli.str("init").empty()) init = read_init_file(cli.str("init"), kps.size());
    const std::string rest = cli.str("rest");
    if (rest != "T" && rest != "I") throw app::UsageError("--rest must be T or I");
    Keypoints2D cal;
    if (cli.str("shape").empty()) {
      if (cli.str("calibration").empty()) throw app::UsageError("give --calibration FILE (a rest-pose frame) or --shape FILE");
      cal = read_keypoints_file(cli.str("calibration"));
    }
    std::vector<render::Image> images(kps.size());
    if (!cli.str("frames").empty() && !cli.on("no-images")) {
      const std::string dir = cli.str("frames");
      if (!nn::file_exists(dir)) throw nn::IoError(dir + ": no such folder");
      for (size_t i = 0; i < kps.size(); ++i)
        for (const char* ext : {".png", ".jpg", ".jpeg"}) {
          const std::string p = dir + "/" + stem(kps[i].source) + ext;
          if (nn::file_exists(p)) {
            images[i] = render::Image::load(p);
            if (images[i].width != K.width || images[i].height != K.height)
              throw nn::IoError(p + ": the image is " + std::to_string(images[i].width) + "x" + std::to_string(images[i].height) +
                                ", the camera says " + std::to_string(K.width) + "x" + std::to_string(K.height));
            break;
          }
        }
    }
    const std::string out = cli.str("out");
    // The output folder must be writable before any work is done.
    nn::make_dirs(out);
    nn::write_file_atomic(out + "/.phd_fit_probe", "");
    std::remove((out + "/.phd_fit_probe").c_str());

    // ---- the shape ------------------------------------------------------------------
    std::vector<double> beta;
    json::Value subject = json::Value::object();
    if (!cli.str("shape").empty()) {
      beta = read_shape_file(cli.str("shape"));
      if (int(beta.size()) > model.B) beta.resize(size_t(model.B));
      subject.set("source", cli.str("shape"));
    } else {
      if (all_zero_confidence(cal)) throw nn::IoError(cal.source + ": the calibration frame has no keypoint with confidence");
      ShapifyOptions so;
      so.shape_dims = int(cli.integer("shape-dims"));
      if (so.shape_dims < 1) throw app::UsageError("--shape-dims must be >= 1");
      ShapifyInput in;
      std::copy(cal.coco, cal.coco + 51, in.coco);
      in.K = K;
      in.rest = rest == "I" ? RestPose::IPose : RestPose::TPose;
      in.height = height;
      in.weight = weight;
      ShapifyResult sr;
      try {
        sr = Shapifier(model, so).run(in);
      } catch (const std::invalid_argument& e) {
        throw nn::IoError(cal.source + ": " + std::string(e.what()).substr(std::string("shapify: ").size()));
      }
      beta = sr.beta;
      subject.set("source", "SHAPify of " + cal.source + (height > 0 ? " with height and weight" : " without measurements"));
      json::Value c = json::Value::object();
      c.set("reprojection_px", sr.loss_rep);
      c.set("beta_term", sr.loss_beta);
      c.set("height_term", sr.loss_height);
      c.set("weight_term", sr.loss_weight);
      c.set("seconds", sr.seconds);
      subject.set("calibration", c);
      if (!quiet) std::fprintf(stderr, "phd_fit: SHAPify %.2f s: height %.3f m, weight %.1f kg, keypoint error %.1f px\n", sr.seconds, sr.height, sr.weight, sr.loss_rep);
    }
    const smpl::VolumePolynomial vol(model, int(beta.size()));
    subject.set("beta", numbers(beta.data(), int(beta.size())));
    subject.set("height", smpl::body_height(model, beta.data(), int(beta.size())));
    subject.set("weight", vol.weight(beta.data()));
    if (height > 0) {
      subject.set("given_height", height);
      subject.set("given_weight", weight);
    }

    // ---- the frames -----------------------------------------------------------------
    FitOptions fo;
    fo.iterations = iterations;
    fo.refresh_every = refresh_every;
    fo.guidance = guidance;
    fo.batch = batch;
    fo.prior = !cli.on("no-prior");
    fo.angle_term = !cli.on("no-angle");
    fo.seed = uint64_t(cli.integer("seed"));
    fo.init = !init.empty() ? InitSource::Given : cli.on("previous-init") ? InitSource::Previous : InitSource::PriorSample;
    std::vector<FrameInput> frames(kps.size());
    for (size_t i = 0; i < kps.size(); ++i) {
      std::copy(kps[i].coco, kps[i].coco + 51, frames[i].coco);
      frames[i].K = K;
      if (!init.empty()) {
        frames[i].has_init = true;
        std::copy(init[i].begin(), init[i].end(), frames[i].init_pose);
      }
    }
    const Fitter fitter(model, prior.get(), beta, fo);
    FitTiming timing;
    std::unique_ptr<nn::ProgressBar> bar;
    if (!quiet) bar.reset(new nn::ProgressBar("fitting", long(frames.size()), "frames"));
    const std::vector<FrameFit> fits = fitter.fit(frames, &timing, [&](int done, int) {
      if (bar) bar->update(done);
    });
    if (bar) bar->finish();
    for (size_t i = 0; i < fits.size(); ++i)
      if (!fits[i].ok) res.warnings.push_back(kps[i].source + ": skipped (fewer than 2 keypoints with confidence and finite coordinates)");

    // ---- results --------------------------------------------------------------------
    const PointFitter pf(model, int(beta.size()));
    json::Value jframes = json::Value::array();
    std::vector<std::vector<double>> points(fits.size());
    for (size_t i = 0; i < fits.size(); ++i) {
      json::Value f = json::Value::object();
      f.set("file", kps[i].source);
      f.set("ok", fits[i].ok);
      if (!fits[i].ok) {
        f.set("skipped", "fewer than 2 keypoints with confidence and finite coordinates");
      } else {
        const FrameFit& r = fits[i];
        points[i] = pf.points(r.pose, r.transl, beta);
        f.set("phi", numbers(r.pose, 3));
        f.set("theta", numbers(r.pose + 3, 69));
        f.set("pelvis", numbers(r.pelvis, 3));
        f.set("transl", numbers(r.transl, 3));
        f.set("joints24", numbers(&points[i][size_t(smpl::kSurface) * 3], 72));
        f.set("joints45", numbers(&points[i][size_t(smpl::kSurface) * 3], 135));
        json::Value l = json::Value::object();
        l.set("reprojection_px", r.reprojection_px);
        l.set("data", r.data);
        l.set("point", r.point_loss);
        l.set("angle", r.angle_loss);
        f.set("losses", l);
      }
      jframes.push_back(f);
    }
    json::Value settings = json::Value::object();
    settings.set("keypoints", cli.str("keypoints"));
    settings.set("body_model", cli.str("body-model"));
    settings.set("weights", cli.str("weights"));
    settings.set("iterations", iterations);
    settings.set("refresh_every", refresh_every);
    settings.set("guidance", guidance);
    settings.set("batch", batch);
    settings.set("prior", fo.prior);
    settings.set("angle_term", fo.angle_term);
    settings.set("init", fo.init == InitSource::Given ? "given" : fo.init == InitSource::Previous ? "previous frame" : "prior sample");
    settings.set("seed", double(fo.seed));
    json::Value camera = json::Value::object();
    camera.set("fx", K.fx);
    camera.set("fy", K.fy);
    camera.set("cx", K.cx);
    camera.set("cy", K.cy);
    camera.set("width", K.width);
    camera.set("height", K.height);
    settings.set("camera", camera);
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
    json::Value results = json::Value::object();
    results.set("settings", settings);
    results.set("subject", subject);
    results.set("timing", tj);
    results.set("frames", jframes);

    // Metrics against a truth file, when given.
    std::string metrics;
    if (!cli.str("truth").empty()) {
      const std::string tpath = cli.str("truth");
      const json::Value truth = json::Value::parse(nn::read_file(tpath), tpath);
      const json::Value& tf = truth.at("frames");
      if (tf.size() != fits.size()) throw nn::IoError(tpath + ": " + std::to_string(tf.size()) + " truth frames for " + std::to_string(fits.size()) + " fitted");
      double mp = 0, pa = 0, cm = 0, pel = 0;
      int n = 0;
      for (size_t i = 0; i < fits.size(); ++i) {
        if (!fits[i].ok) continue;
        float a[72], b[72];
        const json::Value& j = tf[i].at("joints24");
        for (int k = 0; k < 72; ++k) {
          a[k] = float(points[i][size_t(smpl::kSurface * 3 + k)]);
          b[k] = float(j[size_t(k)].as_number());
        }
        mp += eval::mpjpe(a, b, 24);
        pa += eval::pa_mpjpe(a, b, 24);
        cm += eval::c_mpjpe(a, b, 24);
        pel += eval::point_error(a, b);
        ++n;
      }
      char line[256];
      std::snprintf(line, sizeof line, "against %s (%d frames): MPJPE %.1f mm, PA-MPJPE %.1f mm, C-MPJPE %.1f mm, pelvis %.1f mm", tpath.c_str(), n,
                    1e3 * mp / std::max(n, 1), 1e3 * pa / std::max(n, 1), 1e3 * cm / std::max(n, 1), 1e3 * pel / std::max(n, 1));
      metrics = line;
      json::Value m = json::Value::object();
      m.set("mpjpe_mm", 1e3 * mp / std::max(n, 1));
      m.set("pa_mpjpe_mm", 1e3 * pa / std::max(n, 1));
      m.set("c_mpjpe_mm", 1e3 * cm / std::max(n, 1));
      m.set("pelvis_mm", 1e3 * pel / std::max(n, 1));
      results.set("metrics", m);
    }

    // ---- writing (each file atomic) ------------------------------------------------
    nn::write_file_atomic(out + "/results.json", results.dump(1) + "\n");
    smpl::write_obj(out + "/subject.obj", model.shaped_vertices(beta.data(), int(beta.size())), model.faces);
    const smpl::BodyLayer<float> layer(model);
    if (cli.on("obj")) {
      nn::make_dirs(out + "/meshes");
      for (size_t i = 0; i < fits.size(); ++i) {
        if (!fits[i].ok) continue;
        nn::Tape<double> tp;
        nn::NoGrad<double> ng(tp);
        const smpl::BodyLayer<double> dl(model);
        const nn::Tensor<double> tt = tp.constant(nn::Shape{1, 3}, fits[i].transl);
        const nn::Tensor<double> V = dl.vertices(tp, tp.constant(nn::Shape{1, int(beta.size())}, beta.data()), tp.constant(nn::Shape{1, 24, 3}, fits[i].pose), &tt);
        smpl::write_obj(out + "/meshes/" + stem(kps[i].source) + ".obj", std::vector<double>(V.data, V.data + V.numel()), model.faces);
      }
    }
    if (!cli.on("no-images")) {
      nn::make_dirs(out + "/overlays");
      std::vector<render::Image> tiles;
      const size_t step = std::max<size_t>(1, fits.size() / 12);
      for (size_t i = 0; i < fits.size(); ++i) {
        const render::Image im = overlay(layer, beta, fits[i], K, kps[i].coco, images[i].empty() ? nullptr : &images[i]);
        im.save_png(out + "/overlays/" + stem(kps[i].source) + ".png");
        if (i % step == 0 && tiles.size() < 12) {
          render::Image t = im.resized(std::min(480, im.width));
          render::draw_text(t, 4, 4, stem(kps[i].source), render::Color{20, 20, 20}, 1);
          tiles.push_back(t);
        }
      }
      render::contact_sheet(tiles, 4, render::Color{255, 255, 255}, 4).save_png(out + "/contact_sheet.png");
    }
    res.out_dir = out;
    if (!quiet) {
      for (const std::string& w : res.warnings) std::fprintf(stderr, "phd_fit: warning: %s\n", w.c_str());
      const int ok = timing.frames;
      std::printf("phd_fit: %d of %zu frames fitted in %.1f s (%.0f ms per frame, PointDiT %.0f %%); results in %s/results.json%s\n", ok, fits.size(),
                  timing.total, ok ? 1e3 * timing.total / ok : 0.0, timing.total > 0 ? 100 * timing.network / timing.total : 0.0, out.c_str(),
                  cli.on("no-images") ? "" : (", pictures in " + out + "/overlays and " + out + "/contact_sheet.png").c_str());
      if (!metrics.empty()) std::printf("phd_fit: %s\n", metrics.c_str());
    }
  } catch (const app::UsageError& e) {
    res.code = 2;
    res.message = std::string(e.what()) + " (see phd_fit --help)";
  } catch (const json::Error& e) {
    res.code = 1;
    res.message = e.what();
  } catch (const std::exception& e) {
    res.code = 1;
    res.message = e.what();
  }
  return res;
}

}  // namespace phd
