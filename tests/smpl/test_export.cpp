// The motion exporters: BVH read back by the project's reader and compared with the body
// model's posed joints; the .glb taken apart by a small GLB parser (header, chunks,
// accessors), its mesh, weights and animation compared with the body model, and the
// exported skin re-skinned against the body layer's posed vertices.
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <map>
#include <numeric>
#include <stdexcept>
#include <string>
#include <vector>

#include <Eigen/Geometry>

#include "nn/io/io.h"
#include "nn/io/json.h"
#include "nn/io/npz.h"
#include "nn/rng.h"
#include "smpl/body_layer.h"
#include "smpl/body_model.h"
#include "smpl/export/bvh.h"
#include "smpl/export/gltf.h"
#include "smpl/export/smpl_npz.h"
#include "smpl/mocap/readers.h"
#include "smpl/rotation.h"

using smpl::kJoints;
using smpl::Mat3;
using smpl::Vec3;

namespace {

const std::string kDir = "build/test_export";

const smpl::BodyModel& model() {
  static const smpl::BodyModel m = smpl::BodyModel::load("weights/body/phd_neutral.npz");
  return m;
}

// N frames of a subject about 3 m in front of the camera, upright (root about half a turn
// about x), every joint turned by up to ~0.5 rad; frames in `skipped` are invalid and
// hold garbage that must not reach the files.
anim::Motion test_motion(int N, std::vector<int> skipped, uint64_t seed) {
  nn::Rng rng(seed);
  anim::Motion m;
  m.fps = 30;
  for (int b = 0; b < 10; ++b) m.beta.push_back(rng.normal());
  for (int i = 0; i < N; ++i) {
    std::array<double, 72> p;
    for (double& x : p) x = rng.normal() * 0.3;
    const Mat3 R0 = smpl::axis_angle_to_matrix(Vec3(M_PI, 0, 0)) * smpl::axis_angle_to_matrix(Vec3(p[0], p[1], p[2]));
    const Vec3 w = smpl::matrix_to_axis_angle(R0);
    for (int k = 0; k < 3; ++k) p[size_t(k)] = w(k);
    m.pose.push_back(p);
    m.pelvis.push_back({rng.normal() * 0.2, rng.normal() * 0.1, 3 + rng.normal() * 0.2});
    m.valid.push_back(std::find(skipped.begin(), skipped.end(), i) == skipped.end());
    if (!m.valid.back()) m.pose.back().fill(1e3), m.pelvis.back() = {NAN, NAN, NAN};
  }
  return m;
}

// The body layer's posed joints [N, 24, 3] or vertices [N, V, 3] (camera coordinates) of
// the motion's frames, frame by frame as given (invalid ones too).
std::vector<double> posed(const smpl::BodyModel& bm, const anim::Motion& m, bool vertices) {
  nn::Tape<double> tp;
  const int N = m.frames(), nb = int(m.beta.size());
  nn::Tensor<double> beta = tp.leaf(nn::Shape{1, nb}, false), pose = tp.leaf(nn::Shape{N, kJoints, 3}, false),
                     transl = tp.leaf(nn::Shape{N, 3}, false);
  std::copy(m.beta.begin(), m.beta.end(), beta.data);
  const std::vector<double> J = bm.shaped_joints(m.beta.data(), nb);
  for (int i = 0; i < N; ++i) {
    std::copy(m.pose[size_t(i)].begin(), m.pose[size_t(i)].end(), pose.data + 72 * i);
    for (int k = 0; k < 3; ++k) transl.data[3 * i + k] = m.pelvis[size_t(i)][size_t(k)] - J[size_t(k)];  // pelvis = J0 + transl
  }
  const smpl::BodyLayer<double> layer(bm);
  const nn::Tensor<double> out = vertices ? layer.vertices(tp, beta, pose, &transl) : layer.joints24(tp, beta, pose, &transl);
  return std::vector<double>(out.data, out.data + out.numel());
}

// build/test_export/motion[_camera].EXT, and the options for that root frame.
std::string output_path(anim::RootFrame frame, const char* ext, anim::ExportOptions* options) {
  nn::make_dirs(kDir);
  options->frame = frame;
  return kDir + (frame == anim::RootFrame::World ? "/motion." : "/motion_camera.") + ext;
}

Vec3 row(const std::vector<double>& v, size_t i) { return Vec3(v[3 * i], v[3 * i + 1], v[3 * i + 2]); }

// ---- a small GLB reader ----------------------------------------------------------------

uint32_t u32(const std::string& s, size_t at) {
  uint32_t v = 0;
  for (int k = 3; k >= 0; --k) v = (v << 8) | uint8_t(s[at + size_t(k)]);
  return v;
}

struct Glb {
  json::Value doc;
  std::string json_text, bin;

