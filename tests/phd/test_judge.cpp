// Frame judging: one row per flag, each a frame built to deserve it (a clearly wrong result
// among them: a body 0.18 m from the camera), and a clean sequence that gets none.
#include <catch2/catch.hpp>

#include <cmath>
#include <functional>

#include "phd/fit/judge.h"

using namespace phd;

namespace {
// A person 1.7 m tall at depth z seen by a 1000 px focal camera, as keypoints and a fit.
struct Frame {
  float coco[51];
  FrameFit fit;
  explicit Frame(double z) {
    const double h_px = 1000 * 1.7 / z;  // standing: the keypoints span about the body's height
    for (int k = 0; k < 17; ++k) {
      coco[3 * k] = float(640 + 0.1 * h_px * ((k % 2) ? 1 : -1));
      coco[3 * k + 1] = float(360 - 0.45 * h_px + 0.9 * h_px * k / 16);
      coco[3 * k + 2] = 0.9f;
    }
    fit.ok = true;
    for (double& v : fit.pose) v = 0;
    for (int d = 0; d < 3; ++d) fit.transl[d] = 0;
    fit.pelvis[0] = 0, fit.pelvis[1] = 0.05, fit.pelvis[2] = z;
    fit.reprojection_px = fit.reprojection_trimmed_px = 4;
  }
};
}  // namespace

