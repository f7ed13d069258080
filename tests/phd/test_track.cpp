// The subject tracker with other people of the subject's build in view (phd/data/track.h):
// a passer-by in front, the subject coming back in pieces, a detector's split. Synthetic
// people, COCO-17 pixels; the real recording's variants (tools/scripts/make_variant.py
// --passer) are the same cases.
#include <catch2/catch.hpp>

#include <algorithm>
#include <array>
#include <cmath>
#include <string>
#include <vector>

#include "phd/data/keypoints_io.h"
#include "phd/data/track.h"

using namespace phd;

namespace {

// A person's 17 points (x, y; visible or not), standing, its feet at y = 780, 590 px tall
// at scale 1, its centre line at x = 500 + dx.
struct Figure {
  float x[17], y[17];
  bool seen[17];
  explicit Figure(float dx = 0, float scale = 1, bool arms_up = false) {
    const float pts[17][2] = {{500, 200}, {510, 190}, {490, 190}, {522, 195}, {478, 195}, {560, 260}, {440, 260}, {575, 360}, {425, 360},
                              {580, 450}, {420, 450}, {540, 460}, {460, 460}, {545, 620}, {455, 620}, {548, 780}, {452, 780}};
    for (int k = 0; k < 17; ++k) {
      float px = pts[k][0], py = pts[k][1];
      if (arms_up && k >= 7 && k <= 10) px = k % 2 ? 600 + 20.f * (k - 7) : 400 - 20.f * (k - 8), py = k < 9 ? 200 : 110;
      x[k] = dx + 500 + scale * (px - 500), y[k] = 780 + scale * (py - 780), seen[k] = true;
    }
  }
  int count() const { return int(std::count(seen, seen + 17, true)); }
  // Its points inside the box (x0, y0, x1, y1) hidden (someone in front).
  void hide(const float box[4]) {
    for (int k = 0; k < 17; ++k)
      if (x[k] >= box[0] && x[k] <= box[2] && y[k] >= box[1] && y[k] <= box[3]) seen[k] = false;
  }
  void box(float b[4]) const {
    b[0] = b[1] = 1e9f, b[2] = b[3] = -1e9f;
    for (int k = 0; k < 17; ++k)
      if (seen[k]) b[0] = std::min(b[0], x[k]), b[1] = std::min(b[1], y[k]), b[2] = std::max(b[2], x[k]), b[3] = std::max(b[3], y[k]);
  }
  // mmpose-style JSON; `extra` is put into the object as it is (track ids).
  std::string json(const std::string& extra = "") const {
    std::string s = "{\"keypoints\": [";
    for (int k = 0; k < 17; ++k)
      s += (k ? ", " : "") + std::to_string(seen[k] ? x[k] : 0) + ", " + std::to_string(seen[k] ? y[k] : 0) + (seen[k] ? ", 0.9" : ", 0");
    return s + "], \"score\": 0.9" + extra + "}";
  }
};

// The people seen (2 points or more) as one frame's file.
Keypoints2D frame_of(const std::vector<Figure>& people, int f, const std::vector<std::string>& extra = {}) {
  std::string text;
  for (size_t i = 0; i < people.size(); ++i)
    if (people[i].count() >= 2) text += (text.empty() ? "" : ", ") + people[i].json(i < extra.size() ? extra[i] : "");
  return parse_keypoints("[" + text + "]", "f" + std::to_string(f));
}

// Whether the person chosen in frame f is `who`: every point seen where who's is.
bool chosen_is(const std::vector<Keypoints2D>& frames, size_t f, const Figure& who) {
  if (frames[f].subject < 0) return false;
  for (int k = 0; k < 17; ++k)
    if (frames[f].coco[3 * k + 2] > 0 && std::hypot(frames[f].coco[3 * k] - who.x[k], frames[f].coco[3 * k + 1] - who.y[k]) > 1)
      return false;
  return true;
}

}  // namespace

