// Left/right swaps undone over a video (phd/data/relabel.h): a walker seen from the side,
// three-quarter view, whose legs and arms cross twice a stride, with a detector's swaps put in; and the videos
// whose labels must stay as they are (clean, turning round, mirrored throughout, after a gap).
#include <catch2/catch.hpp>

#include <cmath>
#include <vector>

#include "phd/data/relabel.h"

using namespace phd;

namespace {

constexpr double kPi = 3.14159265358979323846;

// Frame t of a walker crossing the image in a three-quarter view (a 20-frame stride): left and right
// legs and arms swing in opposite phase, crossing each other twice a stride; the hips and
// shoulders 12 px apart. turn > 0: the body turns round about the vertical instead, by turn
// radians a frame (its left and right change sides through a side view).
Keypoints2D walker(int t, double turn = 0) {
  Keypoints2D f;
  f.subject = 0;
  const double cx = 300 + 6 * t, w = 2 * kPi / 20 * t;
  const double width = turn > 0 ? std::cos(turn * t) : 1;  // the left side's x offset, in shares of 60 px (a three-quarter view)
  const auto set = [&](float* p, double x, double y) { p[0] = float(x), p[1] = float(y), p[2] = 0.9f; };
  const double sw = turn > 0 ? 0 : 1;  // no swing while turning
  set(f.coco + 0, cx + 20, 150);       // nose
  for (int side = 0; side < 2; ++side) {
    const double s = side == 0 ? 1 : -1, off = s * 60 * width, swing = s * sw * std::sin(w);
    set(f.coco + 3 * (1 + side), cx + 15 + 0.3 * off, 140);            // eyes
    set(f.coco + 3 * (3 + side), cx + 0.6 * off, 145);                 // ears
    set(f.coco + 3 * (5 + side), cx + off, 220);                       // shoulders
    set(f.coco + 3 * (7 + side), cx + off - 50 * swing, 330);          // elbows
    set(f.coco + 3 * (9 + side), cx + off - 90 * swing, 430);          // wrists
    set(f.coco + 3 * (11 + side), cx + 0.8 * off, 450);                // hips
    set(f.coco + 3 * (13 + side), cx + 0.8 * off + 70 * swing, 600);   // knees
    set(f.coco + 3 * (15 + side), cx + 0.8 * off + 130 * swing, 750);  // ankles
    for (int k = 0; k < 3; ++k)                                        // big toe, small toe, heel
      set(f.feet + 3 * (3 * side + k), cx + 0.8 * off + 130 * swing + (k == 2 ? -20 : 30), 770);
  }
  f.bbox[0] = float(cx - 150), f.bbox[1] = 100, f.bbox[2] = 300, f.bbox[3] = 700;
  return f;
}

std::vector<Keypoints2D> walk(int n, double turn = 0) {
  std::vector<Keypoints2D> v;
  for (int t = 0; t < n; ++t) v.push_back(walker(t, turn));
  return v;
}

// The points of a part (coco indices; 17-22 the feet), left then right.
std::vector<std::pair<int, int>> pairs_of(int part) {
  switch (part) {
    case kSwapFace: return {{1, 2}, {3, 4}};
    case kSwapShoulders: return {{5, 6}};
    case kSwapHips: return {{11, 12}};
    case kSwapElbows: return {{7, 8}};
    case kSwapWrists: return {{9, 10}};
    case kSwapKnees: return {{13, 14}};
    default: return {{15, 16}, {17, 20}, {18, 21}, {19, 22}};
  }
}

float* pt(Keypoints2D& f, int p) { return p < 17 ? f.coco + 3 * p : f.feet + 3 * (p - 17); }

void swap_parts(Keypoints2D& f, uint32_t mask) {
  for (int part = 0; part < kSwapPartCount; ++part)
    if (mask & (1u << part))
      for (auto q : pairs_of(part)) std::swap_ranges(pt(f, q.first), pt(f, q.first) + 3, pt(f, q.second));
}

bool same_points(const Keypoints2D& a, const Keypoints2D& b) {
  for (int i = 0; i < 51; ++i)
    if (a.coco[i] != b.coco[i]) return false;
  for (int i = 0; i < kFeet * 3; ++i)
    if (a.feet[i] != b.feet[i]) return false;
  return true;
}

constexpr uint32_t kLeg = (1u << kSwapKnees) | (1u << kSwapAnkles);
constexpr uint32_t kArm = (1u << kSwapElbows) | (1u << kSwapWrists);
constexpr uint32_t kBody = (1u << kSwapPartCount) - 1;

}  // namespace

