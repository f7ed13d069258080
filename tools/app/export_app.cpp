// tools/app/export_app.cpp — phd_body export: results.json -> anim::Motion -> BVH / glTF.
#include "tools/app/export_app.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>
#include <utility>
#include <vector>

#include "nn/io/io.h"
#include "nn/io/json.h"
#include "phd/data/keypoints_io.h"
#include "smpl/export/bvh.h"
#include "smpl/export/gltf.h"
#include "smpl/export/smpl_npz.h"
#include "tools/app/cli.h"

namespace app {

namespace {

// n numbers of a JSON array into out, each finite and within [-limit, limit]; an IoError
// naming the file and the field otherwise (a hand-edited pelvis of 1e308 became inf in the
// BVH and the glTF).
void read_numbers(const json::Value& a, size_t n, double* out, const std::string& path, const std::string& what, double limit,
                  const char* unit) {
  if (!a.is_array() || a.size() != n) throw nn::IoError(path + ": " + what + " must hold " + std::to_string(n) + " numbers");
  for (size_t i = 0; i < n; ++i) {
    const std::string field = what + "[" + std::to_string(i) + "]";
    if (!a[i].is_number() || !std::isfinite(a[i].as_number())) throw nn::IoError(path + ": " + field + " is not a finite number");
    if (std::fabs(a[i].as_number()) > limit)
      throw nn::IoError(path + ": " + field + " = " + nn::number_text(a[i].as_number()) + " is outside [-" + nn::number_text(limit) + ", " +
                        nn::number_text(limit) + "] " + unit);
    out[i] = a[i].as_number();
  }
}

// The ranges of what phd_fit reads and writes: beta as --shape takes it, axis-angle radians
// as --init takes them, the pelvis within 10 km of the camera.
constexpr double kBetaLimit = 10, kAngleLimit = 100, kPelvisLimit = 1e4;

// The motion of a phd_fit results.json (skipped frames invalid: the exporters hold the last pose).
anim::Motion read_motion(const std::string& path, const json::Value& js, double fps) {
  anim::Motion m;
  m.fps = fps;
  const json::Value& beta = js.at("subject").at("beta");
  m.beta.resize(beta.size());
  read_numbers(beta, beta.size(), m.beta.data(), path, "subject.beta", kBetaLimit, "(shape components)");
  const json::Value& frames = js.at("frames");
  for (size_t i = 0; i < frames.size(); ++i) {
    const json::Value& f = frames[i];
    std::array<double, 72> pose{};
    std::array<double, 3> pelvis{};
    const bool ok = f.at("ok").as_bool();
    if (ok) {
      const std::string w = "frames[" + std::to_string(i) + "].";
      read_numbers(f.at("phi"), 3, pose.data(), path, w + "phi", kAngleLimit, "(radians)");
      read_numbers(f.at("theta"), 69, pose.data() + 3, path, w + "theta", kAngleLimit, "(radians)");
      read_numbers(f.at("pelvis"), 3, pelvis.data(), path, w + "pelvis", kPelvisLimit, "(metres)");
    }
    m.pose.push_back(pose);
    m.pelvis.push_back(pelvis);
    m.valid.push_back(ok);
  }
  // Said of the file read (the exporters name the file they would write).
  if (frames.size() == 0) throw nn::IoError(path + ": holds no frames: no motion to export");
  if (std::find(m.valid.begin(), m.valid.end(), true) == m.valid.end())
    throw nn::IoError(path + ": no frame has \"ok\": true (all " + std::to_string(frames.size()) +
                      " were skipped or failed): no motion to export");
  return m;
}

// settings.camera, checked by phd_fit's rules (phd::check_camera); the size a whole number
// before it becomes an int.
smpl::Camera read_camera(const std::string& path, const json::Value& js) {
  const json::Value& c = js.at("settings").at("camera");
  smpl::Camera K;
  K.fx = c.at("fx").as_number(), K.fy = c.at("fy").as_number(), K.cx = c.at("cx").as_number(), K.cy = c.at("cy").as_number();
  for (const char* k : {"width", "height"}) {
    const double v = c.at(k).as_number();
    if (!(v >= 1 && v <= 1e6 && v == std::floor(v)))
      throw nn::IoError(path + ": settings.camera." + k + " = " + nn::number_text(v) + " is not a whole number in [1, 1e6]");
  }
  K.width = int(c.at("width").as_number()), K.height = int(c.at("height").as_number());
  phd::check_camera(K, path + ": settings.camera");
  return K;
}

}  // namespace

std::vector<std::pair<std::string, std::string>> AnimationPaths::options() const {
  return {{"--bvh", bvh}, {"--gltf", gltf}, {"--npz", npz}};
}

void refuse_one_file(const AnimationPaths& paths) {
  const std::vector<std::pair<std::string, std::string>> o = paths.options();
  for (size_t a = 0; a < o.size(); ++a)
    for (size_t b = a + 1; b < o.size(); ++b)
      if (!o[a].second.empty() && normal_path(o[a].second) == normal_path(o[b].second))
        throw UsageError(o[a].first + " and " + o[b].first + " name one file (" + o[b].second + "): give each its own");
}

std::vector<std::pair<std::string, std::string>> animation_files(const smpl::BodyModel& model, const anim::Motion& motion,
                                                                 const anim::ExportOptions& options, const smpl::Camera* camera,
                                                                 const AnimationPaths& paths) {
  std::vector<std::pair<std::string, std::string>> files;
  if (!paths.bvh.empty()) files.emplace_back(paths.bvh, anim::bvh_text(model, motion, options, paths.bvh));
  if (!paths.gltf.empty()) files.emplace_back(paths.gltf, anim::glb_bytes(model, motion, options, camera, paths.gltf));
  if (!paths.npz.empty()) files.emplace_back(paths.npz, anim::smpl_npz_bytes(model, motion, options, paths.npz));
  return files;
}

int export_command(int argc, char** argv) {
  Cli cli("phd_body export RESULTS.json",
          "Write a phd_fit run's motion (its results.json) as BVH, binary glTF and / or SMPL parameters (.npz).");
  cli.option("bvh", "", "the motion as BVH (the subject's skeleton, centimetres)")
      .option("gltf", "", "the mesh, its skin, the motion and the video camera as binary glTF 2.0 (.glb)")
      .option("npz", "", "SMPL parameters of the motion (.npz: poses, trans, betas, mocap_framerate, valid)")
      .option("fps", "30", "the video's frame rate")
      .option("body-model", "", "body model .npz (default: the one the fit used)");
  cli.flag("camera-frame", "root motion in the camera frame (x right, y down, z forward) instead of the Y-up world");
  if (cli.parse_or_help(argc, argv, 2)) return 0;
  if (cli.positional().size() != 1) throw UsageError("give one results.json");
  const AnimationPaths paths{cli.str("bvh"), cli.str("gltf"), cli.str("npz")};
  if (paths.bvh.empty() && paths.gltf.empty() && paths.npz.empty()) throw UsageError("give --bvh FILE, --gltf FILE and / or --npz FILE");
  // A frame at most 60 s long: the longest frame time a BVH reader here (and most others) takes.
  const double fps = cli.num("fps", 1.0 / 60, 1000);
  const std::string path = cli.positional()[0];
  // No output over the other or over the input (--bvh RESULTS.json replaced the results).
  for (const auto& [option, file] : paths.options())
    if (!file.empty() && normal_path(file) == normal_path(path))
      throw UsageError(option + " " + file + ": that is the results.json read (give the animation another name)");
  refuse_one_file(paths);
  json::Value js;
  anim::Motion m;
  smpl::Camera K;
  std::string model_path = cli.str("body-model");
  try {
    js = json::Value::parse(nn::read_file(path), path);
    m = read_motion(path, js, fps);
    K = read_camera(path, js);
    if (model_path.empty()) model_path = js.at("settings").at("body_model").as_string();
  } catch (const json::Error& e) {
    throw nn::IoError(path + ": not a phd_fit results.json (" + e.what() + ")");
  }
  const smpl::BodyModel model = smpl::BodyModel::load(model_path);
  if (int(m.beta.size()) > model.B)
    throw nn::IoError(path + ": subject.beta has " + std::to_string(m.beta.size()) + " components, more than the " +
                      std::to_string(model.B) + " of the body model " + model_path);
  anim::ExportOptions o;
  if (cli.on("camera-frame")) o.frame = anim::RootFrame::Camera;
  const std::vector<std::pair<std::string, std::string>> files = animation_files(model, m, o, &K, paths);
  nn::write_files_atomic(files);  // all or none (an unwritable --gltf left a new --bvh)
  std::string written;
  for (const auto& f : files) written += " -> " + f.first;
  std::printf("phd_body export: %d frames of %s%s\n", m.frames(), path.c_str(), written.c_str());
  return 0;
}

}  // namespace app
