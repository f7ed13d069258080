// The body model: file loading, the three forward paths, skinning invariants, shape
// space properties, measurements and their gradients, rotations.
#include <catch2/catch.hpp>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <set>

#include <Eigen/LU>

#include "nn/gradcheck.h"
#include "nn/io/io.h"
#include "nn/io/npz.h"
#include "smpl/body_layer.h"
#include "smpl/body_model.h"
#include "smpl/build/makehuman.h"
#include "smpl/rotation.h"
#include "tests/test_util.h"

using namespace smpl;
using nn::Shape;
using nn::Tensor;

namespace {

const BodyModel& model() {
  static const BodyModel m = BodyModel::load("weights/body/phd_neutral.npz");
  return m;
}

std::vector<double> random_vec(nn::Rng& rng, size_t n, double s) {
  std::vector<double> v(n);
  for (double& x : v) x = rng.normal() * s;
  return v;
}

Tensor<double> input(nn::Tape<double>& tp, const Shape& s, const std::vector<double>& v, bool grad = false) {
  Tensor<double> t = tp.leaf(s, grad);
  std::copy(v.begin(), v.end(), t.data);
  return t;
}

// An archive of our writer's (stored entries) with entry KEY's npy header text `from`
// replaced by `to` (the same length), its CRC-32 fixed: a dtype our writer cannot write.
std::string retype_entry(std::string zip, const std::string& key, const std::string& from, const std::string& to) {
  REQUIRE(from.size() == to.size());
  const std::string name = key + ".npy";
  const size_t local = zip.find(name) - 30, central = zip.find(name, local + 30 + name.size()) - 46;
  auto le32 = [&](size_t at) {
    uint32_t v = 0;
    for (int i = 3; i >= 0; --i) v = (v << 8) | static_cast<unsigned char>(zip[at + size_t(i)]);
    return v;
  };
  const size_t data = local + 30 + name.size(), size = le32(local + 18);
  const size_t at = zip.find(from, data);
  REQUIRE(at < data + 128);
  zip.replace(at, from.size(), to);
  const uint32_t crc = nn::crc32(zip.data() + data, size);
  for (size_t where : {local + 14, central + 16})
    for (int i = 0; i < 4; ++i) zip[where + size_t(i)] = char((crc >> (8 * i)) & 0xFF);
  return zip;
}

}  // namespace

TEST_CASE("the shipped models load and have sane measurements", "[smpl]") {
  for (const char* name : {"neutral", "female", "male"}) {
    const BodyModel m = BodyModel::load(std::string("weights/body/phd_") + name + ".npz");
    INFO(name);
    CHECK(m.V == 13380);
    CHECK(m.B >= 10);
    CHECK(m.surface_vertex_ids.size() == size_t(kSurface));
    CHECK(std::set<int>(m.surface_vertex_ids.begin(), m.surface_vertex_ids.end()).size() == size_t(kSurface));
    std::vector<double> zero(size_t(m.B), 0.0);
    const double h = body_height(m, zero.data(), m.B), w = body_weight(m, zero.data(), m.B);
    const double bmi = w / (h * h);
    CHECK(bmi > 18.5);  // the mean of each population is neither under- nor overweight
    CHECK(bmi < 30);
    if (std::string(name) == "neutral") {  // the default model: an adult of middle size
      CHECK(h > 1.60);
      CHECK(h < 1.80);
      CHECK(w > 55);
      CHECK(w < 90);
    }
  }
}

