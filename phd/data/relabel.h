// phd/data/relabel.h — a detector's left/right mix-ups, undone from the frames around them.
//
// Detectors confuse left and right now and then: one frame's knees or ankles change places
// (OpenPose in side views above all), or the whole body comes out mirrored. The fit follows
// the labels, so one such frame crosses the legs or turns the body round. Over a video the
// labels are told by continuity: a point moves little from one frame to the next, and a
// frame whose left knee sits where the right one was in the frames before and after, and the
// other way round, has the two swapped.
//
// Each part (the face's eyes and ears, the shoulders, the hips, the elbows, the wrists, the
// knees, the ankles with the feet) is decided on its own, over the frames where any of its
// points is seen: a two-state path (as detected, swapped) of least cost by dynamic
// programming, where the cost of two neighbouring frames is the distance each point moves
// between them (in the subject's box diagonals, at most `cap` a point, so one wild point
// decides nothing) and a swapped frame costs `penalty` per left/right pair of the part (the
// detector is right most of the time: a mirrored whole video stays as it is). Legs that cross
// or touch (a side view, feet together) cost about the same either way and keep their labels.
// A run of frames without the part longer than max_gap, or a gap in the frame numbers, starts
// the path afresh.
#pragma once

#include <cstdint>
#include <vector>

#include "phd/data/keypoints_io.h"

namespace phd {

enum SwapPart : int { kSwapFace, kSwapShoulders, kSwapHips, kSwapElbows, kSwapWrists, kSwapKnees, kSwapAnkles, kSwapPartCount };
const char* swap_part_name(int part);  // "face", "shoulders", ..., "ankles" (with the feet)

struct RelabelOptions {
  // Per swapped left/right pair seen in the frame, in box diagonals. Against the truth's
  // projections on the 16 synthetic subjects of bench/cmu-val and the tuning set (960 frames,
  // cameras 3-10 m away, a detector's swap in 1 % of frames): 0.05 swapped 6 of the true swaps
  // back and 9 right labels wrongly (knees on a running clip 30-60 px off), 0.07 6 and 3, 0.1 4
  // and 1 (hips whose two labels are 5 px from equally likely), 0.15 4 and 0; the true swaps
  // kept at 0.1 have the two labels within 20 px of each other (a far subject's knees). On the
  // Pose2Sim recording (200 real frames) none is swapped at any of these; with 13 of its 100
  // frames swapped per camera (whole legs, ankles, arms, a mirrored body), all 13 frames are
  // found (every part but one knee pair, and on one camera the faces of 3 mirrored frames).
  double penalty = 0.1;
  double cap = 0.3;  // a point's move between two frames counts at most this much
  int max_gap = 3;   // frames in a row without the part that end its path
};

// Swaps back, in place, the parts whose labels the frames around them contradict (the
// subject's coco and feet; the frames' people stay as read). breaks[i] != 0: frame i starts
// afresh (a gap in the frame numbers; may be empty). Returns per frame the parts swapped, bit
// p for SwapPart p. Frames without a subject (subject < 0) are left alone.
std::vector<uint32_t> fix_left_right_swaps(std::vector<Keypoints2D>& frames, const std::vector<uint8_t>& breaks,
                                           const RelabelOptions& opt = {});

}  // namespace phd
