#include "eval/benchmark_writer.h"

#include <cmath>
#include <cstdio>

#include "nn/io/io.h"
#include "nn/io/json.h"
#include "nn/progress.h"
#include "phd/data/keypoints_io.h"
#include "phd/data/synth.h"
#include "smpl/body_layer.h"
#include "smpl/render/render.h"
#include "smpl/rotation.h"

namespace phd {

namespace {

json::Value numbers(const double* p, int n) { return json::Value::array(p, p + n); }
json::Value numbers(const float* p, int n) { return json::Value::array(p, p + n); }

// The body of an observation rendered over a blank frame at 1/factor size, with its keypoints.
render::Image picture(const smpl::BodyLayer<float>& layer, const Observation& o, int factor, const std::string& label) {
  const smpl::BodyModel& m = layer.model();
  nn::Tape<float> tp(size_t(8) << 20);
  tp.set_grad_enabled(false);
  std::vector<float> b(o.beta.begin(), o.beta.end()), p(o.pose, o.pose + 72), t(o.transl, o.transl + 3);
  nn::Tensor<float> V = layer.vertices(tp, tp.constant(nn::Shape{1, m.B}, b.data()), tp.constant(nn::Shape{1, 24, 3}, p.data()), nullptr);
  nn::Tensor<float> Tt = tp.constant(nn::Shape{1, 3}, t.data());
  for (int i = 0; i < m.V; ++i)
    for (int c = 0; c < 3; ++c) V.data[i * 3 + c] += Tt.data[c];
  smpl::Camera cam{o.K.fx / factor,    o.K.fy / factor,    (o.K.cx + 0.5) / factor - 0.5, (o.K.cy + 0.5) / factor - 0.5,
                   o.K.width / factor, o.K.height / factor};
  render::Canvas canvas(cam.width, cam.height, render::Color{235, 235, 228});
  render::Mesh mesh{V.data, m.V, m.faces.data(), m.F};
  canvas.draw_mesh(cam, mesh, render::MeshStyle{});
  float kp[34], conf[17];
  for (int k = 0; k < 17; ++k) {
    kp[2 * k] = float((o.coco[3 * k] + 0.5) / factor - 0.5);
    kp[2 * k + 1] = float((o.coco[3 * k + 1] + 0.5) / factor - 0.5);
    conf[k] = o.coco[3 * k + 2];
  }
  render::KeypointStyle ks;
  ks.radius = 3;
  render::draw_keypoints(canvas.image(), kp, conf, 17, kCocoEdges, ks);
  render::draw_text(canvas.image(), 4, 4, label, render::Color{10, 10, 10}, 1);
  return canvas.image();
}

// The body alone, as a camera would have filmed it (for the demo's video frames).
render::Image video_frame(const smpl::BodyLayer<float>& layer, const Observation& o) {
  const smpl::BodyModel& m = layer.model();
  nn::Tape<float> tp(size_t(8) << 20);
  tp.set_grad_enabled(false);
  std::vector<float> b(o.beta.begin(), o.beta.end()), p(o.pose, o.pose + 72), t(o.transl, o.transl + 3);
  const nn::Tensor<float> tt = tp.constant(nn::Shape{1, 3}, t.data());
  const nn::Tensor<float> V = layer.vertices(tp, tp.constant(nn::Shape{1, m.B}, b.data()), tp.constant(nn::Shape{1, 24, 3}, p.data()), &tt);
  const smpl::Camera cam{o.K.fx, o.K.fy, o.K.cx, o.K.cy, o.K.width, o.K.height};
  render::Canvas canvas(cam.width, cam.height, render::Color{200, 206, 212});
  render::MeshStyle style;
  style.color = render::Color{176, 132, 104};
  canvas.draw_mesh(cam, render::Mesh{V.data, m.V, m.faces.data(), m.F}, style);
  return canvas.image();
}

// Per clip of the dataset: its first frame and its frame count; and the clips of the split
// that have frames.
struct ClipIndex {
  std::vector<int> first, count, clips;
};

ClipIndex index_clips(const PoseDataset& data, int split) {
  ClipIndex x;
  x.first.assign(data.clip_names.size(), -1);
  x.count.assign(data.clip_names.size(), 0);
  for (int i = 0; i < data.frames(); ++i) {
    const int c = data.clip[size_t(i)];
    if (x.first[size_t(c)] < 0) x.first[size_t(c)] = i;
    ++x.count[size_t(c)];
  }
  for (size_t c = 0; c < data.clip_names.size(); ++c)
    if (data.clip_split[c] == split && x.count[c] > 0) x.clips.push_back(int(c));
  if (x.clips.empty()) throw nn::IoError("benchmark: the pose dataset has no clip in the requested split");
  return x;
}

// A window of a clip, posed for one shape.
struct Motion {
  int clip = 0, start = 0;
  std::vector<WorldPose> seq;
};

// One static camera that sees a sequence, and the sequence's mean pelvis (x, z): where it looks.
struct SubjectCamera {
  smpl::Camera K;
  double R[9], C[3];
  double px = 0, pz = 0;
};

// Writes a benchmark's subjects one by one; the contact sheet's tiles gather here.
struct BenchmarkWriter {
  const std::string& dir;
  const PoseDataset& data;
  const smpl::BodyModel& model;
  const BenchmarkOptions& opt;
  const ClipIndex clips;
  const Synthesizer syn;
  const smpl::BodyLayer<float> layer;
  std::vector<render::Image> tiles;

