// The SMPLify-style baseline (eval/baselines/gmm.h, eval/baselines/smplify.h): the max-mixture energy's
// gradient; EM recovering a known mixture; the bending prior's directions on the model;
// the fitter lowering the data term, independent of the thread count; the shipped
// mixture preferring real poses and pulling a noisy one's energy down.
#include <catch2/catch.hpp>

#include <Eigen/Dense>
#include <cmath>
#include <cstring>

#include "eval/baselines/gmm.h"
#include "eval/baselines/smplify.h"
#include "nn/gradcheck.h"
#include "nn/parallel.h"
#include "nn/params.h"
#include "optim/adam.h"
#include "phd/data/synth.h"
#include "phd/train/motion_data.h"
#include "smpl/body_layer.h"
#include "smpl/rotation.h"
#include "tests/test_fit_util.h"

using namespace phd;

namespace {

const smpl::BodyModel& model() {
  static const smpl::BodyModel m = smpl::BodyModel::load("weights/body/phd_neutral.npz");
  return m;
}

const PoseDataset& poses() {
  static const PoseDataset d = PoseDataset::load("weights/data/cmu_poses.npz");
  return d;
}

const Gmm& shipped() {
  static const Gmm g = Gmm::load("weights/gmm_pose.npz");
  return g;
}

// A random mixture with well-conditioned covariances.
Gmm random_gmm(int K, int D, uint64_t seed) {
  nn::Rng rng(seed);
  Gmm g;
  g.K = K;
  g.D = D;
  for (int k = 0; k < K; ++k) {
    Eigen::MatrixXd A(D, D);
    for (int a = 0; a < D; ++a)
      for (int b = 0; b < D; ++b) A(a, b) = rng.normal();
    const Eigen::MatrixXd S = A * A.transpose() / D + 0.2 * Eigen::MatrixXd::Identity(D, D);
    for (int a = 0; a < D; ++a) {
      g.means.push_back(0.3 * rng.normal());
      for (int b = 0; b < D; ++b) g.covars.push_back(S(a, b));
    }
    g.weights.push_back(rng.uniform(0.5, 1.5));
  }
  double s = 0;
  for (double w : g.weights) s += w;
  for (double& w : g.weights) w /= s;
  g.finalize();
  return g;
}

std::vector<Observation> observations(int n, uint64_t seed, const std::vector<double>& beta) {
  return testutil::fitting_observations(model(), n, seed, beta);
}

std::vector<FrameInput> inputs(const std::vector<Observation>& obs) { return testutil::frame_inputs(obs); }

}  // namespace

TEST_CASE("the max-mixture energy's gradient matches finite differences", "[smplify][gradcheck]") {
  const Gmm g = random_gmm(3, 69, 11);
  nn::Rng rng(5);
  std::vector<double> x(3 * 69);
  for (double& v : x) v = 0.5 * rng.normal();
  const nn::GradFn f = [&](nn::Tape<double>& tp, const std::vector<nn::Tensor<double>>& in) { return gmm_energy(tp, g, in[0]); };
  const nn::GradCheckResult r = nn::grad_check(f, {{nn::Shape{3, 69}, x, true}}, 1e-6, 1e-6);
  INFO(r.message());
  CHECK(r.ok);
  // The value: the smallest component term, computed directly.
  for (int i = 0; i < 3; ++i) {
    double best = 1e300;
    for (int k = 0; k < g.K; ++k) {
      const Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>> S(g.covars.data() + k * 69 * 69, 69,
                                                                                                       69);
      Eigen::VectorXd d(69);
      for (int j = 0; j < 69; ++j) d[j] = x[size_t(i * 69 + j)] - g.means[size_t(k * 69 + j)];
      const Eigen::LLT<Eigen::MatrixXd> llt{Eigen::MatrixXd(S)};
      const double logdet = 2 * llt.matrixLLT().diagonal().array().log().sum();
      best = std::min(best, 0.5 * d.dot(llt.solve(d)) - std::log(g.weights[size_t(k)]) + 0.5 * logdet);
    }
    CHECK(g.energy(x.data() + i * 69) == Approx(best).epsilon(1e-9));
  }
}