  // Accessor a as doubles (count * components), with the alignment rules checked.
  std::vector<double> read(int a, int* width = nullptr) const {
    const json::Value& acc = doc.at("accessors")[size_t(a)];
    const json::Value& view = doc.at("bufferViews")[size_t(acc.at("bufferView").as_number())];
    static const std::map<std::string, int> widths = {{"SCALAR", 1}, {"VEC3", 3}, {"VEC4", 4}, {"MAT4", 16}};
    const int w = widths.at(acc.at("type").as_string()), ct = int(acc.at("componentType").as_number());
    const size_t size = ct == 5126 || ct == 5125 ? 4 : ct == 5123 ? 2 : 1;
    const size_t count = size_t(acc.at("count").as_number());
    const size_t view_offset = view.find("byteOffset") ? size_t(view.at("byteOffset").as_number()) : 0;
    const size_t offset = view_offset + (acc.find("byteOffset") ? size_t(acc.at("byteOffset").as_number()) : 0);
    CHECK(view_offset % 4 == 0);
    CHECK(offset % size == 0);
    REQUIRE(offset + count * w * size <= view_offset + size_t(view.at("byteLength").as_number()));
    REQUIRE(view_offset + size_t(view.at("byteLength").as_number()) <= bin.size());
    std::vector<double> out(count * size_t(w));
    for (size_t i = 0; i < out.size(); ++i) {
      const char* p = bin.data() + offset + i * size;
      if (ct == 5126) {
        float f;
        std::memcpy(&f, p, 4);
        out[i] = f;
      } else if (ct == 5125) {
        uint32_t u;
        std::memcpy(&u, p, 4);
        out[i] = u;
      } else if (ct == 5123) {
        uint16_t u;
        std::memcpy(&u, p, 2);
        out[i] = u;
      } else {
        out[i] = uint8_t(*p);
      }
    }
    if (width) *width = w;
    return out;
  }
};

Glb parse_glb(const std::string& s) {
  REQUIRE(s.size() >= 28);
  CHECK(s.compare(0, 4, "glTF") == 0);
  CHECK(u32(s, 4) == 2);
  CHECK(u32(s, 8) == s.size());
  const uint32_t jlen = u32(s, 12);
  CHECK(u32(s, 16) == 0x4E4F534A);
  CHECK(jlen % 4 == 0);
  REQUIRE(20 + jlen + 8 <= s.size());
  Glb g;
  g.json_text = s.substr(20, jlen);
  const uint32_t blen = u32(s, 20 + jlen);
  CHECK(u32(s, 24 + jlen) == 0x004E4942);
  CHECK(blen % 4 == 0);
  CHECK(28 + jlen + blen == s.size());
  g.bin = s.substr(28 + jlen, blen);
  g.doc = json::Value::parse(g.json_text, "glb");
  CHECK(g.doc.at("asset").at("version").as_string() == "2.0");
  REQUIRE(g.doc.at("buffers").size() == 1);
  const double bl = g.doc.at("buffers")[0].at("byteLength").as_number();
  CHECK(bl <= blen);
  CHECK(bl + 3 >= blen);
  return g;
}

int attribute(const Glb& g, const char* name) {
  return int(g.doc.at("meshes")[0].at("primitives")[0].at("attributes").at(name).as_number());
}

// The exported skin posed at frame k: each joint node's local transform from the
// animation (or its rest translation), chained through "children", then
// v' = sum_j w_j G_j IBM_j v.
std::vector<double> skin_frame(const Glb& g, int k) {
  const json::Value& nodes = g.doc.at("nodes");
  std::vector<Eigen::Affine3d> local(nodes.size(), Eigen::Affine3d::Identity());
  for (size_t n = 0; n < nodes.size(); ++n)
    if (const json::Value* t = nodes[n].find("translation"))
      local[n].translation() = Vec3((*t)[0].as_number(), (*t)[1].as_number(), (*t)[2].as_number());
  const json::Value& a = g.doc.at("animations")[0];
  for (const json::Value& c : a.at("channels").elements()) {
    const json::Value& s = a.at("samplers")[size_t(c.at("sampler").as_number())];
    const size_t node = size_t(c.at("target").at("node").as_number());
    const std::vector<double> v = g.read(int(s.at("output").as_number()));
    if (c.at("target").at("path").as_string() == "rotation")
      local[node].linear() = Eigen::Quaterniond(v[4 * k + 3], v[4 * k], v[4 * k + 1], v[4 * k + 2]).normalized().toRotationMatrix();
    else
      local[node].translation() = row(v, size_t(k));
  }
  std::vector<Eigen::Affine3d> global(local);
  for (size_t n = 0; n < nodes.size(); ++n)  // parents come before children in our file
    if (const json::Value* ch = nodes[n].find("children"))
      for (const json::Value& c : ch->elements()) {
        REQUIRE(size_t(c.as_number()) > n);
        global[size_t(c.as_number())] = global[n] * local[size_t(c.as_number())];
      }
  const json::Value& skin = g.doc.at("skins")[0];
  const std::vector<double> ibm = g.read(int(skin.at("inverseBindMatrices").as_number()));
  std::vector<Eigen::Matrix4d> M;
  for (size_t j = 0; j < skin.at("joints").size(); ++j)
    M.push_back(global[size_t(skin.at("joints")[j].as_number())].matrix() * Eigen::Map<const Eigen::Matrix4d>(ibm.data() + 16 * j));
  const std::vector<double> X = g.read(attribute(g, "POSITION")), J = g.read(attribute(g, "JOINTS_0")),
                            W = g.read(attribute(g, "WEIGHTS_0"));
  std::vector<double> out(X.size());
  for (size_t v = 0; v < X.size() / 3; ++v) {
    Eigen::Matrix4d A = Eigen::Matrix4d::Zero();
    for (size_t q = 0; q < 4; ++q) A += W[4 * v + q] * M[size_t(J[4 * v + q])];
    const Vec3 y = (A * row(X, v).homogeneous()).head<3>();
    for (int c = 0; c < 3; ++c) out[3 * v + size_t(c)] = y(c);
  }
  return out;
}

}  // namespace

