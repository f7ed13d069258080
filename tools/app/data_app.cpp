// tools/app/data_app.cpp — phd_data's commands: the pose dataset, the BVH/AMC agreement check,
// benchmark sets, the demo and the GMM pose prior.
#include "tools/app/data_app.h"

#include <algorithm>
#include <climits>
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include <Eigen/SVD>

#include "eval/baselines/gmm.h"
#include "eval/benchmark_writer.h"
#include "nn/io/io.h"
#include "nn/io/staged.h"
#include "phd/train/motion_data.h"
#include "smpl/mocap/readers.h"
#include "smpl/mocap/retarget.h"
#include "smpl/rotation.h"
#include "tools/app/cli.h"

namespace app {

namespace {

const char* kModel = "weights/body/phd_neutral.npz";
constexpr long kMaxFrames = 1000000;  // frames per benchmark sequence

int cmd_poses(int argc, char** argv) {
  Cli cli("phd_data poses", "Retarget every clip under a folder onto the body model: the pose dataset.");
  cli.option("cmu", "../shared/data/cmu", "folder of BVH and/or ASF+AMC clips (searched recursively)")
      .option("fps", "30", "frame rate of the dataset")
      .option("body-model", kModel, "body model (.npz)")
      .option("out", "weights/data/cmu_poses.npz", "output file");
  if (cli.parse_or_help(argc, argv, 2)) return 0;
  phd::BuildOptions opt;
  opt.fps = cli.num("fps", 1, 1000);
  const std::string out = cli.output_path("out");
  const smpl::BodyModel model = smpl::BodyModel::load(cli.input_path("body-model"));
  opt.folder = cli.input_path("cmu");
  const phd::PoseDataset d = phd::build_pose_dataset(opt, model);
  nn::make_parent_dirs(out);
  d.save(out);
  int clips[3] = {0, 0, 0};
  for (int s : d.clip_split) ++clips[s];
  std::printf(
      "%s: %d frames at %g fps from %zu clips: train %d frames (%d clips), validation %d frames (%d clips), held-out motion kinds %d "
      "frames (%d clips)\n",
      out.c_str(), d.frames(), d.fps, d.clip_names.size(), d.frames_in_split(0), clips[0], d.frames_in_split(1), clips[1],
      d.frames_in_split(2), clips[2]);
  std::vector<int> count(d.clip_names.size(), 0);
  for (int c : d.clip) ++count[size_t(c)];
  for (size_t c = 0; c < d.clip_names.size(); ++c)
    std::printf("  %-8s %5d frames  %s\n", d.clip_names[c].c_str(), count[c],
                d.clip_split[c] == 0   ? "train"
                : d.clip_split[c] == 1 ? "validation"
                                       : "held-out");
  return 0;
}

// Bone-direction angles and joint errors between the BVH and the AMC version of a clip,
// both retargeted onto the mean shape at 30 fps.
struct Agreement {
  std::string clip;
  int offset = 0, frames = 0;
  double mean_deg = 0, p95_deg = 0, joint_mm = 0;
  double bone_deg[smpl::kJoints] = {0};  // mean angle of the bone ending at each joint
};

std::vector<smpl::Vec3> joints_at(const smpl::BodyModel& m, const smpl::Motion& mo, int f) {
  std::vector<double> beta(size_t(m.B), 0.0);
  return smpl::motion_joints(m, beta.data(), m.B, mo, f);
}

Agreement compare(const std::string& name, const smpl::BodyModel& model, const smpl::Motion& a, const smpl::Motion& b) {
  // Frame offset: the shift of b against a with the smallest mean bone angle.
  double per_bone[smpl::kJoints] = {0};
  auto angles = [&](int off, std::vector<double>* all) {
    double s = 0;
    int n = 0;
    for (int f = 0; f < a.frames; ++f) {
      const int g = f + off;
      if (g < 0 || g >= b.frames) continue;
      const auto ja = joints_at(model, a, f), jb = joints_at(model, b, g);
      for (int j = 1; j < smpl::kJoints; ++j) {
        const smpl::Vec3 u = (ja[size_t(j)] - ja[size_t(smpl::kParents[j])]).normalized();
        const smpl::Vec3 v = (jb[size_t(j)] - jb[size_t(smpl::kParents[j])]).normalized();
        const double ang = std::atan2(u.cross(v).norm(), u.dot(v)) * 180 / M_PI;
        s += ang;
        ++n;
        if (all) {
          all->push_back(ang);
          per_bone[j] += ang;
        }
      }
    }
    return n ? s / n : 1e9;
  };
  Agreement r;
  r.clip = name;
  double best = 1e18;
  for (int off = -12; off <= 12; ++off) {
    const double e = angles(off, nullptr);
    if (e < best) {
      best = e;
      r.offset = off;
    }
  }
  std::vector<double> all;
  r.mean_deg = angles(r.offset, &all);
  std::sort(all.begin(), all.end());
  r.p95_deg = all.empty() ? 0 : all[all.size() * 95 / 100];
  for (int j = 1; j < smpl::kJoints; ++j) r.bone_deg[j] = per_bone[j] / double(std::max<size_t>(1, all.size() / (smpl::kJoints - 1)));
  // Joint positions after one similarity alignment of the whole clip (Umeyama).
  std::vector<smpl::Vec3> A, B;
  for (int f = 0; f < a.frames; ++f) {
    const int g = f + r.offset;
    if (g < 0 || g >= b.frames) continue;
    const auto ja = joints_at(model, a, f), jb = joints_at(model, b, g);
    A.insert(A.end(), ja.begin(), ja.end());
    B.insert(B.end(), jb.begin(), jb.end());
  }
  r.frames = int(A.size() / smpl::kJoints);
  smpl::Vec3 ma = smpl::Vec3::Zero(), mb = smpl::Vec3::Zero();
  for (size_t i = 0; i < A.size(); ++i) {
    ma += A[i];
    mb += B[i];
  }
  ma /= double(A.size());
  mb /= double(B.size());
  smpl::Mat3 H = smpl::Mat3::Zero();
  double vb = 0;
  for (size_t i = 0; i < A.size(); ++i) {
    H += (A[i] - ma) * (B[i] - mb).transpose();
    vb += (B[i] - mb).squaredNorm();
  }
  Eigen::JacobiSVD<smpl::Mat3> svd(H, Eigen::ComputeFullU | Eigen::ComputeFullV);
  smpl::Mat3 D = smpl::Mat3::Identity();
  if ((svd.matrixU() * svd.matrixV().transpose()).determinant() < 0) D(2, 2) = -1;
  const smpl::Mat3 R = svd.matrixU() * D * svd.matrixV().transpose();  // B -> A
  const double s = (svd.singularValues().asDiagonal() * D).trace() / vb;
  double e = 0;
  for (size_t i = 0; i < A.size(); ++i) e += (A[i] - (ma + s * R * (B[i] - mb))).norm();
  r.joint_mm = 1e3 * e / double(A.size());
  return r;
}

// Clips another converter made of a trial the folder also has as ASF/AMC (iclone/002_05 and
// asfamc/02/02_05.amc): the new skeleton's joint map against the original.
void crosscheck_converted(const std::vector<phd::ClipFile>& files, const smpl::BodyModel& model, bool bones) {
  std::vector<double> beta(size_t(model.B), 0.0);
  for (const phd::ClipFile& f : files) {
    const std::string c = phd::canonical_clip_name(f.name);
    if (c == f.name || !f.asf.empty()) continue;
    for (const phd::ClipFile& g : files) {
      if (g.name != c || g.asf.empty()) continue;
      const mocap::Clip raw = mocap::read_bvh(f.path);
      const smpl::JointMap map = smpl::JointMap::detect(raw);
      const mocap::Clip bvh = smpl::drop_first_frames(raw, map.drop_first_frames).resampled(30);
      const mocap::Clip amc = mocap::read_amc(mocap::read_asf(g.asf), g.path).resampled(30);
      const smpl::Motion a = smpl::retarget(bvh, map, model, beta.data(), model.B);
      const smpl::Motion b = smpl::retarget(amc, smpl::JointMap::detect(amc), model, beta.data(), model.B);
      const Agreement r = compare(f.name, model, a, b);
      std::printf("%-8s %7d %7d %10.2f %10.2f %12.1f  (%s against %s)\n", r.clip.c_str(), r.frames, r.offset, r.mean_deg, r.p95_deg,
                  r.joint_mm, map.name.substr(0, map.name.find(' ')).c_str(), g.name.c_str());
      if (bones)
        for (int j = 1; j < smpl::kJoints; ++j) std::printf("    bone to %-15s %6.2f deg\n", smpl::kJointNames[j], r.bone_deg[j]);
    }
  }
}

int cmd_crosscheck(int argc, char** argv) {
  Cli cli("phd_data crosscheck", "Retarget the clips that exist both as BVH and as ASF/AMC, and compare them.");
  cli.option("cmu", "../shared/data/cmu", "the CMU folder (bvh/ and asfamc/)").option("body-model", kModel, "body model (.npz)");
  cli.flag("bones", "also print the mean angle of every bone");
  cli.flag("raw", "also compare the source skeletons' own bones (before retargeting)");
  if (cli.parse_or_help(argc, argv, 2)) return 0;
  const smpl::BodyModel model = smpl::BodyModel::load(cli.input_path("body-model"));
  const std::vector<phd::ClipFile> files = phd::find_clips(cli.input_path("cmu"));
  std::vector<double> beta(size_t(model.B), 0.0);
  std::printf("%-8s %7s %7s %10s %10s %12s\n", "clip", "frames", "offset", "mean deg", "p95 deg", "joints mm");
  for (size_t i = 0; i + 1 < files.size(); ++i) {
    if (files[i].name != files[i + 1].name || !files[i].asf.empty() || files[i + 1].asf.empty()) continue;
    const mocap::Clip bvh = mocap::read_bvh(files[i].path).resampled(30);
    const mocap::Clip amc = mocap::read_amc(mocap::read_asf(files[i + 1].asf), files[i + 1].path).resampled(30);
    const smpl::Motion a = smpl::retarget(bvh, smpl::JointMap::detect(bvh), model, beta.data(), model.B);
    const smpl::Motion b = smpl::retarget(amc, smpl::JointMap::detect(amc), model, beta.data(), model.B);
    const Agreement r = compare(files[i].name, model, a, b);
    if (cli.on("raw")) {  // the same bones straight from the two source skeletons (no retargeting)
      const smpl::JointMap ma = smpl::JointMap::detect(bvh), mb = smpl::JointMap::detect(amc);
      double per[smpl::kJoints] = {0};
      int n = 0;
      for (int f = 0; f < std::min(bvh.frames, amc.frames - r.offset); ++f) {
        if (f + r.offset < 0) continue;
        const auto la = smpl::landmarks(bvh, ma, f), lb = smpl::landmarks(amc, mb, f + r.offset);
        for (int j = 1; j < smpl::kJoints; ++j) {
          const smpl::Vec3 u = (la[size_t(j)] - la[size_t(smpl::kParents[j])]).normalized();
          const smpl::Vec3 v = (lb[size_t(j)] - lb[size_t(smpl::kParents[j])]).normalized();
          per[j] += std::atan2(u.cross(v).norm(), u.dot(v)) * 180 / M_PI;
        }
        ++n;
      }
      for (int j = 1; j < smpl::kJoints; ++j)
        std::printf("    raw source bone to %-15s %6.2f deg\n", smpl::kJointNames[j], per[j] / std::max(n, 1));
    }
    std::printf("%-8s %7d %7d %10.2f %10.2f %12.1f\n", r.clip.c_str(), r.frames, r.offset, r.mean_deg, r.p95_deg, r.joint_mm);
    if (cli.on("bones"))
      for (int j = 1; j < smpl::kJoints; ++j) std::printf("    bone to %-15s %6.2f deg\n", smpl::kJointNames[j], r.bone_deg[j]);
  }
  crosscheck_converted(files, model, cli.on("bones"));
  return 0;
}

int cmd_benchmark(int argc, char** argv) {
  Cli cli("phd_data benchmark", "Write a benchmark folder: per subject a calibration frame and a sequence, with the truth.");
  cli.option("poses", "weights/data/cmu_poses.npz", "the pose dataset (phd_data poses)")
      .option("cmu", "", "instead of --poses: a folder of BVH / ASF+AMC clips, retargeted first (all of them count as the split)")
      .option("split", "val", "train, val or heldout (the motion kinds no training clip has: weights/README.md)")
      .option("subjects", "8", "number of subjects (shape, camera, clip)")
      .option("frames", "60", "frames per sequence")
      .option("seed", "1", "random seed")
      .option("body-model", kModel, "body model (.npz)")
      .option("out", "bench/cmu-val", "output folder")
      .option("roll-sigma", "3", "the cameras' roll about their axis, standard deviation in degrees (a tilted phone)");
  cli.flag("self-occlusion",
           "the detections hide the points the body hides (phd/data/synth.h DetectorNoise; the training's "
           "phd_train --self-occlusion)");
  if (cli.parse_or_help(argc, argv, 2)) return 0;
  phd::PoseDataset d;
  const std::string split_arg = cli.str("split");
  const int split = phd::split_index(split_arg);
  if (split < 0) throw UsageError("--split must be train, val or heldout, not \"" + split_arg + "\"");
  phd::BenchmarkOptions bo;
  bo.split = split;
  bo.subjects = int(cli.integer("subjects", 1, 10000));
  bo.frames = int(cli.integer("frames", 1, kMaxFrames));
  bo.seed = uint64_t(cli.integer("seed", 0, LONG_MAX));
  bo.noise.self_occlusion = cli.on("self-occlusion");
  bo.cameras.roll_sigma_deg = cli.num("roll-sigma", 0, 90);
  nn::StagedFolder out(cli.output_path("out"));
  const smpl::BodyModel model = smpl::BodyModel::load(cli.input_path("body-model"));
  if (!cli.str("cmu").empty()) {
    phd::BuildOptions opt;
    opt.folder = cli.input_path("cmu");
    d = phd::build_pose_dataset(opt, model);
    std::fill(d.clip_split.begin(), d.clip_split.end(), split);
  } else {
    d = phd::PoseDataset::load(cli.input_path("poses"));
  }
  const phd::BenchmarkSummary s = phd::write_benchmark(out.path(), d, model, bo);
  out.commit();
  std::printf("%s: %d subjects, %d frames in all (%s split, seed %llu)\n", out.target().c_str(), s.subjects, s.frames,
              cli.str("split").c_str(), (unsigned long long)bo.seed);
  return 0;
}

int cmd_demo(int argc, char** argv) {
  Cli cli("phd_data demo",
          "Write the demo phd_fit runs by default: one subject of the validation split, filmed close by a "
          "half-resolution phone camera, with rendered video frames (subject_XX/images) besides the benchmark files.");
  cli.option("poses", "weights/data/cmu_poses.npz", "the pose dataset (phd_data poses)")
      .option("frames", "48", "frames of the sequence")
      .option("seed", "7", "random seed")
      .option("subject", "0", "which subject of the seed's set")
      .option("body-model", kModel, "body model (.npz)")
      .option("out", "examples/demo", "output folder");
  if (cli.parse_or_help(argc, argv, 2)) return 0;
  phd::BenchmarkOptions bo;
  bo.split = 1;
  bo.subjects = 1;
  bo.first_subject = int(cli.integer("subject", 0, 10000));
  bo.frames = int(cli.integer("frames", 1, kMaxFrames));
  bo.seed = uint64_t(cli.integer("seed", 0, LONG_MAX));
  nn::StagedFolder out(cli.output_path("out"));
  const smpl::BodyModel model = smpl::BodyModel::load(cli.input_path("body-model"));
  const phd::PoseDataset d = phd::PoseDataset::load(cli.input_path("poses"));
  bo.contact_sheet = false;
  bo.render_frames = true;
  bo.cameras.distance_min = 2.5;
  bo.cameras.distance_max = 3.5;
  bo.cameras.image_scale = 0.5;
  const phd::BenchmarkSummary s = phd::write_benchmark(out.path(), d, model, bo);
  out.commit();
  std::printf("%s: %d frames with video frames (seed %llu)\n", out.target().c_str(), s.frames, (unsigned long long)bo.seed);
  return 0;
}

// The SMPLify-style pose prior (eval/baselines/gmm.h): a Gaussian mixture over theta (the 69
// axis-angle values of joints 1..23) fitted by EM on the training split only, optionally
// with the left/right mirror image of every training pose.
int cmd_gmm(int argc, char** argv) {
  Cli cli("phd_data gmm", "Fit the SMPLify-style Gaussian-mixture pose prior on the training poses of the pose dataset.");
  cli.option("poses", "weights/data/cmu_poses.npz", "the pose dataset (phd_data poses)")
      .option("components", "8", "mixture components")
      .option("iterations", "100", "EM iterations")
      .option("kmeans-iterations", "10", "Lloyd steps after the k-means++ seeding")
      .option("ridge", "1e-4", "added to every covariance's diagonal")
      .option("mirror", "1", "1: add the left/right mirror image of every training pose")
      .option("seed", "1", "random seed of the seeding")
      .option("out", "weights/gmm_pose.npz", "output file");
  if (cli.parse_or_help(argc, argv, 2)) return 0;
  phd::GmmOptions opt;
  opt.components = int(cli.integer("components", 1, 1000));
  opt.iterations = int(cli.integer("iterations", 0, 1000000));
  opt.kmeans_iterations = int(cli.integer("kmeans-iterations", 0, 1000000));
  opt.ridge = cli.num("ridge", 0, 1e6);
  opt.seed = uint64_t(cli.integer("seed", 0, LONG_MAX));
  if (!(opt.ridge > 0)) throw UsageError("--ridge must be above 0");
  const bool mirror = cli.integer("mirror", 0, 1) != 0;
  const std::string out = cli.output_path("out");
  const phd::PoseDataset d = phd::PoseDataset::load(cli.input_path("poses"));
  auto thetas = [&](int split, bool with_mirror) {
    std::vector<double> X;
    for (int f : d.split_frames(split)) {
      double p[72], m[72];
      for (int k = 0; k < 72; ++k) p[k] = d.poses[size_t(f) * 72 + size_t(k)];
      X.insert(X.end(), p + 3, p + 72);
      if (with_mirror) {
        smpl::mirror_pose(p, m);
        X.insert(X.end(), m + 3, m + 72);
      }
    }
    return X;
  };
  const std::vector<double> train = thetas(0, mirror), val = thetas(1, false);
  const int n_train = int(train.size() / 69), n_val = int(val.size() / 69);
  if (n_train == 0) throw nn::IoError(cli.input_path("poses") + ": no training frames");
  std::printf("fitting %d components on %d training poses%s (69 values each), %d EM iterations\n", opt.components, n_train,
              mirror ? " (with mirror images)" : "", opt.iterations);
  const phd::Gmm g = phd::Gmm::fit(train, n_train, 69, opt, [&](int it, double ll) {
    if (it == 1 || it % 10 == 0 || it == opt.iterations) std::printf("  EM iteration %3d: mean log-likelihood %.3f\n", it, ll);
    std::fflush(stdout);
  });
  nn::make_parent_dirs(out);
  g.save(out);
  std::printf("%s: %d components; mean log-likelihood (nats per pose, 69 dims): train %.3f (%d poses), validation %.3f (%d poses)\n",
              out.c_str(), g.K, g.mean_log_likelihood(train, n_train), n_train, n_val ? g.mean_log_likelihood(val, n_val) : 0.0, n_val);
  std::printf("  weights:");
  for (double w : g.weights) std::printf(" %.3f", w);
  std::printf("\n");
  return 0;
}

}  // namespace

int data_main(int argc, char** argv) {
  return run_commands(
      "phd_data",
      {{"poses", cmd_poses}, {"crosscheck", cmd_crosscheck}, {"benchmark", cmd_benchmark}, {"demo", cmd_demo}, {"gmm", cmd_gmm}}, argc,
      argv);
}

}  // namespace app
