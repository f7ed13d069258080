// Retargeting: rest poses map to rest poses, mirroring twice is the identity, the two
// CMU formats agree after retargeting (real data; skipped without ../shared), the pose
// dataset file round-trips, and benchmark folders are deterministic.
#include <catch2/catch.hpp>

#include <cmath>
#include <cstdio>
#include <functional>

#include "eval/benchmark_writer.h"
#include "nn/io/io.h"
#include "phd/train/motion_data.h"
#include "smpl/mocap/readers.h"
#include "smpl/mocap/retarget.h"
#include "smpl/rotation.h"
#include "tests/test_util.h"

using namespace smpl;

namespace {
const BodyModel& model() {
  static const BodyModel m = BodyModel::load("weights/body/phd_neutral.npz");
  return m;
}

// A two-frame BVH of the SMPL skeleton itself, with the model's rest joints as offsets
// (centimetres): frame 0 the rest pose, frame 1 with the left knee bent 60 degrees
// about X. Joints are written depth-first, so their channels follow that order.
std::string smpl_bvh(const BodyModel& m, std::vector<int>* order) {
  std::vector<std::vector<int>> ch(kJoints);
  for (int j = 1; j < kJoints; ++j) ch[size_t(kParents[j])].push_back(j);
  std::string s = "HIERARCHY\n";
  std::function<void(int, int)> emit = [&](int j, int depth) {
    const std::string pad(size_t(depth), ' ');
    double off[3];
    for (int c = 0; c < 3; ++c)
      off[c] = 100 * (m.J_template[size_t(j) * 3 + size_t(c)] - (j ? m.J_template[size_t(kParents[j]) * 3 + size_t(c)] : 0));
    char buf[256];
    std::snprintf(buf, sizeof buf, "%s%s %s\n%s{\n%s OFFSET %.9f %.9f %.9f\n%s CHANNELS %s\n", pad.c_str(), j ? "JOINT" : "ROOT",
                  kJointNames[j], pad.c_str(), pad.c_str(), off[0], off[1], off[2], pad.c_str(),
                  j ? "3 Zrotation Xrotation Yrotation" : "6 Xposition Yposition Zposition Zrotation Xrotation Yrotation");
    s += buf;
    order->push_back(j);
    for (int c : ch[size_t(j)]) emit(c, depth + 1);
    if (ch[size_t(j)].empty()) s += pad + " End Site\n" + pad + " {\n" + pad + "  OFFSET 0 5 0\n" + pad + " }\n";
    s += pad + "}\n";
  };
  emit(0, 0);
  s += "MOTION\nFrames: 2\nFrame Time: 0.0333333\n";
  for (int f = 0; f < 2; ++f) {
    std::string line;
    for (int j : *order)
      for (int k = 0; k < (j ? 3 : 6); ++k) {
        double v = 0;
        if (j == 0 && k == 1) v = 95;
        if (f == 1 && j == 4 && k == 1) v = 60;  // Xrotation of left_knee
        line += (line.empty() ? "" : " ") + std::to_string(v);
      }
    s += line + "\n";
  }
  return s;
}

JointMap identity_map() {
  JointMap m;
  m.name = "the SMPL skeleton";
  for (const char* n : kJointNames) m.sources.push_back({n});
  return m;
}
}  // namespace

TEST_CASE("a source rest pose retargets to the model's rest pose", "[retarget]") {
  nn::make_dirs("build/test_retarget");
  std::vector<int> order;
  nn::write_file_atomic("build/test_retarget/rest.bvh", smpl_bvh(model(), &order));
  const mocap::Clip clip = mocap::read_bvh("build/test_retarget/rest.bvh");
  const JointMap map = identity_map();
  std::vector<double> beta(size_t(model().B), 0.0);
  const Motion m = retarget(clip, map, model(), beta.data(), model().B);
  REQUIRE(m.frames == 2);
  // Frame 0 (the rest pose): every relative rotation is the identity.
  double worst = 0;
  for (int j = 1; j < kJoints; ++j) worst = std::max(worst, Vec3(&m.pose[size_t(j) * 3]).norm());
  CHECK(worst < 1e-9);
  // Frame 1: the left knee bends by 60 degrees and nothing else moves.
  const Vec3 knee(&m.pose[72 + 4 * 3]);
  CHECK(knee.norm() * 180 / M_PI == Approx(60).margin(1e-6));
  CHECK(knee.x() > 0);
  for (int j = 1; j < kJoints; ++j)
    if (j != 4) CHECK(Vec3(&m.pose[72 + size_t(j) * 3]).norm() < 1e-9);
  CHECK(m.scale == Approx(1.0).epsilon(1e-6));  // the same proportions
  // The pelvis stands where the source's does (95 cm up, then the clip is lifted so the
  // lowest foot joint matches: the same skeleton, so no lift).
  CHECK(m.transl[1] + model().J_template[1] == Approx(0.95 + model().J_template[1]).margin(1e-6));
}