TEST_CASE("euler_zyx inverts euler_to_matrix ZYX and unwraps towards the previous frame", "[export]") {
  nn::Rng rng(3);
  for (int t = 0; t < 200; ++t) {
    const Mat3 R = smpl::axis_angle_to_matrix(Vec3(rng.normal(), rng.normal(), rng.normal()) * 1.5);
    const Vec3 e = anim::euler_zyx(R);
    const double a[3] = {e(0), e(1), e(2)};
    CHECK((smpl::euler_to_matrix(a, "ZYX") - R).norm() < 1e-12);
  }
  for (double b : {M_PI / 2, -M_PI / 2}) {  // gimbal lock
    const double a[3] = {0.3, b, -0.2};
    const Vec3 e = anim::euler_zyx(smpl::euler_to_matrix(a, "ZYX"));
    const double back[3] = {e(0), e(1), e(2)};
    CHECK((smpl::euler_to_matrix(back, "ZYX") - smpl::euler_to_matrix(a, "ZYX")).norm() < 1e-9);
  }
  // Across +-180 degrees the angle keeps growing instead of jumping by a full turn.
  const Vec3 prev(M_PI - 0.01, 0.2, -0.1);
  const double next[3] = {M_PI + 0.01, 0.2, -0.1};
  const Vec3 e = anim::euler_zyx(smpl::euler_to_matrix(next, "ZYX"), &prev);
  CHECK(e(0) == Approx(M_PI + 0.01).margin(1e-12));
  CHECK(e(1) == Approx(0.2).margin(1e-12));
  CHECK(e(2) == Approx(-0.1).margin(1e-12));
}