TEST_CASE("zero pose and zero shape reproduce the template; joints are J_regressor v", "[smpl]") {
  const BodyModel& m = model();
  const BodyLayer<double> layer(m);
  nn::Rng rng(1);
  nn::Tape<double> tp;
  Tensor<double> b0 = tp.zeros(Shape{1, m.B});
  Tensor<double> p0 = tp.zeros(Shape{1, 24, 3});
  Tensor<double> v = layer.vertices(tp, b0, p0);
  double err = 0;
  for (int i = 0; i < m.V * 3; ++i) err = std::max(err, std::abs(v.data[i] - m.v_template[size_t(i)]));
  CHECK(err < 1e-12);
  // A random shape, zero pose: posed joints = J_regressor . shaped vertices.
  const std::vector<double> beta = random_vec(rng, size_t(m.B), 1.0);
  Tensor<double> b = input(tp, Shape{1, m.B}, beta);
  Tensor<double> J = layer.joints24(tp, b, p0);
  const std::vector<double> vs = m.shaped_vertices(beta.data(), m.B);
  double jerr = 0;
  for (int j = 0; j < kJoints; ++j)
    for (int c = 0; c < 3; ++c) {
      double r = 0;
      for (int i = 0; i < m.V; ++i) r += m.J_regressor[size_t(j) * m.V + size_t(i)] * vs[size_t(i) * 3 + size_t(c)];
      jerr = std::max(jerr, std::abs(r - J.data[j * 3 + c]));
    }
  CHECK(jerr < 1e-9);
}

TEST_CASE("the three forward paths agree", "[smpl]") {
  const BodyModel& m = model();
  const BodyLayer<double> layer(m);
  nn::Rng rng(2);
  nn::Tape<double> tp;
  const int N = 3;
  Tensor<double> b = input(tp, Shape{N, m.B}, random_vec(rng, size_t(N) * m.B, 1.0));
  Tensor<double> p = input(tp, Shape{N, 24, 3}, random_vec(rng, size_t(N) * 72, 0.4));
  Tensor<double> t = input(tp, Shape{N, 3}, random_vec(rng, size_t(N) * 3, 2.0));
  Tensor<double> V = layer.vertices(tp, b, p, &t);
  Tensor<double> J45 = layer.joints45(tp, b, p, &t);
  Tensor<double> P = layer.points(tp, b, p, &t);
  double e = 0;
  for (int f = 0; f < N; ++f) {
    for (int k = 0; k < kExtra; ++k)
      for (int c = 0; c < 3; ++c) {
        const double a = J45.data[(f * 45 + 24 + k) * 3 + c];
        const double v = V.data[(size_t(f) * m.V + size_t(m.extra_vertex_ids[size_t(k)])) * 3 + size_t(c)];
        e = std::max(e, std::abs(a - v));
      }
    for (int k = 0; k < kSurface; ++k)
      for (int c = 0; c < 3; ++c)
        e = std::max(e, std::abs(P.data[(f * kPoints + k) * 3 + c] -
                                 V.data[(size_t(f) * m.V + size_t(m.surface_vertex_ids[size_t(k)])) * 3 + size_t(c)]));
    for (int k = 0; k < kJoints45; ++k)
      for (int c = 0; c < 3; ++c) e = std::max(e, std::abs(P.data[(f * kPoints + kSurface + k) * 3 + c] - J45.data[(f * 45 + k) * 3 + c]));
  }
  CHECK(e < 1e-12);
  // Float and double paths agree to float precision.
  const BodyLayer<float> lf(m);
  nn::Tape<float> tf;
  auto cast = [&](const Tensor<double>& x) {
    Tensor<float> y = tf.empty(x.shape);
    for (int64_t i = 0; i < x.numel(); ++i) y.data[i] = float(x.data[i]);
    return y;
  };
  Tensor<float> tt = cast(t);
  Tensor<float> Pf = lf.points(tf, cast(b), cast(p), &tt);
  double ef = 0;
  for (int64_t i = 0; i < P.numel(); ++i) ef = std::max(ef, std::abs(double(Pf.data[i]) - P.data[i]));
  CHECK(ef < 1e-5);
}