TEST_CASE("relabel: a detector's left/right swaps are swapped back, and only those", "[keypoints][relabel]") {
  const std::vector<Keypoints2D> clean = walk(40);
  struct Row {
    const char* name;
    std::vector<std::pair<int, uint32_t>> swaps;  // frame, parts
  };
  // Each swap where the part's two sides are well apart (a pair crossing, or the legs
  // together, looks the same either way: its labels are kept, right or wrong).
  const std::vector<Row> rows = {
      {"none", {}},
      {"one frame's legs", {{5, kLeg}}},
      {"one frame's ankles and feet", {{12, 1u << kSwapAnkles}}},
      {"one frame's knees", {{8, 1u << kSwapKnees}}},
      {"one frame's arms", {{20, kArm}}},
      {"a mirrored body", {{30, kBody}}},
      {"two frames' legs in a row", {{4, kLeg}, {5, kLeg}}},
      {"the first frame's legs", {{0, kLeg}}},
      {"the last frame's arms", {{39, kArm}}},
  };
  for (const Row& row : rows) {
    DYNAMIC_SECTION(row.name) {
      std::vector<Keypoints2D> frames = clean;
      std::vector<uint32_t> expect(frames.size(), 0);
      for (auto s : row.swaps) swap_parts(frames[size_t(s.first)], s.second), expect[size_t(s.first)] = s.second;
      const std::vector<uint32_t> got = fix_left_right_swaps(frames, {});
      for (size_t i = 0; i < frames.size(); ++i) {
        INFO("frame " << i);
        CHECK(got[i] == expect[i]);
        CHECK(same_points(frames[i], clean[i]));
      }
    }
  }
}

TEST_CASE("relabel: labels that move continuously stay as they are", "[keypoints][relabel]") {
  SECTION("a body turning round: left and right change sides through a side view") {
    std::vector<Keypoints2D> frames = walk(40, kPi / 30);
    const std::vector<Keypoints2D> before = frames;
    for (uint32_t m : fix_left_right_swaps(frames, {})) CHECK(m == 0);
    for (size_t i = 0; i < frames.size(); ++i) CHECK(same_points(frames[i], before[i]));
  }
  SECTION("a video mirrored throughout (a subject with its back to the camera, say)") {
    std::vector<Keypoints2D> frames = walk(40);
    for (Keypoints2D& f : frames) swap_parts(f, kBody);
    for (uint32_t m : fix_left_right_swaps(frames, {})) CHECK(m == 0);
  }
  SECTION("after a gap in the frame numbers the labels start afresh") {
    std::vector<Keypoints2D> frames = walk(40);
    for (size_t i = 20; i < frames.size(); ++i) swap_parts(frames[i], kLeg);  // from the gap on, the other labels
    std::vector<uint8_t> breaks(frames.size(), 0);
    breaks[20] = 1;
    for (uint32_t m : fix_left_right_swaps(frames, breaks)) CHECK(m == 0);
  }
  SECTION("one wild point decides nothing, and frames without the subject are left alone") {
    std::vector<Keypoints2D> frames = walk(40);
    frames[10].coco[3 * 15] = 0, frames[10].coco[3 * 15 + 1] = 0;  // the left ankle at the image's corner
    frames[11].subject = -1;
    for (int i = 0; i < 51; ++i) frames[11].coco[i] = 0;
    for (int i = 0; i < kFeet * 3; ++i) frames[11].feet[i] = 0;
    const std::vector<Keypoints2D> before = frames;
    for (uint32_t m : fix_left_right_swaps(frames, {})) CHECK(m == 0);
    for (size_t i = 0; i < frames.size(); ++i) CHECK(same_points(frames[i], before[i]));
  }
  SECTION("a swap across frames missing in between is still found (up to max_gap of them)") {
    std::vector<Keypoints2D> frames = walk(40);
    for (int i : {22, 23}) {  // two frames without anyone
      frames[size_t(i)].subject = -1;
      for (float& v : frames[size_t(i)].coco) v = 0;
      for (float& v : frames[size_t(i)].feet) v = 0;
    }
    const std::vector<Keypoints2D> clean = frames;
    swap_parts(frames[24], kLeg);
    const std::vector<uint32_t> got = fix_left_right_swaps(frames, {});
    CHECK(got[24] == kLeg);
    CHECK(same_points(frames[24], clean[24]));
  }
}