TEST_CASE("BVH export reads back through read_bvh to the body model's posed joints", "[export]") {
  const smpl::BodyModel& bm = model();
  const anim::Motion m = test_motion(6, {0, 3}, 11);  // a leading and an inner skipped frame
  const std::vector<double> ref = posed(bm, m, false);
  const std::vector<int> held = anim::held_frames(m);
  CHECK(held == std::vector<int>{1, 1, 2, 2, 4, 5});
  const std::vector<double> J = bm.shaped_joints(m.beta.data(), int(m.beta.size()));
  for (anim::RootFrame frame : {anim::RootFrame::World, anim::RootFrame::Camera}) {
    anim::ExportOptions opt;
    const std::string path = output_path(frame, "bvh", &opt);
    const Mat3 C = anim::output_axes(frame);
    anim::write_bvh(path, bm, m, opt);
    const mocap::Clip clip = mocap::read_bvh(path);  // centimetres, the reader's default scale
    REQUIRE(clip.frames == m.frames());
    CHECK(clip.fps == 30);
    CHECK(clip.joint_count() == kJoints + 5);  // + the End Sites of the feet, head and hands
    double worst = 0, worst_rot = 0;
    for (int i = 0; i < m.frames(); ++i) {
      std::vector<Mat3> G;
      std::vector<Vec3> P;
      clip.pose(i, &G, &P);
      const std::array<double, 72>& p = m.pose[size_t(held[size_t(i)])];
      std::vector<Mat3> Gref(kJoints);
      for (int j = 0; j < kJoints; ++j) {
        const int b = clip.find(anim::kSmplJointNames[j]);
        REQUIRE(b >= 0);
        const int q = smpl::kParents[j];
        const Mat3 R = smpl::axis_angle_to_matrix(Vec3(p[3 * j], p[3 * j + 1], p[3 * j + 2]));
        Gref[size_t(j)] = q < 0 ? Mat3(C * R) : Mat3(Gref[size_t(q)] * R);
        worst = std::max(worst, (P[size_t(b)] - C * row(ref, size_t(held[size_t(i)]) * kJoints + size_t(j))).norm());
        worst_rot = std::max(worst_rot, (G[size_t(b)] - Gref[size_t(j)]).norm());
        if (i == 0 && q >= 0) {
          CHECK(clip.joints[size_t(b)].parent == clip.find(anim::kSmplJointNames[q]));
          CHECK((clip.joints[size_t(b)].offset - (row(J, size_t(j)) - row(J, size_t(q)))).norm() < 1e-7);
        }
      }
    }
    INFO("worst joint error " << worst << " m, rotation " << worst_rot);
    CHECK(worst < 1e-6);
    CHECK(worst_rot < 1e-6);
  }
}

// The .npz read back as SMPL's own code would use it: the body model posed by poses, betas
// and trans (vertices = model + trans) lands on the motion's joints in the output frame.
TEST_CASE("SMPL-parameter .npz export poses the body model onto the motion's joints", "[export]") {
  const smpl::BodyModel& bm = model();
  const anim::Motion m = test_motion(5, {0, 3}, 17);
  const std::vector<double> ref = posed(bm, m, false);
  const std::vector<int> held = anim::held_frames(m);
  const int F = m.frames();
  for (anim::RootFrame frame : {anim::RootFrame::World, anim::RootFrame::Camera}) {
    anim::ExportOptions opt;
    const std::string path = output_path(frame, "npz", &opt);
    anim::write_smpl_npz(path, bm, m, opt);
    const npz::NpzFile f = npz::NpzFile::load(path);
    CHECK(f.keys() == std::vector<std::string>{"poses", "trans", "betas", "mocap_framerate", "valid"});
    CHECK(f.at("poses").shape == std::vector<int64_t>{F, 72});
    CHECK(f.at("trans").shape == std::vector<int64_t>{F, 3});
    CHECK(f.at("betas").to_f64() == m.beta);
    CHECK(f.at("mocap_framerate").shape.empty());
    CHECK(f.at("mocap_framerate").to_f64() == std::vector<double>{30});
    CHECK(f.at("valid").dtype == npz::DType::b1);
    CHECK(f.at("valid").to_f64() == std::vector<double>{0, 1, 1, 0, 1});
    const std::vector<double> poses = f.at("poses").to_f64(), trans = f.at("trans").to_f64();
    nn::Tape<double> tp;
    nn::Tensor<double> beta = tp.leaf(nn::Shape{1, int(m.beta.size())}, false), pose = tp.leaf(nn::Shape{F, kJoints, 3}, false),
                       transl = tp.leaf(nn::Shape{F, 3}, false);
    std::copy(m.beta.begin(), m.beta.end(), beta.data);
    std::copy(poses.begin(), poses.end(), pose.data);
    std::copy(trans.begin(), trans.end(), transl.data);
    const nn::Tensor<double> J = smpl::BodyLayer<double>(bm).joints24(tp, beta, pose, &transl);
    const Mat3 C = anim::output_axes(frame);
    double worst = 0;
    for (int i = 0; i < F; ++i) {
      for (int j = 0; j < kJoints; ++j) {
        const Vec3 want = C * row(ref, size_t(held[size_t(i)]) * kJoints + size_t(j));
        worst = std::max(worst, (row(std::vector<double>(J.data, J.data + J.numel()), size_t(i) * kJoints + size_t(j)) - want).norm());
      }
      for (int k = 3; k < 72; ++k) CHECK(poses[size_t(72 * i + k)] == m.pose[size_t(held[size_t(i)])][size_t(k)]);
    }
    INFO("worst joint error " << worst << " m");
    CHECK(worst < 1e-9);
  }
  anim::Motion none = test_motion(2, {0, 1}, 17);
  CHECK_THROWS_WITH(anim::smpl_npz_bytes(bm, none, {}, "x.npz"), "x.npz: cannot export the motion: no valid frame");
}