TEST_CASE("mirroring a pose twice is the identity, once swaps sides", "[retarget]") {
  nn::Rng rng(1);
  double p[72], q[72], r[72];
  for (double& x : p) x = rng.normal() * 0.5;
  mirror_pose(p, q);
  mirror_pose(q, r);
  for (int k = 0; k < 72; ++k) CHECK(r[k] == p[k]);
  CHECK(q[3 * 16] == p[3 * 17]);  // left shoulder <- right shoulder
  CHECK(q[3 * 16 + 1] == -p[3 * 17 + 1]);
  // The mirrored pose's joints are the mirror image of the original's.
  Motion a, b;
  a.frames = b.frames = 1;
  a.pose.assign(p, p + 72);
  b.pose.assign(q, q + 72);
  a.transl = b.transl = {0, 0, 0};
  std::vector<double> beta(size_t(model().B), 0.0);
  const auto ja = motion_joints(model(), beta.data(), model().B, a, 0);
  const auto jb = motion_joints(model(), beta.data(), model().B, b, 0);
  double err = 0;
  for (int j = 0; j < kJoints; ++j) {
    const Vec3 m = ja[size_t(kMirrorJoints[j])];
    err = std::max(err, (Vec3(-m.x(), m.y(), m.z()) - jb[size_t(j)]).norm());
  }
  CHECK(err < 0.004);  // the template is symmetric to a few millimetres
}

TEST_CASE("BVH and ASF/AMC versions of the same clips agree after retargeting", "[retarget][shared]") {
  const std::string shared = testutil::shared_data();
  if (shared.empty()) {
    WARN("SKIPPED: ../shared/data is absent (the cross-format check needs the CMU clips)");
    return;
  }
  std::vector<double> beta(size_t(model().B), 0.0);
  for (const char* name : {"02_01", "03_01"}) {
    const std::string subj = std::string(name).substr(0, 2);
    const mocap::Clip bvh = mocap::read_bvh(shared + "/cmu/bvh/" + subj + "/" + name + ".bvh").resampled(30);
    const mocap::Clip amc = mocap::read_amc(mocap::read_asf(shared + "/cmu/asfamc/" + subj + "/" + subj + ".asf"),
                                            shared + "/cmu/asfamc/" + subj + "/" + name + ".amc")
                                .resampled(30);
    const Motion a = retarget(bvh, JointMap::detect(bvh), model(), beta.data(), model().B);
    const Motion b = retarget(amc, JointMap::detect(amc), model(), beta.data(), model().B);
    // The legs: hip, knee and ankle bones (the spine, neck and arm chains of the two
    // skeletons differ in structure; phd_data crosscheck prints every bone).
    // The two files may start a frame apart: the best offset in [-3, 3] is used.
    double best = 1e9;
    int frames = 0;
    for (int off = -3; off <= 3; ++off) {
      double sum = 0;
      int n = 0, used = 0;
      for (int f = 0; f < a.frames; ++f) {
        if (f + off < 0 || f + off >= b.frames) continue;
        ++used;
        const auto ja = motion_joints(model(), beta.data(), model().B, a, f);
        const auto jb = motion_joints(model(), beta.data(), model().B, b, f + off);
        for (int j : {4, 5, 7, 8, 18, 19}) {
          const Vec3 u = (ja[size_t(j)] - ja[size_t(kParents[j])]).normalized();
          const Vec3 v = (jb[size_t(j)] - jb[size_t(kParents[j])]).normalized();
          sum += std::atan2(u.cross(v).norm(), u.dot(v)) * 180 / M_PI;
          ++n;
        }
      }
      if (n && sum / n < best) {
        best = sum / n;
        frames = used;
      }
    }
    const double sum = best;
    const int n = 1;
    INFO(name << ": mean leg and upper-arm bone angle " << sum / n << " degrees over " << frames << " frames");
    CHECK(sum / n < 10.0);
  }
}

TEST_CASE("the pose dataset file round-trips", "[retarget][io]") {
  phd::PoseDataset d;
  d.fps = 30;
  d.clip_names = {"01_01", "16_01"};
  d.clip_subject = {1, 16};
  d.clip_split = {0, 1};
  for (int i = 0; i < 5; ++i) {
    d.clip.push_back(i < 3 ? 0 : 1);
    for (int k = 0; k < 72; ++k) d.poses.push_back(float(i * 100 + k));
    for (int k = 0; k < 3; ++k) d.transl.push_back(float(-k));
  }
  d.save("build/test_retarget/poses.npz");
  const phd::PoseDataset e = phd::PoseDataset::load("build/test_retarget/poses.npz");
  CHECK(e.poses == d.poses);
  CHECK(e.clip_names == d.clip_names);
  CHECK(e.frames_in_split(1) == 2);
  CHECK(phd::default_split("16_02") == 1);
  CHECK(phd::default_split("02_01") == 0);
  for (int k = 0; k < 3; ++k) CHECK(phd::split_index(phd::split_name(k)) == k);
  CHECK(std::string(phd::split_name(2)) == "heldout");
  CHECK(phd::split_index("test") == -1);
  CHECK_THROWS(phd::split_name(3));
}

