// A video turned by quarter turns (phd/data/upright.h): a turned image of a point is the
// turned camera's image of the turned point; four turns are none; the vote finds the turns
// that stand a person up and ignores a minority of turned frames; a fit turned back
// (phd/fit/fit.h rotate_fit) poses the body where the other camera sees it.
#include <catch2/catch.hpp>

#include <cmath>
#include <functional>
#include <vector>

#include "nn/rng.h"
#include "phd/data/upright.h"
#include "phd/fit/fit.h"
#include "phd/fit/point_fitter.h"
#include "smpl/body_model.h"

using namespace phd;

namespace {

void project_d(const smpl::Camera& K, const smpl::Vec3& X, double uv[2]) {
  uv[0] = K.fx * X.x() / X.z() + K.cx;
  uv[1] = K.fy * X.y() / X.z() + K.cy;
}

// For n camera points X from draw(): move (turn_points, roll_points) takes the pixel where K
// sees X to where K2 sees R X, within margin px, and keeps the point's confidence.
void check_image_map(const smpl::Camera& K, const smpl::Camera& K2, const smpl::Mat3& R, const std::function<void(float*)>& move,
                     const std::function<smpl::Vec3()>& draw, int n, double margin) {
  for (int i = 0; i < n; ++i) {
    const smpl::Vec3 X = draw();
    double uv[2], uv2[2];
    project_d(K, X, uv);
    project_d(K2, R * X, uv2);
    float p[3] = {float(uv[0]), float(uv[1]), 0.5f};
    move(p);
    CHECK(p[0] == Approx(uv2[0]).margin(margin));
    CHECK(p[1] == Approx(uv2[1]).margin(margin));
    CHECK(p[2] == 0.5f);
  }
}

// COCO-17 points of an upright person (head up, -y) standing at (x, y) in the image.
std::vector<float> upright_person(float x, float y) {
  std::vector<float> k(51, 0.f);
  const float pts[17][2] = {{0, -80},  {-5, -85}, {5, -85},  {-10, -82}, {10, -82}, {-25, -60}, {25, -60}, {-35, -20}, {35, -20},
                            {-35, 15}, {35, 15},  {-15, 10}, {15, 10},   {-15, 50}, {15, 50},   {-15, 90}, {15, 90}};
  for (int j = 0; j < 17; ++j) {
    k[size_t(j * 3)] = x + pts[j][0];
    k[size_t(j * 3 + 1)] = y + pts[j][1];
    k[size_t(j * 3 + 2)] = 0.9f;
  }
  return k;
}

}  // namespace

TEST_CASE("a turned image is the turned camera's image of the turned point; four turns are none", "[upright]") {
  smpl::Camera K;
  K.width = 1280, K.height = 720, K.fx = 1000, K.fy = 1010, K.cx = 650.5, K.cy = 350.25;
  nn::Rng rng(3);
  for (int k : {1, 2, 3, -1, 5}) {
    const smpl::Camera Kt = turn_camera(K, k);
    CHECK(Kt.width == (k % 2 ? K.height : K.width));
    const smpl::Mat3 R = quarter_turn_rotation(k);
    CHECK((R * R.transpose() - smpl::Mat3::Identity()).norm() < 1e-15);
    check_image_map(
        K, Kt, R, [&](float* p) { turn_points(p, 1, K, k); },
        [&] { return smpl::Vec3(rng.uniform(-2, 2), rng.uniform(-1.5, 1.5), rng.uniform(2, 9)); }, 20, 1e-3);
  }
  // The image's corners go to corners, and four turns give back every number exactly.
  float corners[12] = {0, 0, 1, float(K.width - 1), 0, 1, 0, float(K.height - 1), 1, float(K.width - 1), float(K.height - 1), 1};
  const std::vector<float> before(corners, corners + 12);
  turn_points(corners, 4, K, 1);
  for (int i = 0; i < 4; ++i) {
    CHECK((corners[i * 3] == 0 || corners[i * 3] == float(K.height - 1)));
    CHECK((corners[i * 3 + 1] == 0 || corners[i * 3 + 1] == float(K.width - 1)));
  }
  turn_points(corners, 4, turn_camera(K, 1), 3);
  CHECK(std::vector<float>(corners, corners + 12) == before);
  const smpl::Camera K4 = turn_camera(K, 4);
  CHECK((K4.fx == K.fx && K4.fy == K.fy && K4.cx == K.cx && K4.cy == K.cy && K4.width == K.width && K4.height == K.height));
  // A point not seen stays as it is.
  float unseen[3] = {12, 34, 0};
  turn_points(unseen, 1, K, 1);
  CHECK((unseen[0] == 12 && unseen[1] == 34));
}