TEST_CASE("GLB export: chunks, mesh, skin and animation match the body model; re-skinning reproduces the body layer", "[export]") {
  const smpl::BodyModel& bm = model();
  const anim::Motion m = test_motion(4, {2}, 12);
  const int nb = int(m.beta.size());
  const smpl::Camera K{1400, 1450, 950, 530, 1920, 1080};
  for (anim::RootFrame frame : {anim::RootFrame::World, anim::RootFrame::Camera}) {
    anim::ExportOptions opt;
    const std::string path = output_path(frame, "glb", &opt);
    const Mat3 C = anim::output_axes(frame);
    anim::write_glb(path, bm, m, opt, &K);
    const Glb g = parse_glb(nn::read_file(path));
    CHECK(g.json_text.find("e+") == std::string::npos);  // integers in plain digits

    // Mesh: the rest mesh of beta, min/max exact, unit normals, the model's faces.
    int w = 0;
    const std::vector<double> X = g.read(attribute(g, "POSITION"), &w), rest = bm.shaped_vertices(m.beta.data(), nb);
    REQUIRE(X.size() == rest.size());
    double dx = 0;
    for (size_t i = 0; i < X.size(); ++i) dx = std::max(dx, std::fabs(X[i] - rest[i]));
    CHECK(dx < 1e-6);
    const json::Value& pacc = g.doc.at("accessors")[size_t(attribute(g, "POSITION"))];
    for (int c = 0; c < 3; ++c) {
      double lo = INFINITY, hi = -INFINITY;
      for (size_t i = size_t(c); i < X.size(); i += 3) lo = std::min(lo, X[i]), hi = std::max(hi, X[i]);
      CHECK(pacc.at("min")[size_t(c)].as_number() == lo);
      CHECK(pacc.at("max")[size_t(c)].as_number() == hi);
    }
    const std::vector<double> N = g.read(attribute(g, "NORMAL"));
    double worst_unit = 0, outward = 0;
    for (size_t v = 0; v < N.size() / 3; ++v) {
      worst_unit = std::max(worst_unit, std::fabs(row(N, v).norm() - 1));
      outward += row(N, v).dot(row(X, v) - Vec3(0, row(X, v).y(), 0));  // from the body's vertical axis outwards, mostly
    }
    CHECK(worst_unit < 1e-6);
    CHECK(outward > 0);
    const json::Value& prim = g.doc.at("meshes")[0].at("primitives")[0];
    const std::vector<double> idx = g.read(int(prim.at("indices").as_number()));
    REQUIRE(idx.size() == bm.faces.size());
    CHECK(std::equal(idx.begin(), idx.end(), bm.faces.begin()));

    // Skin: 24 joints named as SMPL's, IBMs = translation(-J), 4 weights summing to 1 that
    // are the model's 4 largest renormalised.
    const json::Value& skin = g.doc.at("skins")[0];
    REQUIRE(skin.at("joints").size() == size_t(kJoints));
    const std::vector<double> J = bm.shaped_joints(m.beta.data(), nb);
    const std::vector<double> ibm = g.read(int(skin.at("inverseBindMatrices").as_number()));
    for (int j = 0; j < kJoints; ++j) {
      const size_t node = size_t(skin.at("joints")[size_t(j)].as_number());
      CHECK(g.doc.at("nodes")[node].at("name").as_string() == anim::kSmplJointNames[j]);
      Eigen::Matrix4d expect = Eigen::Matrix4d::Identity();
      expect.block<3, 1>(0, 3) = -row(J, size_t(j));
      CHECK((Eigen::Map<const Eigen::Matrix4d>(ibm.data() + 16 * j) - expect).norm() < 1e-6);
    }
    const std::vector<double> JI = g.read(attribute(g, "JOINTS_0")), W = g.read(attribute(g, "WEIGHTS_0"));
    smpl::BodyModel truncated = bm;  // the model with the file's weights, for the re-skinning check
    std::fill(truncated.weights.begin(), truncated.weights.end(), 0.0);
    double worst_sum = 0, worst_w = 0;
    for (int v = 0; v < bm.V; ++v) {
      double s = 0;
      for (int q = 0; q < 4; ++q) {
        s += W[4 * size_t(v) + size_t(q)];
        truncated.weights[size_t(v) * kJoints + size_t(JI[4 * size_t(v) + size_t(q)])] += W[4 * size_t(v) + size_t(q)];
      }
      worst_sum = std::max(worst_sum, std::fabs(s - 1));
      // The model's 4 largest (ties: the lower joint first), renormalised.
      const double* mw = bm.weights.data() + size_t(v) * kJoints;
      std::vector<int> order(kJoints);
      std::iota(order.begin(), order.end(), 0);
      std::stable_sort(order.begin(), order.end(), [&](int x, int y) { return mw[x] > mw[y]; });
      const double top = mw[order[0]] + mw[order[1]] + mw[order[2]] + mw[order[3]];
      for (int r = 0; r < kJoints; ++r) {
        const int j = order[size_t(r)];
        const double expect = r < 4 ? mw[j] / top : 0;
        worst_w = std::max(worst_w, std::fabs(truncated.weights[size_t(v) * kJoints + size_t(j)] - expect));
      }
    }
    CHECK(worst_sum < 1e-6);
    CHECK(worst_w < 1e-6);

    // Animation: per-joint quaternions equal the pose's rotations (root in the output
    // axes), the translation track the pelvis, times i / fps.
    const json::Value& a = g.doc.at("animations")[0];
    REQUIRE(a.at("channels").size() == size_t(kJoints) + 1);
    const std::vector<int> held = anim::held_frames(m);
    const std::vector<double> time = g.read(int(a.at("samplers")[0].at("input").as_number()));
    REQUIRE(time.size() == size_t(m.frames()));
    for (int i = 0; i < m.frames(); ++i) CHECK(time[size_t(i)] == Approx(i / 30.0).margin(1e-6));
    for (const json::Value& c : a.at("channels").elements()) {
      const int j = int(c.at("target").at("node").as_number()) - 1;
      const std::vector<double> v = g.read(int(a.at("samplers")[size_t(c.at("sampler").as_number())].at("output").as_number()));
      for (int i = 0; i < m.frames(); ++i) {
        const std::array<double, 72>& p = m.pose[size_t(held[size_t(i)])];
        if (c.at("target").at("path").as_string() == "translation") {
          REQUIRE(j == 0);
          const std::array<double, 3>& t = m.pelvis[size_t(held[size_t(i)])];
          CHECK((row(v, size_t(i)) - C * Vec3(t[0], t[1], t[2])).norm() < 1e-6);
          continue;
        }
        Mat3 R = smpl::axis_angle_to_matrix(Vec3(p[3 * j], p[3 * j + 1], p[3 * j + 2]));
        if (j == 0) R = C * R;
        const Eigen::Quaterniond q(R);
        const Eigen::Vector4d e(q.x(), q.y(), q.z(), q.w()),
            got(v[4 * size_t(i)], v[4 * size_t(i) + 1], v[4 * size_t(i) + 2], v[4 * size_t(i) + 3]);
        CHECK(std::min((got - e).norm(), (got + e).norm()) < 1e-6);  // up to sign
      }
    }

    // The strong test: skinning the file's rest mesh with the file's skeleton and
    // animation reproduces the body layer (with the file's 4 weights) at every frame.
    const std::vector<double> ref = posed(truncated, m, true), full = posed(bm, m, true);
    const size_t V = size_t(bm.V);
    double worst = 0, truncation = 0;
    for (int i = 0; i < m.frames(); ++i) {
      const std::vector<double> got = skin_frame(g, i);
      const size_t src = size_t(held[size_t(i)]);
      for (size_t v = 0; v < V; ++v) {
        worst = std::max(worst, (row(got, v) - C * row(ref, src * V + v)).norm());
        truncation = std::max(truncation, (row(ref, src * V + v) - row(full, src * V + v)).norm());
      }
    }
    INFO("re-skinning error " << worst << " m; the 4-weight truncation moves vertices by up to " << truncation << " m");
    CHECK(worst < 1e-5);
    CHECK(truncation < 0.02);

    // The camera: yfov from fy and the image height, in the output frame.
    const json::Value& cam = g.doc.at("cameras")[0].at("perspective");
    CHECK(cam.at("yfov").as_number() == Approx(2 * std::atan(540.0 / 1450)));
    CHECK(cam.at("aspectRatio").as_number() == Approx(1920.0 / 1080));
    const json::Value& cnode = g.doc.at("nodes")[g.doc.at("nodes").size() - 1];
    CHECK(cnode.at("camera").as_number() == 0);
    CHECK((cnode.find("rotation") != nullptr) == (frame == anim::RootFrame::Camera));
  }
}