TEST_CASE("every frame is judged: one row per flag", "[fit][judge]") {
  smpl::Camera K;
  K.fx = K.fy = 1000, K.cx = 640, K.cy = 360, K.width = 1280, K.height = 720;
  struct Row {
    const char* name;
    std::function<void(Frame&, FrameEvidence&)> spoil;
    uint32_t expect;
  };
  const Row rows[] = {
      {"clean", [](Frame&, FrameEvidence&) {}, 0},
      {"skipped", [](Frame& f, FrameEvidence&) { f.fit.ok = false; }, kSkipped},
      {"subject lost", [](Frame& f, FrameEvidence& e) { f.fit.ok = false, e.subject_lost = true; }, kSkipped | kSubjectLost},
      {"non-finite", [](Frame& f, FrameEvidence&) { f.fit.pose[7] = NAN; }, kNonFinite},
      {"high reprojection", [](Frame& f, FrameEvidence&) { f.fit.reprojection_px = f.fit.reprojection_trimmed_px = 19753; },
       kHighReprojection},
      // One keypoint 500 px off that the robust term let go: the mean is high, the rest fits.
      {"one wrong keypoint", [](Frame& f, FrameEvidence&) { f.fit.reprojection_px = 40; }, 0},
      {"too close (0.18 m, the leaning-back Human3.6M case)", [](Frame& f, FrameEvidence&) { f.fit.pelvis[2] = 0.18; }, kImplausibleDepth},
      {"too far for its size", [](Frame& f, FrameEvidence&) { f.fit.pelvis[2] = 12; }, kImplausibleDepth},
      {"behind the camera", [](Frame& f, FrameEvidence&) { f.fit.pelvis[2] = -3; }, kImplausibleDepth | kOutsideView},
      {"outside the view", [](Frame& f, FrameEvidence&) { f.fit.pelvis[0] = 5; }, kOutsideView},
      // Interpolated by the sequence stage: flagged so, its (absent) keypoints not judged.
      {"interpolated, no keypoints",
       [](Frame& f, FrameEvidence& e) { f.fit.reprojection_px = 500, e.coco = nullptr, e.interpolated = true; }, kInterpolated},
      {"interpolated, subject lost", [](Frame&, FrameEvidence& e) { e.subject_lost = e.interpolated = true; },
       kInterpolated | kSubjectLost},
      // The keypoints' left and right swapped in one frame: the fit turned the body round
      // (a half turn about the vertical) and fits the 2D as well; its neighbours face ahead.
      {"turned round against its neighbours (a left/right swap)", [](Frame& f, FrameEvidence&) { f.fit.pose[1] = M_PI; }, kFacingFlip},
      {"turned 80 degrees: a body can", [](Frame& f, FrameEvidence&) { f.fit.pose[1] = 80 * M_PI / 180; }, 0},
      // A detector whose confidences run low (0.25 for every point; phd/data/synth.h
      // confident_min): the body is judged at its size as with confident points, where no
      // point above 0.3 had left it no size (every frame flagged beyond 15 px, any depth let through).
      {"low confidences, 20 px off a body 380 px tall (within 6 %)",
       [](Frame& f, FrameEvidence&) {
         for (int k = 0; k < 17; ++k) f.coco[3 * k + 2] = 0.25f;
         f.fit.reprojection_px = f.fit.reprojection_trimmed_px = 20;
       },
       0},
      // The legs out of the image (a webcam, a desk): their pose and the pelvis depth are guesses.
      {"the hips up only: no knee or ankle seen",
       [](Frame& f, FrameEvidence&) {
         for (int k = 13; k <= 16; ++k) f.coco[3 * k + 2] = 0;
       },
       kPartialBody},
      {"no hip seen", [](Frame& f, FrameEvidence&) { f.coco[3 * 11 + 2] = f.coco[3 * 12 + 2] = 0; }, kPartialBody},
      {"no shoulder seen (walking into the image legs first)", [](Frame& f, FrameEvidence&) { f.coco[3 * 5 + 2] = f.coco[3 * 6 + 2] = 0; },
       kPartialBody},
      {"the ankles cut by the image's edge, the knees seen", [](Frame& f, FrameEvidence&) { f.coco[3 * 15 + 2] = f.coco[3 * 16 + 2] = 0; },
       0},
      {"low confidences, too far for its size",
       [](Frame& f, FrameEvidence&) {
         for (int k = 0; k < 17; ++k) f.coco[3 * k + 2] = 0.25f;
         f.fit.pelvis[2] = 12;
       },
       kImplausibleDepth},
  };
  for (const Row& r : rows) {
    INFO(r.name);
    std::vector<Frame> frames;
    for (int i = 0; i < 5; ++i) frames.emplace_back(4.0 + 0.01 * i);
    std::vector<FrameEvidence> ev(5);
    r.spoil(frames[2], ev[2]);
    std::vector<FrameFit> fits;
    for (int i = 0; i < 5; ++i) fits.push_back(frames[size_t(i)].fit), ev[size_t(i)].coco = frames[size_t(i)].coco;
    const std::vector<uint32_t> flags = judge_frames(fits, ev, K, 1.7);
    CHECK(flags[2] == r.expect);
    for (int i : {0, 1, 3, 4}) CHECK(flags[size_t(i)] == 0);
  }
  // A depth jump: the keypoints agree with both depths (a body that size could be there),
  // but the neighbours are 1 m nearer.
  std::vector<FrameFit> fits;
  std::vector<Frame> keep;
  std::vector<FrameEvidence> ev(5);
  for (int i = 0; i < 5; ++i) keep.emplace_back(i == 2 ? 5.0 : 4.0);
  for (int i = 0; i < 5; ++i) fits.push_back(keep[size_t(i)].fit), ev[size_t(i)].coco = keep[size_t(i)].coco;
  const std::vector<uint32_t> jump = judge_frames(fits, ev, K, 1.7);
  CHECK(jump[2] == kImplausibleDepth);
  CHECK(jump[1] == 0);
  // Keypoints not in pixels (a share of the image read as pixels, or garbage): a whole body
  // inside 2 px, fitted consistently 850 m away, in every frame. No detector sees a body
  // that small; every frame is flagged.
  std::vector<Frame> tiny;
  fits.clear();
  for (int i = 0; i < 5; ++i) tiny.emplace_back(850.0 + i);
  for (int i = 0; i < 5; ++i) fits.push_back(tiny[size_t(i)].fit), ev[size_t(i)].coco = tiny[size_t(i)].coco;
  for (uint32_t f : judge_frames(fits, ev, K, 1.7)) CHECK(f == kImplausibleDepth);
  // Facing over 20 frames: a steady turn of 25 degrees a frame (750 degrees/s at 30 frames/s,
  // faster than any CMU motion) is not flagged; a run of 5 frames turned round (a mirrored
  // stretch of keypoints) is, each of them, and nothing else.
  const auto facing = [&](const std::function<double(int)>& yaw) {
    std::vector<Frame> turn;
    std::vector<FrameFit> yawed;
    std::vector<FrameEvidence> e20(20);
    for (int i = 0; i < 20; ++i) turn.emplace_back(4.0);
    for (int i = 0; i < 20; ++i)
      turn[size_t(i)].fit.pose[1] = yaw(i), yawed.push_back(turn[size_t(i)].fit), e20[size_t(i)].coco = turn[size_t(i)].coco;
    return judge_frames(yawed, e20, K, 1.7);
  };
  for (uint32_t f : facing([](int i) { return 25 * M_PI / 180 * i; })) CHECK(f == 0);
  const std::vector<uint32_t> mirrored = facing([](int i) { return i >= 7 && i < 12 ? M_PI : 0.0; });
  for (int i = 0; i < 20; ++i) CHECK(mirrored[size_t(i)] == (i >= 7 && i < 12 ? kFacingFlip : 0u));
  // Depth levels over 40 frames (each frame's keypoints at its own depth, so that the size
  // rule agrees with every one): a run that steps 20 % away and back (another person, 0.85x
  // the subject's size, followed in its place) is flagged, each of its frames and nothing
  // else; a person walking from 3 to 5 m, a step with no way back, a run that does not come
  // back to the level before it, and a run longer than the frames around it are not.
  const auto levels = [&](const std::function<double(int)>& depth) {
    std::vector<Frame> at;
    std::vector<FrameFit> zs;
    std::vector<FrameEvidence> e40(40);
    for (int i = 0; i < 40; ++i) at.emplace_back(std::isnan(depth(i)) ? 4.0 : depth(i) + 0.01 * ((i * 7) % 3));
    for (int i = 0; i < 40; ++i) {
      at[size_t(i)].fit.ok = !std::isnan(depth(i));  // NaN: a frame without the subject
      zs.push_back(at[size_t(i)].fit), e40[size_t(i)].coco = at[size_t(i)].coco;
    }
    return judge_frames(zs, e40, K, 1.7);
  };
  struct Levels {
    const char* name;
    std::function<double(int)> depth;
    int flag_from, flag_to;  // frames [from, to) flagged, the others not
  };
  const Levels level_rows[] = {
      {"a stand-in in frames 15-24", [](int i) { return i >= 15 && i < 25 ? 4.0 / 0.85 : 4.0; }, 15, 25},
      {"a stand-in nearer, 3 frames", [](int i) { return i >= 20 && i < 23 ? 3.2 : 4.0; }, 20, 23},
      {"walking from 3 to 5 m", [](int i) { return 3.0 + 0.05 * i; }, 0, 0},
      {"one step, no way back", [](int i) { return i >= 20 ? 4.8 : 4.0; }, 0, 0},
      {"away and on further, not back", [](int i) { return i < 15   ? 4.0
                                                           : i < 25 ? 4.8
                                                                    : 5.8; }, 0, 0},
      {"a run longer than those around it", [](int i) { return i >= 8 && i < 32 ? 4.8 : 4.0; }, 0, 0},
      {"a stand-in across one skipped frame", [](int i) { return i == 15            ? NAN
                                                                 : i > 15 && i < 25 ? 4.8
                                                                                    : 4.0; }, 16, 25},
      {"out of view twice, back 0.8 m farther in between",
       [](int i) { return (i >= 12 && i < 16) || (i >= 24 && i < 28) ? NAN
                          : i >= 16 && i < 24                        ? 4.8
                                                                     : 4.0; }, 0, 0},
  };
  for (const Levels& r : level_rows) {
    INFO(r.name);
    const std::vector<uint32_t> f = levels(r.depth);
    for (int i = 0; i < 40; ++i) {
      INFO("frame " << i);
      CHECK((f[size_t(i)] & ~kSkipped) == (i >= r.flag_from && i < r.flag_to ? kImplausibleDepth : 0u));
    }
  }
  CHECK(flag_names(kSkipped | kOutsideView) == std::vector<std::string>{"skipped", "outside_view"});
  CHECK(flag_names(kFacingFlip) == std::vector<std::string>{"facing_flip"});
  CHECK(flag_names(kPartialBody) == std::vector<std::string>{"partial_body"});
}
