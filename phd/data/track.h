// phd/data/track.h — which detected person is the subject, frame by frame.
//
// The subject is chosen once, in the first frame with anyone in it: the person given by
// --person-index (its place in the file) or --person-box (the most overlapping), else the
// most confident and largest (score x box height). From then on every person in view is
// followed (the subject and the others, each a track): in every later frame the candidates
// go to the tracks that they continue best, the pair of least cost first, where a candidate
// continues a track when it overlaps the box where that person is expected (its last box
// moved by its motion per frame, for at most 3 frames) by IoU or lies close to its
// keypoints (mean distance over the points seen in both, as a share of the box diagonal),
// of similar size (the spread of the points seen in both: a body whose legs leave the image
// is the same body; the boxes' heights when fewer than 3 are shared), its motion the median
// shift of those points (one stray point moves the box, not the person); the subject's
// tolerance widens slowly with the frames since it was last seen (others' for 3 frames at
// most). A track is expected from its last sighting and, when that was a fragment of the body
// (fewer than half the points it had shown: two points of a body a passer-by hides), from its
// last whole one too. So a bystander walking in front of the subject keeps its own track and
// is not taken for the subject, and when both stand at one place (a candidate that
// continues another track nearly as well, moving on or stopped where it was last seen)
// the frame has no subject. A track never seen beside the subject (born while it was
// unseen, and not seen with it since) may be the subject itself coming back in part (a knee,
// then the leg, then the body): it neither makes the subject doubtful nor keeps a candidate
// from it, and its track ends when the subject takes its candidate. When no single
// candidate continues the subject, two unclaimed ones merged (a body the detector split in
// two, upper and lower half) may: the merged person is appended to the frame's people, and
// its halves start no tracks. A second detection on the subject's box starts no track of its
// own. A frame where no candidate qualifies has no subject (flagged subject_lost by the
// caller): the subject is never swapped for a bystander. The subject may also continue its
// sighting before the last (the last may have been someone else taken for it: a frame
// spliced in from another video).
// Deterministic, one pass.
#pragma once

#include <string>
#include <vector>

#include "phd/data/keypoints_io.h"

namespace phd {

struct TrackOptions {
  int person_index = -1;  // >= 0: the subject is this person of the first frame that has it
  bool has_box = false;   // the subject is the person overlapping box most (x0, y0, x1, y1)
  float box[4] = {0, 0, 0, 0};
  double min_iou = 0.3;           // overlap with the last seen box that keeps a candidate
  double max_distance = 0.25;     // or mean keypoint distance / box diagonal at most this
  double widen_per_frame = 0.25;  // max_distance grows by this share per frame since last seen
  double max_height_ratio = 1.6;  // the sizes (of the points seen in both, else the boxes' heights) differ by at most this factor
};

struct TrackSummary {
  int first = -1;          // the frame where the subject was chosen (-1: nobody anywhere)
  int chosen = -1;         // its index among that frame's people
  std::vector<bool> lost;  // per frame: people present, none of them the subject
  int lost_frames = 0;
};

// Selects the subject in every frame (Keypoints2D::select). Throws std::invalid_argument
// when --person-index / --person-box name nobody in any frame.
TrackSummary track_subject(std::vector<Keypoints2D>& frames, const TrackOptions& opt = {});

// IoU of two x, y, w, h boxes.
double box_iou(const float a[4], const float b[4]);

}  // namespace phd