TEST_CASE("rotating a joint moves only vertices weighted to its subtree", "[smpl]") {
  const BodyModel& m = model();
  const BodyLayer<double> layer(m);
  nn::Tape<double> tp;
  Tensor<double> b = tp.zeros(Shape{1, m.B});
  for (int joint : {4, 18, 15}) {  // left knee, left elbow, head
    std::vector<double> pose(72, 0.0);
    pose[size_t(joint) * 3] = 0.7;
    pose[size_t(joint) * 3 + 2] = -0.3;
    Tensor<double> V = layer.vertices(tp, b, input(tp, Shape{1, 24, 3}, pose));
    std::vector<bool> subtree(kJoints, false);
    subtree[size_t(joint)] = true;
    for (int j = 1; j < kJoints; ++j) subtree[size_t(j)] = subtree[size_t(j)] || subtree[size_t(kParents[j])];
    int moved_outside = 0, moved = 0;
    for (int i = 0; i < m.V; ++i) {
      double w = 0;
      for (int j = 0; j < kJoints; ++j)
        if (subtree[size_t(j)]) w += m.weights[size_t(i) * kJoints + size_t(j)];
      double d = 0;
      for (int c = 0; c < 3; ++c) d += std::abs(V.data[i * 3 + c] - m.v_template[size_t(i) * 3 + size_t(c)]);
      if (d > 1e-12) ++moved;
      if (w == 0 && d > 1e-12) ++moved_outside;
    }
    INFO("joint " << kJointNames[joint]);
    CHECK(moved > 50);
    CHECK(moved_outside == 0);
  }
}

TEST_CASE("the template is left/right symmetric under the mirror map", "[smpl]") {
  const BodyModel& m = model();
  double worst = 0;
  for (int i = 0; i < m.V; ++i) {
    const int k = m.mirror_vertex_ids[size_t(i)];
    CHECK(m.mirror_vertex_ids[size_t(k)] == i);
    const double dx = m.v_template[size_t(i) * 3] + m.v_template[size_t(k) * 3];
    const double dy = m.v_template[size_t(i) * 3 + 1] - m.v_template[size_t(k) * 3 + 1];
    const double dz = m.v_template[size_t(i) * 3 + 2] - m.v_template[size_t(k) * 3 + 2];
    worst = std::max(worst, std::sqrt(dx * dx + dy * dy + dz * dz));
  }
  INFO("largest asymmetry " << worst * 1e3 << " mm");
  CHECK(worst < 0.003);
}

TEST_CASE("shape components are orthogonal and ordered by variance", "[smpl]") {
  const BodyModel& m = model();
  // The PCA ran over [vertices; 10 x joints]: there the components are orthogonal,
  // with norms equal to their standard deviations, in decreasing order.
  auto dot = [&](int a, int b) {
    double s = 0;
    for (int i = 0; i < m.V * 3; ++i) s += m.shapedirs[size_t(i) * m.B + size_t(a)] * m.shapedirs[size_t(i) * m.B + size_t(b)];
    for (int i = 0; i < kJoints * 3; ++i)
      s += 100 * m.J_shapedirs[size_t(i) * m.B + size_t(a)] * m.J_shapedirs[size_t(i) * m.B + size_t(b)];
    return s;
  };
  std::vector<double> norm(size_t(m.B));
  for (int a = 0; a < m.B; ++a) norm[size_t(a)] = std::sqrt(dot(a, a));
  for (int a = 0; a < m.B; ++a)
    for (int b = 0; b < a; ++b) CHECK(std::abs(dot(a, b)) / (norm[size_t(a)] * norm[size_t(b)]) < 1e-4);
  for (int a = 1; a < m.B; ++a) CHECK(norm[size_t(a)] <= norm[size_t(a - 1)] * (1 + 1e-6));
}

TEST_CASE("height, weight and shoulder width gradients match finite differences", "[smpl][gradcheck]") {
  const BodyModel& m = model();
  nn::Rng rng(3);
  const std::vector<double> beta = random_vec(rng, size_t(m.B), 0.8);
  using Fn = double (*)(const BodyModel&, const double*, int, double*);
  for (Fn f : {Fn(body_height), Fn(body_weight), Fn(shoulder_width), Fn(body_volume)}) {
    std::vector<double> g(size_t(m.B), 0.0);
    f(m, beta.data(), m.B, g.data());
    for (int b = 0; b < m.B; ++b) {
      std::vector<double> bp = beta, bm = beta;
      bp[size_t(b)] += 1e-5;
      bm[size_t(b)] -= 1e-5;
      const double num = (f(m, bp.data(), m.B, nullptr) - f(m, bm.data(), m.B, nullptr)) / 2e-5;
      CHECK(g[size_t(b)] == Approx(num).epsilon(1e-5).margin(1e-8));
    }
  }
}