  // A clip of the split (long enough if possible) and a window of it.
  Motion sample_motion(const std::vector<double>& J0, nn::Rng& rng) const {
    Motion mo;
    mo.clip = clips.clips[rng.below(clips.clips.size())];
    for (int tries = 0; tries < 20 && clips.count[size_t(mo.clip)] < opt.frames; ++tries)
      mo.clip = clips.clips[rng.below(clips.clips.size())];
    const int n = std::min(opt.frames, clips.count[size_t(mo.clip)]);
    mo.start = int(rng.below(uint64_t(clips.count[size_t(mo.clip)] - n + 1)));
    mo.seq.resize(static_cast<size_t>(n));
    std::vector<double> zero(size_t(model.B), 0.0);
    const std::vector<double> J0m = model.shaped_joints(zero.data(), model.B);
    for (int f = 0; f < n; ++f) {
      const int i = clips.first[size_t(mo.clip)] + mo.start + f;
      for (int k = 0; k < 72; ++k) mo.seq[size_t(f)].pose[k] = data.poses[size_t(i) * 72 + size_t(k)];
      // Same pelvis path as the dataset's (made for the mean shape).
      for (int c = 0; c < 3; ++c) mo.seq[size_t(f)].transl[c] = data.transl[size_t(i) * 3 + size_t(c)] + J0m[size_t(c)] - J0[size_t(c)];
    }
    return mo;
  }

  // The camera is placed to see five frames of the sequence.
  SubjectCamera place_camera(const std::vector<double>& beta, const std::vector<WorldPose>& seq, nn::Rng& rng) const {
    SubjectCamera cam;
    const int n = int(seq.size());
    std::vector<float> wj;
    {
      nn::Tape<double> tp(size_t(1) << 20);
      tp.set_grad_enabled(false);
      const smpl::BodyLayer<double> dl(model);
      for (int f : {0, n / 4, n / 2, 3 * n / 4, n - 1}) {
        const WorldPose& m = seq[size_t(f)];
        const nn::Tensor<double> tr = tp.constant(nn::Shape{1, 3}, m.transl);
        const nn::Tensor<double> J =
            dl.joints45(tp, tp.constant(nn::Shape{1, model.B}, beta.data()), tp.constant(nn::Shape{1, 24, 3}, m.pose), &tr);
        wj.insert(wj.end(), J.data, J.data + smpl::kJoints45 * 3);
      }
      syn.sample_camera(wj, rng, &cam.K, cam.R, cam.C);
    }
    for (size_t f = 0; f < wj.size() / 135; ++f) {
      cam.px += wj[f * 135] / double(wj.size() / 135);
      cam.pz += wj[f * 135 + 2] / double(wj.size() / 135);
    }
    return cam;
  }

  // The calibration frame: a rest pose facing the camera, standing on the ground below
  // where the camera looks.
  WorldPose calibration_pose(const std::vector<double>& beta, const std::vector<double>& J0, int s, const SubjectCamera& cam) const {
    WorldPose cal{};
    (s % 2 == 0 ? t_pose : i_pose)(cal.pose + 3);
    const double yaw = std::atan2(cam.C[0] - cam.px, cam.C[2] - cam.pz);
    cal.pose[1] = yaw;
    const std::vector<double> vs = model.shaped_vertices(beta.data(), model.B);
    double min_y = 1e9;
    for (int v = 0; v < model.V; ++v) min_y = std::min(min_y, vs[size_t(v) * 3 + 1]);
    cal.transl[0] = cam.px - J0[0];
    cal.transl[1] = -min_y;
    cal.transl[2] = cam.pz - J0[2];
    return cal;
  }

  // The sequence's keypoint files (and video frames); returns the per-frame truth.
  json::Value write_frames(const std::string& sdir, const char* name, int s, const std::vector<double>& beta, const Motion& mo,
                           const SubjectCamera& cam, nn::Rng& rng) {
    const int n = int(mo.seq.size());
    json::Value frames = json::Value::array();
    for (int f = 0; f < n; ++f) {
      const Observation o = syn.observe_with_camera(mo.seq[size_t(f)], beta, cam.K, cam.R, cam.C, rng);
      char fn[32];
      std::snprintf(fn, sizeof fn, "/frames/%06d.json", f);
      write_coco_keypoints(sdir + fn, o.coco, o.bbox, 1.0f);
      if (opt.render_frames) {
        std::snprintf(fn, sizeof fn, "/images/%06d.png", f);
        video_frame(layer, o).save_png(sdir + fn);
      }
      json::Value ft = json::Value::object();
      ft.set("pose", numbers(o.pose, 72));
      ft.set("transl", numbers(o.transl, 3));
      ft.set("joints24", numbers(o.joints45.data(), 72));
      frames.push_back(ft);
      if (opt.contact_sheet && s < opt.first_subject + 4 && (f == 0 || f == n / 2)) {
        char label[64];
        std::snprintf(label, sizeof label, "%s %s f%d", name, data.clip_names[size_t(mo.clip)].c_str(), mo.start + f);
        tiles.push_back(picture(layer, o, 6, label));
      }
    }
    return frames;
  }