TEST_CASE("exporters name the file in their errors", "[export]") {
  const smpl::BodyModel& bm = model();
  anim::Motion m = test_motion(2, {0, 1}, 13);
  CHECK_THROWS_WITH(anim::write_bvh(kDir + "/none.bvh", bm, m), kDir + "/none.bvh: cannot export the motion: no valid frame");
  CHECK_THROWS_WITH(anim::write_glb(kDir + "/none.glb", bm, m), Catch::Contains("none.glb: cannot export the motion: no valid frame"));
  m = test_motion(2, {}, 13);
  m.pelvis.pop_back();
  CHECK_THROWS_WITH(anim::write_bvh(kDir + "/x.bvh", bm, m), Catch::Contains("2 poses but 1 pelvis positions"));
  m = test_motion(2, {}, 13);
  m.beta.resize(size_t(bm.B) + 1);
  CHECK_THROWS_WITH(anim::write_glb(kDir + "/x.glb", bm, m), Catch::Contains("beta has"));
  m = test_motion(2, {}, 13);
  CHECK_THROWS_AS(anim::write_glb(kDir + "/no/such/dir/x.glb", bm, m), nn::IoError);
  CHECK_THROWS_WITH(anim::write_bvh(kDir + "/no/such/dir/x.bvh", bm, m), Catch::Contains(kDir + "/no/such/dir/x.bvh"));
}