TEST_CASE("EM recovers a known two-component mixture", "[smplify][gmm]") {
  // 3-D: weights 0.3 / 0.7, means 0 and (4, -2, 1), one of them anisotropic and correlated.
  const int D = 3, n = 3000;
  const double mu[2][3] = {{0, 0, 0}, {4, -2, 1}};
  Eigen::Matrix3d L[2];
  L[0] << 0.5, 0, 0, 0, 0.5, 0, 0, 0, 0.5;
  L[1] << 1.0, 0, 0, 0.6, 0.4, 0, -0.3, 0.2, 0.8;
  nn::Rng rng(21);
  std::vector<double> X;
  int in1 = 0;
  for (int i = 0; i < n; ++i) {
    const int k = rng.uniform() < 0.3 ? 0 : 1;
    in1 += k;
    const Eigen::Vector3d z(rng.normal(), rng.normal(), rng.normal());
    const Eigen::Vector3d v = L[k] * z;
    for (int c = 0; c < D; ++c) X.push_back(mu[k][c] + v[c]);
  }
  GmmOptions opt;
  opt.components = 2;
  opt.iterations = 50;
  opt.seed = 3;
  const int saved = nn::max_threads();
  nn::set_threads(1);
  const Gmm a = Gmm::fit(X, n, D, opt);
  nn::set_threads(2);
  const Gmm b = Gmm::fit(X, n, D, opt);
  nn::set_threads(saved);
  CHECK(std::memcmp(a.means.data(), b.means.data(), a.means.size() * sizeof(double)) == 0);
  CHECK(std::memcmp(a.covars.data(), b.covars.data(), a.covars.size() * sizeof(double)) == 0);
  const int first = a.means[0] < 2 ? 0 : 1;  // the component near the origin
  for (int k = 0; k < 2; ++k) {
    const int c = k == 0 ? first : 1 - first;
    for (int j = 0; j < D; ++j) CHECK(std::fabs(a.means[size_t(c * D + j)] - mu[k][j]) < 0.1);
    const Eigen::Matrix3d S = L[k] * L[k].transpose();
    for (int p = 0; p < D; ++p)
      for (int q = 0; q < D; ++q) CHECK(std::fabs(a.covars[size_t((c * D + p) * D + q)] - S(p, q)) < 0.15);
  }
  CHECK(std::fabs(a.weights[size_t(1 - first)] - double(in1) / n) < 0.01);
  // Save and load give the same mixture.
  const std::string path = "build/test_gmm.npz";
  a.save(path);
  const Gmm c = Gmm::load(path);
  CHECK(c.K == 2);
  CHECK(c.means == a.means);
  CHECK(c.covars == a.covars);
  CHECK(c.energy(X.data()) == a.energy(X.data()));
}

TEST_CASE("the bending prior penalises over-extension of our model's elbows and knees", "[smplify]") {
  const smpl::BodyLayer<double> layer(model());
  const std::vector<double> beta(10, 0.0);
  // Flex each joint by 0.5 rad the natural way (the sign that lowers exp(sign theta)).
  for (int b = 0; b < 4; ++b) {
    std::vector<double> pose(72, 0.0);
    const int k = SmplifyFitter::kBendIndex[b];
    pose[size_t(3 + k)] = -0.5 * SmplifyFitter::kBendSign[b];
    nn::Tape<double> tp;
    nn::NoGrad<double> ng(tp);
    const nn::Tensor<double> J =
        layer.joints24(tp, tp.constant(nn::Shape{1, 10}, beta.data()), tp.constant(nn::Shape{1, 24, 3}, pose.data()));
    const int joint = k / 3 + 1, child = joint == 4 ? 7 : joint == 5 ? 8 : joint == 18 ? 20 : 21;
    const double dz = J.data[child * 3 + 2] - J.data[joint * 3 + 2];  // +Z is the body's front
    INFO(smpl::kJointNames[joint] << ": child moved " << dz << " m along +Z");
    if (joint == 4 || joint == 5)
      CHECK(dz < -0.1);  // the foot goes backwards
    else
      CHECK(dz > 0.1);  // the hand goes forwards
  }
  // And the dataset flexes them that way.
  const std::vector<int> tr = poses().split_frames(0);
  for (int b = 0; b < 4; ++b) {
    int natural = 0;
    for (int f : tr) natural += SmplifyFitter::kBendSign[b] * poses().poses[size_t(f) * 72 + 3 + size_t(SmplifyFitter::kBendIndex[b])] < 0;
    CHECK(natural > 0.95 * double(tr.size()));
  }
}