TEST_CASE("benchmark folders are deterministic for a seed", "[retarget][synth]") {
  phd::PoseDataset d;
  d.clip_names = {"16_01"};
  d.clip_subject = {16};
  d.clip_split = {1};
  nn::Rng rng(3);
  for (int i = 0; i < 12; ++i) {
    d.clip.push_back(0);
    for (int k = 0; k < 72; ++k) d.poses.push_back(k < 3 ? 0.f : float(0.1 * rng.normal()));
    d.transl.insert(d.transl.end(), {0.f, 0.f, float(0.05 * i)});
  }
  phd::BenchmarkOptions o;
  o.subjects = 2;
  o.frames = 5;
  o.contact_sheet = false;
  phd::write_benchmark("build/test_retarget/b1", d, model(), o);
  phd::write_benchmark("build/test_retarget/b2", d, model(), o);
  for (const char* f : {"/subject_00/truth.json", "/subject_01/frames/000003.json", "/subject_01/calibration.json", "/benchmark.json"})
    CHECK(nn::read_file(std::string("build/test_retarget/b1") + f) == nn::read_file(std::string("build/test_retarget/b2") + f));
  o.seed = 2;
  phd::write_benchmark("build/test_retarget/b3", d, model(), o);
  CHECK(nn::read_file("build/test_retarget/b1/subject_00/truth.json") != nn::read_file("build/test_retarget/b3/subject_00/truth.json"));
  o.split = 2;  // the held-out motion kinds: this dataset has none
  CHECK_THROWS_WITH(phd::write_benchmark("build/test_retarget/b4", d, model(), o), Catch::Contains("no clip in the requested split"));
  d.clip_split = {2};
  phd::write_benchmark("build/test_retarget/b4", d, model(), o);
  CHECK(nn::read_file("build/test_retarget/b4/subject_00/truth.json") == nn::read_file("build/test_retarget/b3/subject_00/truth.json"));
  CHECK(nn::read_file("build/test_retarget/b4/benchmark.json").find("\"split\": \"heldout\"") != std::string::npos);
}

TEST_CASE("the iClone clips: the CC_Base joint map fits them, drops the prepended T-pose, and their duplicates are named", "[retarget]") {
  const JointMap m = JointMap::load("smpl/mocap/joint_maps/cc_base_bvh.json");
  CHECK(m.drop_first_frames == 1);
  CHECK(JointMap::load("smpl/mocap/joint_maps/cmu_daz_bvh.json").drop_first_frames == 0);
  CHECK(phd::canonical_clip_name("002_05") == "02_05");
  CHECK(phd::canonical_clip_name("02_05") == "02_05");
  CHECK(phd::canonical_clip_name("walk") == "walk");
  CHECK(phd::canonical_clip_name("a_05") == "a_05");
  CHECK(phd::default_split("006_15") == 2);
  CHECK(phd::default_split("005_16") == 2);
  CHECK(phd::default_split("005_15") == 0);
  // drop_first_frames on a two-frame clip: the second frame is left.
  mocap::Clip c;
  c.fps = 60;
  c.frames = 2;
  c.joints.resize(1);
  c.root_position = {mocap::Vec3(0, 0, 0), mocap::Vec3(1, 2, 3)};
  c.rotations = {mocap::Mat3::Identity(), 2 * mocap::Mat3::Identity()};
  const mocap::Clip d = drop_first_frames(c, 1);
  CHECK(d.frames == 1);
  CHECK(d.root_position[0] == mocap::Vec3(1, 2, 3));
  CHECK(d.rotations[0] == 2 * mocap::Mat3::Identity());
  CHECK(drop_first_frames(c, 5).frames == 0);
  const std::string shared = testutil::shared_data();
  if (shared.empty()) {
    WARN("SKIPPED: ../shared/data is absent (the iClone clip check needs the clips)");
    return;
  }
  const mocap::Clip raw = mocap::read_bvh(shared + "/cmu/iclone/006_15.bvh");
  const JointMap found = JointMap::detect(raw);
  CHECK(found.drop_first_frames == 1);
  CHECK(found.name.rfind("CMU clips retargeted to the Reallusion", 0) == 0);
  std::vector<double> beta(size_t(model().B), 0.0);
  const Motion mo = retarget(drop_first_frames(raw, 1).resampled(30), found, model(), beta.data(), model().B);
  CHECK(mo.frames == (raw.frames - 2) / 2 + 1);
  // A standing-height body: the head joint ~ 1.3-1.9 m above the lowest foot joint.
  const auto j = motion_joints(model(), beta.data(), model().B, mo, 0);
  CHECK(j[15].y() - std::min(j[10].y(), j[11].y()) > 1.2);
}