TEST_CASE("body model gradients match finite differences on all paths", "[smpl][gradcheck]") {
  const BodyModel& m = model();
  const BodyLayer<double> layer(m);
  nn::Rng rng(5);
  for (double pose_scale : {0.0, 0.5}) {                                                  // at zero rotation and away from it
    const std::vector<nn::GradInput> in = {{Shape{1, 4}, random_vec(rng, 4, 1.0), true},  // the first 4 shape components
                                           {Shape{2, 24, 3}, random_vec(rng, 144, pose_scale), true},
                                           {Shape{2, 3}, random_vec(rng, 6, 1.0), true}};
    using In = std::vector<Tensor<double>>;
    const nn::GradFn paths[] = {
        [&](nn::Tape<double>& t, const In& x) { return layer.points(t, x[0], x[1], &x[2]); },
        [&](nn::Tape<double>& t, const In& x) { return layer.joints45(t, x[0], x[1], &x[2]); },
        // the full mesh, through a few of its vertices (the check is per input element)
        [&](nn::Tape<double>& t, const In& x) { return nn::slice(t, layer.vertices(t, x[0], x[1], &x[2]), 1, 5000, 5100); }};
    for (const auto& f : paths) {
      const nn::GradCheckResult r = nn::grad_check(f, in, 1e-6, 1e-6);
      INFO("pose scale " << pose_scale << ": " << r.message());
      CHECK(r.ok);
    }
  }
}

TEST_CASE("rotation conversions round-trip", "[smpl][rotation]") {
  nn::Rng rng(6);
  for (int k = 0; k < 200; ++k) {
    Vec3 w(rng.normal(), rng.normal(), rng.normal());
    if (k % 4 == 0) w *= 1e-7;                               // near zero
    if (k % 4 == 1) w = w.normalized() * (M_PI - 1e-7 * k);  // near pi
    const Mat3 R = axis_angle_to_matrix(w);
    CHECK((R * R.transpose() - Mat3::Identity()).norm() < 1e-12);
    CHECK(R.determinant() == Approx(1.0));
    const Mat3 R2 = axis_angle_to_matrix(matrix_to_axis_angle(R));
    CHECK((R - R2).norm() < 1e-6);
    double r6[6];
    matrix_to_rot6d(R, r6);
    CHECK((rot6d_to_matrix(r6) - R).norm() < 1e-12);
    const Mat3 noisy = R + 0.01 * Mat3::Random();
    const Mat3 P = project_to_so3(noisy);
    CHECK((P * P.transpose() - Mat3::Identity()).norm() < 1e-12);
    CHECK(rotation_angle_between(P, R) < 0.05);
  }
  const double zxy[3] = {0.3, -0.2, 0.5};
  const Mat3 E = euler_to_matrix(zxy, "ZXY");
  CHECK((E - axis_rotation('Z', 0.3) * axis_rotation('X', -0.2) * axis_rotation('Y', 0.5)).norm() < 1e-15);
  CHECK(matrix_to_axis_angle(Mat3::Identity()).norm() == 0.0);
  for (const Vec3& to : {Vec3(0, 2, 0), Vec3(-1, 0, 0), Vec3(1, 0, 0), Vec3(0.3, -0.2, 0.9)}) {
    const Mat3 M = minimal_rotation(Vec3(1, 0, 0), to);
    CHECK((M * Vec3(1, 0, 0) - to.normalized()).norm() < 1e-12);
    CHECK(M.determinant() == Approx(1.0));
  }
}