TEST_CASE("SMPLify lowers the data term from its initial pose, whatever the thread count", "[smplify]") {
  const std::vector<double> beta(10, 0.0);
  const std::vector<Observation> obs = observations(3, 41, beta);
  std::vector<FrameInput> in = inputs(obs);
  in[1].coco[3 * 9 + 2] = 0;  // a wrist missing
  SmplifyOptions opt;
  opt.camera_iterations = opt.body_iterations = 0;
  const std::vector<FrameFit> start = SmplifyFitter(model(), shipped(), beta, opt).fit(in);
  opt.camera_iterations = 30;
  opt.body_iterations = 60;
  const int saved = nn::max_threads();
  nn::set_threads(1);
  const std::vector<FrameFit> end = SmplifyFitter(model(), shipped(), beta, opt).fit(in);
  nn::set_threads(2);
  const std::vector<FrameFit> again = SmplifyFitter(model(), shipped(), beta, opt).fit(in);
  nn::set_threads(saved);
  for (size_t i = 0; i < in.size(); ++i) {
    INFO("frame " << i << ": " << start[i].reprojection_px << " px -> " << end[i].reprojection_px << " px, data " << start[i].data << " -> "
                  << end[i].data << ", prior " << end[i].point_loss << ", bending " << end[i].angle_loss);
    REQUIRE(end[i].ok);
    CHECK(end[i].data < 0.5 * start[i].data);
    CHECK(end[i].reprojection_px < start[i].reprojection_px);
    CHECK(std::isfinite(end[i].point_loss));
    CHECK(std::memcmp(end[i].pose, again[i].pose, sizeof end[i].pose) == 0);
    CHECK(std::memcmp(end[i].pelvis, again[i].pelvis, sizeof end[i].pelvis) == 0);
    // The start is the heaviest component's mean, upright and facing the camera or away.
    for (int k = 0; k < 69; ++k) CHECK(start[i].init_pose[3 + k] == Approx(shipped().means[size_t(shipped().heaviest() * 69 + k)]));
    const smpl::BodyLayer<double> layer(model());
    nn::Tape<double> tp;
    nn::NoGrad<double> ng(tp);
    const nn::Tensor<double> J =
        layer.joints24(tp, tp.constant(nn::Shape{1, 10}, beta.data()), tp.constant(nn::Shape{1, 24, 3}, start[i].init_pose));
    auto at = [&](int j) { return smpl::Vec3(J.data[j * 3], J.data[j * 3 + 1], J.data[j * 3 + 2]); };
    const smpl::Vec3 up = (at(16) + at(17) - at(1) - at(2)).normalized(), left = (at(16) - at(17)).normalized();
    CHECK(up.dot(smpl::Vec3(0, -1, 0)) > 0.999);      // camera y points down
    CHECK(std::fabs(std::fabs(left[0]) - 1) < 0.01);  // facing the camera (+x) or away (-x)
  }
  // The half-turned start is taken where it fits better: frames seen from behind exist here.
  int back = 0;
  for (size_t i = 0; i < in.size(); ++i) {
    const smpl::Mat3 R = smpl::axis_angle_to_matrix(smpl::Vec3(start[i].init_pose[0], start[i].init_pose[1], start[i].init_pose[2]));
    back += R(0, 0) < 0;
  }
  CHECK(back >= 1);
}

TEST_CASE("the shipped pose mixture prefers real poses and pulls a noisy one down", "[smplify][gmm]") {
  const Gmm& g = shipped();
  REQUIRE(g.K == 8);
  REQUIRE(g.D == 69);
  // The training frames the mixture was fitted on: those of the CMU-named clips (it was
  // fitted before the iClone clips joined the dataset, weights/README.md).
  std::vector<int> tr;
  for (int f : poses().split_frames(0)) {
    const std::string& name = poses().clip_names[size_t(poses().clip[size_t(f)])];
    if (phd::canonical_clip_name(name) == name) tr.push_back(f);
  }
  REQUIRE(tr.size() == 11250);
  nn::Rng rng(9);
  const int N = 8;
  std::vector<float> noisy(size_t(N) * 69);
  for (int i = 0; i < N; ++i) {
    const int f = tr[size_t(rng.below(tr.size()))];
    double clean[69], x[69];
    for (int k = 0; k < 69; ++k) {
      clean[k] = poses().poses[size_t(f) * 72 + 3 + size_t(k)];
      x[k] = clean[k] + 0.2 * rng.normal();
      noisy[size_t(i * 69 + k)] = float(x[k]);
    }
    CHECK(g.energy(x) > g.energy(clean) + 10);
  }
  // Adam on the energy alone (the body stage's prior term) from the noisy poses.
  nn::ParamStore<float> ps;
  const int id = ps.add("theta", nn::Shape{N, 69});
  ps.allocate();
  std::copy(noisy.begin(), noisy.end(), ps.get(id).data);
  optim::Adam<float> adam(ps, optim::AdamConfig{});
  adam.add_group({id}, 1e-2);
  nn::Tape<float> tp;
  double first = 0, last = 0;
  for (int it = 0; it < 30; ++it) {
    tp.reset();
    const nn::Tensor<float> e = nn::sum_all(tp, gmm_energy(tp, g, ps.get(id)));
    (it == 0 ? first : last) = e.item();
    adam.zero_grad();
    tp.backward(e);
    adam.step();
  }
  INFO("energy " << first << " -> " << last);
  CHECK(last < first - 10.0 * N);
}