TEST_CASE("a passer-by hiding the subject down to two points loses it for those frames only", "[keypoints][track]") {
  // The subject stands at x = 0; a passer-by 1.4 times its size walks across in front of it
  // (in view from frame 5, 60 px a frame). Of the subject the detector sees its legs (frame
  // 10), its knees and ankles (11), one knee and one ankle (12), nothing (13-15), then the
  // whole body again. Followed from its last two points alone (a box 160 px tall, too few
  // points to compare), the whole body was never the subject's again.
  std::vector<Keypoints2D> frames;
  for (int f = 0; f < 25; ++f) {
    Figure subject(0), passer(-900 + 60.f * (f - 5), 1.4f);
    if (f < 5) passer.hide(std::array<float, 4>{-1e9f, -1e9f, 1e9f, 1e9f}.data());  // not yet in view
    const std::vector<int> seen = f == 10   ? std::vector<int>{11, 12, 13, 14, 15, 16}
                                  : f == 11 ? std::vector<int>{13, 14, 15, 16}
                                  : f == 12 ? std::vector<int>{14, 15}
                                            : std::vector<int>{};
    if (f >= 10 && f <= 15)
      for (int k = 0; k < 17; ++k) subject.seen[k] = std::find(seen.begin(), seen.end(), k) != seen.end();
    frames.push_back(frame_of({passer, subject}, f));
  }
  const TrackSummary s = track_subject(frames);
  for (size_t f = 0; f < frames.size(); ++f) {
    INFO("frame " << f);
    if (f >= 13 && f <= 15) {
      CHECK(s.lost[f]);  // the passer-by alone: never taken for the subject
    } else {
      CHECK(chosen_is(frames, f, Figure(0)));
    }
  }
}

TEST_CASE("the subject back in pieces, away from where it left, is the subject again", "[keypoints][track]") {
  // The subject at x = 0 in frames 0-9, then out of view; it comes back 400 px to the right
  // (too far for the frames it was away): three points of it in frame 15 (nose, a wrist, an
  // ankle: a box the body's size), its upper body in 17, the whole body from 18. The three
  // points started a track; the subject took the upper body, far enough by then, and that
  // track, born before the subject was seen again, took the whole body for good.
  std::vector<Keypoints2D> frames;
  auto only = [](Figure p, std::vector<int> keep) {
    for (int k = 0; k < 17; ++k) p.seen[k] = std::find(keep.begin(), keep.end(), k) != keep.end();
    return p;
  };
  const Figure there(400);
  for (int f = 0; f < 25; ++f) {
    const Figure seen = f < 10    ? Figure(0)
                        : f == 15 ? only(there, {0, 10, 15})
                        : f == 17 ? only(there, {0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10})
                        : f >= 18 ? there
                                  : only(there, {});
    frames.push_back(frame_of({seen}, f));
  }
  track_subject(frames);
  for (size_t f = 17; f < frames.size(); ++f) {
    INFO("frame " << f);
    CHECK(chosen_is(frames, f, there));
  }
}

TEST_CASE("a person seen once, long before, takes no part of the subject", "[keypoints][track]") {
  // The upper body of someone 400 px to the left in frame 2 only; in frame 25 the detector
  // splits the subject in two (upper and lower half). That person's track's tolerance had
  // widened with the 23 frames since to 1.6 of its box's diagonal: it took the subject's
  // upper half, and the subject was its legs alone that frame.
  std::vector<Keypoints2D> frames;
  for (int f = 0; f < 28; ++f) {
    Figure subject(0), upper(0), lower(0), stray(-400);
    for (int k = 0; k < 17; ++k) (k < 11 ? lower : upper).seen[k] = false, stray.seen[k] = k < 11;
    frames.push_back(f == 25 ? frame_of({upper, lower}, f) : f == 2 ? frame_of({subject, stray}, f) : frame_of({subject}, f));
  }
  track_subject(frames);
  for (size_t f = 0; f < frames.size(); ++f) {
    INFO("frame " << f);
    CHECK(chosen_is(frames, f, Figure(0)));
    CHECK(std::count_if(frames[f].coco + 2, frames[f].coco + 51, [&](const float& c) { return (&c - frames[f].coco) % 3 == 2 && c > 0; }) ==
          17);
  }
}