TEST_CASE("model files with problems give clear errors", "[smpl][npz]") {
  const std::string dir = "build/test_models";
  nn::make_dirs(dir);
  npz::NpzFile good = npz::NpzFile::load("weights/body/phd_neutral.npz");
  struct Case {
    const char* drop;
    const char* expect;
  };
  for (const Case& c : {Case{"shapedirs", "missing key \"shapedirs\""}, Case{"kintree_table", "missing key \"kintree_table\""},
                        Case{"mean_height", "missing key \"mean_height\""}}) {
    npz::NpzFile f;
    for (const std::string& k : good.keys())
      if (k != c.drop) f.set(k, good.at(k));
    const std::string path = dir + "/missing.npz";
    f.save(path);
    CHECK_THROWS_WITH(BodyModel::load(path), Catch::Contains(c.expect) && Catch::Contains(path));
  }
  npz::NpzFile wrong = good;
  wrong.set("weights", npz::Array::from_f32({10, 24}, std::vector<float>(240, 0.f)));
  wrong.save(dir + "/wrong.npz");
  CHECK_THROWS_WITH(BodyModel::load(dir + "/wrong.npz"), Catch::Contains("\"weights\" has shape (10, 24)"));
  npz::NpzFile ids = good;
  std::vector<int64_t> bad_ids(21, 0);
  bad_ids[3] = 999999;
  ids.set("extra_joint_vertex_ids", npz::Array::from_i64({21}, bad_ids));
  ids.save(dir + "/ids.npz");
  CHECK_THROWS_WITH(BodyModel::load(dir + "/ids.npz"), Catch::Contains("999999"));
  CHECK_THROWS_WITH(BodyModel::load(dir + "/none.npz"), Catch::Contains("cannot open"));
  // A pickled J_regressor (a scipy sparse matrix saved by np.savez): refused, never
  // unpickled, with the fix; an unreadable extra array the model does not use is ignored.
  nn::write_file_atomic(dir + "/pickled.npz", retype_entry(good.to_bytes(), "J_regressor", "'<f4'", "'|O' "));
  CHECK_THROWS_WITH(BodyModel::load(dir + "/pickled.npz"),
                    Catch::Contains(dir + "/pickled.npz: entry \"J_regressor\": object arrays") && Catch::Contains(".toarray()"));
  npz::NpzFile extra = good;
  extra.set("bs_style", npz::Array::from_u8({3}, {'l', 'b', 's'}));
  nn::write_file_atomic(dir + "/extra.npz", retype_entry(extra.to_bytes(), "bs_style", "'|u1'", "'<U3'"));
  CHECK_THROWS_WITH(npz::NpzFile::load(dir + "/extra.npz").at("bs_style"), Catch::Contains("unsupported dtype '<U3'"));
  CHECK(BodyModel::load(dir + "/extra.npz").V == model().V);
}