  // Writes subject_XX (s: its number) and adds its entry to `subjects`; returns its frame count.
  int write_subject_folder(int s, json::Value* subjects) {
    nn::Rng rng(opt.seed * 1000003ULL + uint64_t(s));
    char name[32];
    std::snprintf(name, sizeof name, "subject_%02d", s);
    const std::string sdir = dir + "/" + name;
    nn::make_dirs(sdir + "/frames");
    if (opt.render_frames) nn::make_dirs(sdir + "/images");
    const std::vector<double> beta = sample_shape(model, rng);
    const std::vector<double> J0 = model.shaped_joints(beta.data(), model.B);
    const Motion mo = sample_motion(J0, rng);
    const SubjectCamera cam = place_camera(beta, mo.seq, rng);
    write_camera(sdir + "/camera.json", cam.K);
    const Observation co = syn.observe_with_camera(calibration_pose(beta, J0, s, cam), beta, cam.K, cam.R, cam.C, rng);
    write_coco_keypoints(sdir + "/calibration.json", co.coco, co.bbox, 1.0f);
    const double h = smpl::body_height(model, beta.data(), model.B), w = smpl::body_weight(model, beta.data(), model.B);
    write_subject(sdir + "/subject.json", Subject{h + 0.01 * rng.normal(), w + 1.0 * rng.normal()});
    json::Value truth = json::Value::object();
    truth.set("beta", numbers(beta.data(), model.B));
    truth.set("height", h);
    truth.set("weight", w);
    truth.set("clip", data.clip_names[size_t(mo.clip)]);
    truth.set("start_frame", mo.start);
    truth.set("camera_R", numbers(cam.R, 9));
    truth.set("camera_C", numbers(cam.C, 3));
    json::Value ct = json::Value::object();
    ct.set("pose", numbers(co.pose, 72));
    ct.set("transl", numbers(co.transl, 3));
    ct.set("rest_pose", s % 2 == 0 ? "T" : "I");
    truth.set("calibration", ct);
    json::Value frames = write_frames(sdir, name, s, beta, mo, cam, rng);
    if (opt.contact_sheet && s < opt.first_subject + 4) tiles.push_back(picture(layer, co, 6, std::string(name) + " calibration"));
    truth.set("frames", frames);
    nn::write_file_atomic(sdir + "/truth.json", truth.dump() + "\n");
    json::Value sj = json::Value::object();
    sj.set("name", name);
    sj.set("clip", data.clip_names[size_t(mo.clip)]);
    sj.set("frames", int(mo.seq.size()));
    subjects->push_back(sj);
    return int(mo.seq.size());
  }
};

}  // namespace

BenchmarkSummary write_benchmark(const std::string& dir, const PoseDataset& data, const smpl::BodyModel& model,
                                 const BenchmarkOptions& opt) {
  if (opt.subjects < 1 || opt.frames < 1) throw std::invalid_argument("benchmark: need at least one subject and one frame");
  ClipIndex clips = index_clips(data, opt.split);
  nn::make_dirs(dir);
  BenchmarkWriter wr{dir, data, model, opt, std::move(clips), Synthesizer(model, opt.cameras, opt.noise), smpl::BodyLayer<float>(model),
                     {}};
  BenchmarkSummary sum;
  json::Value meta = json::Value::object();
  meta.set("seed", (unsigned long long)opt.seed);
  meta.set("split", split_name(opt.split));
  meta.set("frames_per_subject", opt.frames);
  meta.set("fps", data.fps);
  json::Value subjects = json::Value::array();
  nn::ProgressBar bar("benchmark", opt.subjects, "subjects");
  int done = 0;
  for (int s = opt.first_subject; s < opt.first_subject + opt.subjects; ++s) {
    sum.frames += wr.write_subject_folder(s, &subjects);
    ++sum.subjects;
    bar.update(++done);
  }
  bar.finish();
  meta.set("subjects", subjects);
  nn::write_file_atomic(dir + "/benchmark.json", meta.dump(2) + "\n");
  if (!wr.tiles.empty()) render::contact_sheet(wr.tiles, 6, render::Color{255, 255, 255}, 4).save_png(dir + "/contact_sheet.png");
  return sum;
}

}  // namespace phd