// The last line of defence: a finite motion whose numbers overflow on the way out (a pelvis
// of 1e308 m is inf in centimetres and as a float) is refused, naming the file and the
// part, and nothing is written.
TEST_CASE("exporters refuse numbers that are not finite in the file, writing nothing", "[export]") {
  const smpl::BodyModel& bm = model();
  nn::make_dirs(kDir);
  anim::Motion m = test_motion(2, {}, 13);
  m.pelvis[1][2] = 1e308;
  for (const char* f : {"/huge.bvh", "/huge.glb"}) std::remove((kDir + f).c_str());
  CHECK_THROWS_WITH(anim::write_bvh(kDir + "/huge.bvh", bm, m),
                    Catch::Contains("huge.bvh: cannot export the motion: frame 1's pelvis position is not finite"));
  CHECK_THROWS_WITH(anim::write_glb(kDir + "/huge.glb", bm, m),
                    Catch::Contains("huge.glb: cannot export the motion: the pelvis positions"));
  m.pelvis[1][2] = 1e12;  // finite in centimetres, but no sensible size: no 300-digit numbers either
  CHECK_THROWS_WITH(anim::bvh_text(bm, m, {}, "x.bvh"), Catch::Contains("frame 1's pelvis position is beyond 1e9"));
  CHECK_FALSE(nn::file_exists(kDir + "/huge.bvh"));
  CHECK_FALSE(nn::file_exists(kDir + "/huge.glb"));
  m = test_motion(2, {}, 13);
  m.beta[0] = 1e300;  // the rest mesh and skeleton overflow
  CHECK_THROWS_WITH(anim::bvh_text(bm, m, {}, "x.bvh"), Catch::Contains("x.bvh: cannot export the motion: the rest joint"));
  CHECK_THROWS_WITH(anim::glb_bytes(bm, m, {}, nullptr, "x.glb"), Catch::Contains("x.glb: cannot export the motion"));
}