TEST_CASE("a file without our keys loads as SMPL (ids computed)", "[smpl]") {
  // An SMPL-shaped stand-in: 6890 vertices taken from our mesh, our weights, no extra keys.
  const BodyModel& src = model();
  const int V = 6890;
  std::vector<float> vt(size_t(V) * 3), sd(size_t(V) * 3 * 10), w(size_t(V) * 24), jr(size_t(24) * V, 0.f);
  std::vector<int64_t> faces;
  for (int i = 0; i < V; ++i) {
    for (int c = 0; c < 3; ++c) {
      vt[size_t(i) * 3 + size_t(c)] = float(src.v_template[size_t(i) * 3 + size_t(c)]);
      for (int b = 0; b < 10; ++b)
        sd[(size_t(i) * 3 + size_t(c)) * 10 + size_t(b)] = float(src.shapedirs[(size_t(i) * 3 + size_t(c)) * src.B + size_t(b)]);
    }
    for (int j = 0; j < 24; ++j) w[size_t(i) * 24 + size_t(j)] = float(src.weights[size_t(i) * 24 + size_t(j)]);
  }
  for (int j = 0; j < 24; ++j) jr[size_t(j) * V + size_t(j * 100)] = 1.f;
  for (int f = 0; f < src.F; ++f) {
    const int* t = &src.faces[size_t(f) * 3];
    if (t[0] < V && t[1] < V && t[2] < V) faces.insert(faces.end(), {t[0], t[1], t[2]});
  }
  std::vector<int64_t> kt(48);
  for (int j = 0; j < 24; ++j) {
    kt[size_t(j)] = j == 0 ? 4294967295LL : kParents[j];
    kt[size_t(24 + j)] = j;
  }
  npz::NpzFile f;
  f.set("v_template", npz::Array::from_f32({V, 3}, vt));
  f.set("shapedirs", npz::Array::from_f32({V, 3, 10}, sd));
  f.set("weights", npz::Array::from_f32({V, 24}, w));
  f.set("J_regressor", npz::Array::from_f32({24, V}, jr));
  f.set("kintree_table", npz::Array::from_i64({2, 24}, kt));
  f.set("f", npz::Array::from_i64({int64_t(faces.size() / 3), 3}, faces));
  nn::make_dirs("build/test_models");
  f.save("build/test_models/smpl_like.npz");
  const BodyModel m = BodyModel::load("build/test_models/smpl_like.npz");
  CHECK(m.B == 10);
  CHECK(m.extra_vertex_ids[0] == 332);
  CHECK(m.surface_vertex_ids.size() == size_t(kSurface));
  CHECK(m.mirror_vertex_ids.size() == size_t(V));
  CHECK(m.J_template[3 * 5] == Approx(vt[size_t(500) * 3]));
}

TEST_CASE("OBJ export writes every vertex and face", "[smpl]") {
  const std::vector<double> v = {0, 0, 0, 1, 0, 0, 0, 1, 0};
  const std::vector<int> f = {0, 1, 2};
  write_obj("build/test_tri.obj", v, f);
  const std::string s = nn::read_file("build/test_tri.obj");
  CHECK(s == "v 0.000000 0.000000 0.000000\nv 1.000000 0.000000 0.000000\nv 0.000000 1.000000 0.000000\nf 1 2 3\n");
  std::remove("build/test_tri.obj");
}

TEST_CASE("MakeHuman data with a vertex id outside base.obj is an error naming the file, not a write out of bounds", "[smpl][makehuman]") {
  const std::string shared = testutil::shared_data();
  if (shared.empty() || !nn::file_exists(shared + "/makehuman/rigs/standard/weights.game_engine.json")) {
    WARN("skipped: no ../shared/data/makehuman (the MakeHuman data)");
    return;
  }
  const std::string src = shared + "/makehuman", dir = "build/test_makehuman_bad";
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir + "/rigs/standard");
  for (const char* e : {"3dobjs", "mesh_metadata", "poses", "targets"})
    std::filesystem::create_directory_symlink(std::filesystem::absolute(src + "/" + e), dir + "/" + e);
  std::filesystem::create_symlink(std::filesystem::absolute(src + "/rigs/standard/rig.game_engine.json"),
                                  dir + "/rigs/standard/rig.game_engine.json");
  // The first weight's vertex id made negative (it indexed the weight table as it was).
  std::string w = nn::read_file(src + "/rigs/standard/weights.game_engine.json");
  const size_t at = w.find("\"ball_l\": [");
  REQUIRE(at != std::string::npos);
  const size_t id = w.find_first_of("0123456789", w.find('[', w.find('[', at) + 1));
  w.insert(id, "-");
  nn::write_file_atomic(dir + "/rigs/standard/weights.game_engine.json", w);
  smpl::MakeHumanOptions o;
  o.data_dir = dir;
  o.samples = 12;
  o.holdout = 1;
  o.components = 10;
  CHECK_THROWS_WITH(smpl::build_from_makehuman(o, nullptr, [](const std::string&, double) {}),
                    Catch::Contains("weights.game_engine.json") && Catch::Contains("is not a vertex of base.obj"));
}