TEST_CASE("the vote finds the quarter turns that stand a person up, and only with a majority", "[upright]") {
  smpl::Camera K;
  K.width = 1920, K.height = 1080, K.cx = 959.5, K.cy = 539.5;
  const std::vector<float> up = upright_person(900, 500);
  for (int k = 0; k < 4; ++k) {
    // A video made by turning an upright one k times is stood up by 4 - k more.
    std::vector<std::vector<float>> frames(10, up);
    for (auto& f : frames) turn_points(f.data(), 17, K, k);
    std::vector<const float*> ptr;
    for (const auto& f : frames) ptr.push_back(f.data());
    const UprightVote v = upright_turns(ptr);
    INFO("turned " << k);
    CHECK(v.voting == 10);
    CHECK(v.turns == (4 - k) % 4);
    CHECK(v.votes[(4 - k) % 4] == 10);
  }
  // Four frames of ten upside down (a cartwheel): no consensus to turn, the video stays.
  std::vector<std::vector<float>> frames(10, up);
  for (int i = 0; i < 4; ++i) turn_points(frames[size_t(i)].data(), 17, K, 2);
  std::vector<float> hidden = up;  // a frame without its hips seen does not vote
  hidden[11 * 3 + 2] = hidden[12 * 3 + 2] = 0;
  frames.push_back(hidden);
  std::vector<const float*> ptr;
  for (const auto& f : frames) ptr.push_back(f.data());
  const UprightVote v = upright_turns(ptr);
  CHECK(v.voting == 10);
  CHECK(v.votes[2] == 4);
  CHECK(v.turns == 0);
}

TEST_CASE("a fit turned back poses the body where the other camera sees it", "[upright]") {
  const smpl::BodyModel m = smpl::BodyModel::load("weights/body/phd_neutral.npz");
  const PointFitter pf(m, 10);
  const std::vector<double> beta = {0.5, -0.3, 0.2, 0, 0, 0, 0, 0, 0, 0};
  const std::vector<double> J0 = m.shaped_joints(beta.data(), int(beta.size()));
  nn::Rng rng(5);
  FrameFit f;
  f.ok = true;
  for (double& x : f.pose) x = rng.uniform(-0.4, 0.4);
  f.pose[0] = M_PI;  // upright, facing the camera
  for (int c = 0; c < 3; ++c) f.pelvis[c] = c == 2 ? 4.0 : 0.3 * (c + 1), f.transl[c] = f.pelvis[c] - J0[size_t(c)];
  std::copy(f.pose, f.pose + smpl::kPoseDims, f.init_pose);
  const std::vector<double> before = pf.points(f.pose, f.transl, beta);
  for (int k = 1; k < 4; ++k) {
    FrameFit g = f;
    const smpl::Mat3 R = quarter_turn_rotation(k);
    rotate_fit(g, R, J0.data());
    const std::vector<double> after = pf.points(g.pose, g.transl, beta);
    double worst = 0;
    for (size_t p = 0; p < before.size() / 3; ++p) {
      const smpl::Vec3 want = R.transpose() * smpl::Vec3(before[p * 3], before[p * 3 + 1], before[p * 3 + 2]);
      for (int c = 0; c < 3; ++c) worst = std::max(worst, std::fabs(after[p * 3 + size_t(c)] - want[c]));
    }
    CHECK(worst < 1e-9);
    for (int j = 3; j < smpl::kPoseDims; ++j) CHECK(g.pose[j] == f.pose[j]);  // the joint rotations unchanged
  }
}

TEST_CASE("a rolled camera's image is the rolled points; the torso's roll stands it up", "[upright]") {
  smpl::Camera K;
  K.width = 1080, K.height = 1920, K.fx = 1500, K.fy = 1520, K.cx = 539.5, K.cy = 959.5;
  nn::Rng rng(8);
  for (double theta : {0.3, -0.6, 2.0}) {
    const smpl::Camera Kr = roll_camera(K);
    CHECK(Kr.fx == Kr.fy);
    CHECK(Kr.fx == Approx(std::sqrt(K.fx * K.fy)));
    const double c = std::cos(theta), s = std::sin(theta);
    smpl::Mat3 R;
    R << c, -s, 0, s, c, 0, 0, 0, 1;
    check_image_map(
        K, Kr, R, [&](float* p) { roll_points(p, 1, K, theta); },
        [&] { return smpl::Vec3(rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(2, 6)); }, 10, 2e-3);
  }
  // A person slanted by 25 degrees: the torso's roll turns it back onto the image's up.
  std::vector<float> person = upright_person(540, 960);
  roll_points(person.data(), 17, K, 25 * M_PI / 180);
  double theta = 0;
  REQUIRE(torso_roll(person.data(), &theta));
  CHECK(theta * 180 / M_PI == Approx(-25).margin(1.0));  // K's fx and fy differ by 1 %
  roll_points(person.data(), 17, roll_camera(K), theta);
  double again = 1;
  REQUIRE(torso_roll(person.data(), &again));
  CHECK(std::fabs(again) < 1e-4);
  person[5 * 3 + 2] = 0;  // a shoulder not seen: no roll
  CHECK_FALSE(torso_roll(person.data(), &theta));
  CHECK(theta == 0);
}
