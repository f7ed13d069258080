#include "phd/data/track.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include "phd/data/synth.h"

namespace phd {

double box_iou(const float a[4], const float b[4]) {
  const double x0 = std::max(a[0], b[0]), y0 = std::max(a[1], b[1]);
  const double x1 = std::min(a[0] + a[2], b[0] + b[2]), y1 = std::min(a[1] + a[3], b[1] + b[3]);
  const double inter = std::max(0.0, x1 - x0) * std::max(0.0, y1 - y0);
  const double uni = double(a[2]) * a[3] + double(b[2]) * b[3] - inter;
  return uni > 0 ? inter / uni : 0;
}

namespace {

// Mean distance of the COCO points seen in both, over the reference box's diagonal; +inf
// when fewer than 3 are shared.
double keypoint_distance(const Person& ref, const Person& c) {
  double sum = 0;
  int n = 0;
  for (int k = 0; k < smpl::kCocoKeypoints; ++k) {
    if (!(ref.coco[3 * k + 2] > 0) || !(c.coco[3 * k + 2] > 0)) continue;
    sum += std::hypot(double(ref.coco[3 * k] - c.coco[3 * k]), double(ref.coco[3 * k + 1] - c.coco[3 * k + 1]));
    ++n;
  }
  const double diag = std::hypot(double(ref.bbox[2]), double(ref.bbox[3]));
  return n >= 3 && diag > 0 ? sum / n / diag : INFINITY;
}

// The median of v (not empty; reordered).
double median(std::vector<double>& v) {
  std::nth_element(v.begin(), v.begin() + std::ptrdiff_t(v.size() / 2), v.end());
  return v[v.size() / 2];
}

// The sizes of the COCO points seen in both, in ref and in c: the median distance of those
// points from their median point; false when fewer than 3 are shared. A body whose legs
// leave the image (or come back) keeps the size of what is seen of it, where its box halves,
// and one stray point (a detector's point at x = 0) changes neither.
bool shared_sizes(const Person& ref, const Person& c, double* size_ref, double* size_c) {
  std::vector<int> shared;
  for (int k = 0; k < smpl::kCocoKeypoints; ++k)
    if (ref.coco[3 * k + 2] > 0 && c.coco[3 * k + 2] > 0) shared.push_back(k);
  if (shared.size() < 3) return false;
  auto size = [&](const Person& p) {
    std::vector<double> x, y, d;
    for (int k : shared) x.push_back(p.coco[3 * k]), y.push_back(p.coco[3 * k + 1]);
    const double mx = median(x), my = median(y);
    for (int k : shared) d.push_back(std::hypot(p.coco[3 * k] - mx, p.coco[3 * k + 1] - my));
    return median(d);
  };
  *size_ref = size(ref), *size_c = size(c);
  return true;
}

// How likely p is the subject when nothing says: confident and large (near). Confident: the
// detector's score, else the mean confidence of the points seen (a body whose legs are out of
// the image is no less sure of what it shows). Large: its box's height, or 4 x its shoulder
// width where that is more (the shoulders span about a quarter of the height: a body cut at
// the waist keeps its scale). By the box alone, and the mean over all 17 points, a desk
// video's subject lost to a full-body bystander twice as far away (Pose2Sim with the legs
// dropped: the bystander fitted 3.3 m too far, unflagged).
double choice_value(const Person& p) {
  double conf = p.score;
  if (!p.detector_score) {
    double sum = 0;
    int n = 0;
    for (int k = 0; k < smpl::kCocoKeypoints; ++k)
      if (p.coco[3 * k + 2] > 0) sum += p.coco[3 * k + 2], ++n;
    conf = n ? sum / n : 0;
  }
  double size = p.bbox[3];
  const float *l = p.coco + 3 * 5, *r = p.coco + 3 * 6;
  const float seen = confident_min(p.coco);
  if (l[2] >= seen && r[2] >= seen) size = std::max(size, 4 * std::hypot(double(l[0] - r[0]), double(l[1] - r[1])));
  return conf * size;
}

// The first choice in frame f, or -1.
int initial_choice(const Keypoints2D& f, const TrackOptions& opt) {
  int best = -1;
  double best_value = -INFINITY;
  for (size_t i = 0; i < f.people.size(); ++i) {
    const Person& p = f.people[i];
    double v;
    if (opt.person_index >= 0) {
      v = p.index == opt.person_index ? 1 : -INFINITY;
    } else if (opt.has_box) {
      const float box[4] = {opt.box[0], opt.box[1], opt.box[2] - opt.box[0], opt.box[3] - opt.box[1]};
      v = box_iou(box, p.bbox);
      if (!(v > 0)) v = -INFINITY;
    } else {
      v = choice_value(p);
    }
    if (v > best_value) best_value = v, best = int(i);
  }
  return best_value > -INFINITY ? best : -1;
}

// How well candidate c continues ref (lower is better); +inf when it does not qualify. The
// sizes compared are the boxes' heights, or with `shared` the sizes of the points seen in
// both (where at least 3 are).
double continuation_cost(const Person& ref, const Person& c, double max_d, const TrackOptions& opt, bool shared = false) {
  double h0 = ref.bbox[3], h1 = c.bbox[3];
  if (!shared || !shared_sizes(ref, c, &h0, &h1)) h0 = ref.bbox[3], h1 = c.bbox[3];
  h0 = std::max(1.0, h0), h1 = std::max(1.0, h1);
  if (std::max(h0 / h1, h1 / h0) > opt.max_height_ratio) return INFINITY;
  const double iou = box_iou(ref.bbox, c.bbox), d = keypoint_distance(ref, c);
  if (iou < opt.min_iou && !(d <= max_d)) return INFINITY;
  return std::min(d, 10.0) - iou;
}

// Two detections of one body split in two (the detector's limbs assigned to two people):
// per point the more confident, the box of the union. Used only when no single candidate
// continues the subject.
Person merged(const Person& a, const Person& b) {
  Person m = a;
  for (int k = 0; k < smpl::kCocoKeypoints; ++k)
    if (b.coco[3 * k + 2] > m.coco[3 * k + 2]) std::copy(b.coco + 3 * k, b.coco + 3 * k + 3, m.coco + 3 * k);
  for (int k = 0; k < kFeet; ++k)
    if (b.feet[3 * k + 2] > m.feet[3 * k + 2]) std::copy(b.feet + 3 * k, b.feet + 3 * k + 3, m.feet + 3 * k);
  const float x0 = std::min(a.bbox[0], b.bbox[0]), y0 = std::min(a.bbox[1], b.bbox[1]);
  const float x1 = std::max(a.bbox[0] + a.bbox[2], b.bbox[0] + b.bbox[2]), y1 = std::max(a.bbox[1] + a.bbox[3], b.bbox[1] + b.bbox[3]);
  m.bbox[0] = x0, m.bbox[1] = y0, m.bbox[2] = x1 - x0, m.bbox[3] = y1 - y0;
  m.detector_bbox = false;
  m.score = std::max(a.score, b.score);
  return m;
}

// A person followed from frame to frame: the subject or someone else in view. `vx, vy`: the
// box centre's motion per frame between its last two sightings (0 after one).
struct Track {
  Person last;
  int last_seen = 0;
  double vx = 0, vy = 0;
  int born = 0;  // the frame of its first sighting
};
Track new_track(const Person& p, int frame) { return Track{p, frame, 0, 0, frame}; }

// Where t's person is expected `gap` frames after it was last seen: its points and box moved
// by its motion, for at most kPredictFrames frames (a person who stops does not fly on).
constexpr int kPredictFrames = 3;
Person predicted(const Track& t, int gap) {
  Person p = t.last;
  const double n = std::min(gap, kPredictFrames);
  const float dx = float(t.vx * n), dy = float(t.vy * n);
  for (int k = 0; k < smpl::kCocoKeypoints; ++k) p.coco[3 * k] += dx, p.coco[3 * k + 1] += dy;
  p.bbox[0] += dx, p.bbox[1] += dy;
  return p;
}

// The motion per frame: the median shift of the COCO points seen in both sightings (one
// stray point, or limbs leaving the image, move the box but not the person), else of the box
// centre.
void update(Track& t, const Person& p, int frame) {
  const int gap = frame - t.last_seen;
  std::vector<double> dx, dy;
  for (int k = 0; k < smpl::kCocoKeypoints; ++k)
    if (t.last.coco[3 * k + 2] > 0 && p.coco[3 * k + 2] > 0)
      dx.push_back(p.coco[3 * k] - t.last.coco[3 * k]), dy.push_back(p.coco[3 * k + 1] - t.last.coco[3 * k + 1]);
  if (dx.size() >= 3) {
    t.vx = median(dx) / gap;
    t.vy = median(dy) / gap;
  } else {
    t.vx = (p.bbox[0] + 0.5 * p.bbox[2] - t.last.bbox[0] - 0.5 * t.last.bbox[2]) / gap;
    t.vy = (p.bbox[1] + 0.5 * p.bbox[3] - t.last.bbox[1] - 0.5 * t.last.bbox[3]) / gap;
  }
  t.last = p;
  t.last_seen = frame;
}

// The tolerance on the keypoint distance after `gap` frames unseen.
double max_distance(int gap, const TrackOptions& opt) { return opt.max_distance * (1 + opt.widen_per_frame * std::max(0, gap - 1)); }

// A candidate within this much cost of another track's claim on it could be either person.
constexpr double kAmbiguous = 0.15;
// A detection overlapping the subject's box by more than this is the subject's again.
constexpr double kDuplicateIou = 0.5;
// Others' tracks unseen for longer than this are forgotten.
constexpr int kForgetFrames = 30;

// Frame f's candidates given to the tracks (tracks[0] the subject): the pair of least cost
// first, each track and candidate at most once (ties to the lower indices: deterministic).
// Returns the subject's candidate, or -1 when it has none, or when the candidate it took
// continues another track nearly as well (a bystander crossing in front of the subject: no
// frame can tell them apart, so neither is taken as the subject). A merged pair of the
// unclaimed candidates may continue the subject (appended to f.people).
int associate(Keypoints2D& f, std::vector<Track>& tracks, Track& subject_before, int frame, const TrackOptions& opt) {
  const size_t nt = tracks.size(), nc = f.people.size();
  std::vector<double> cost(nt * nc, INFINITY);  // from where each person is expected
  // The tolerance widens with the frames since the track's last sighting (`seen`).
  const auto costs_from = [&](const Track& track, int seen, double* row) {
    const Person ref = predicted(track, frame - track.last_seen);
    for (size_t c = 0; c < nc; ++c) row[c] = continuation_cost(ref, f.people[c], max_distance(frame - seen, opt), opt);
  };
  for (size_t t = 0; t < nt; ++t) costs_from(tracks[t], tracks[t].last_seen, cost.data() + t * nc);  // (a frame with nobody: no row)
  // The subject may also continue its sighting before the last: the last may have been
  // someone else taken for it (a frame spliced in from another video, the subject hidden
  // behind a look-alike), and followed from there the subject was lost for good.
  std::vector<double> before(nc, INFINITY);
  if (subject_before.last_seen >= 0) costs_from(subject_before, tracks[0].last_seen, before.data());
  const std::vector<double> from_last(cost.begin(), cost.begin() + std::ptrdiff_t(nc));
  for (size_t c = 0; c < nc; ++c) cost[c] = std::min(cost[c], before[c]);
  std::vector<int> of_track(nt, -1), of_candidate(nc, -1);
  for (;;) {
    size_t bt = 0, bc = 0;
    double best = INFINITY;
    for (size_t t = 0; t < nt; ++t)
      for (size_t c = 0; c < nc; ++c)
        if (of_track[t] < 0 && of_candidate[c] < 0 && cost[t * nc + c] < best) best = cost[t * nc + c], bt = t, bc = c;
    if (!(best < INFINITY)) break;
    of_track[bt] = int(bc), of_candidate[bc] = int(bt);
  }
  // A track born after the subject was last seen never stood beside it: it may be the
  // subject itself, come back in part first (walking into the image: a knee, then the leg,
  // then the body), so it neither makes the subject doubtful nor keeps its candidate from it.
  auto newcomer = [&](int t) { return t > 0 && tracks[size_t(t)].born > tracks[0].last_seen; };
  int subject = of_track[0];
  if (subject >= 0) {
    // Another person's track that continues the subject's candidate nearly as well, moving
    // on as it moved or stopped where it was last seen (a bystander who stops in front of
    // the subject), makes the frame doubtful.
    const size_t c = size_t(subject);
    for (size_t t = 1; t < nt; ++t) {
      if (newcomer(int(t))) continue;
      const double stopped = continuation_cost(tracks[t].last, f.people[c], max_distance(frame - tracks[t].last_seen, opt), opt);
      if (std::min(cost[t * nc + c], stopped) < cost[c] + kAmbiguous) {
        // Either person may be the one seen: the other's track waits there, standing
        // (its last sighting's time kept, so that a long doubt ends with it forgotten).
        subject = -1;
        tracks[t].last = f.people[c];
        tracks[t].vx = tracks[t].vy = 0;
      }
    }
  }
  std::vector<bool> ended(nt, false);
  if (of_track[0] < 0) {
    // Two unclaimed detections of one body split in two (upper and lower half, say).
    const int gap = frame - tracks[0].last_seen;
    const Person ref = predicted(tracks[0], gap);
    const double d = max_distance(gap, opt);
    double best = INFINITY;
    Person pair;
    int halves[2] = {-1, -1};
    // Both halves must lie on the subject's points: a bystander is no half of it.
    auto free = [&](size_t i) { return of_candidate[i] < 0 || newcomer(of_candidate[i]); };
    auto on_subject = [&](size_t i) { return free(i) && keypoint_distance(ref, f.people[i]) <= d; };
    for (size_t i = 0; i < nc; ++i)
      for (size_t j = i + 1; j < nc; ++j) {
        if (!on_subject(i) || !on_subject(j)) continue;
        const Person m = merged(f.people[i], f.people[j]);
        const double c = continuation_cost(ref, m, d, opt);
        if (c < best) best = c, pair = m, halves[0] = int(i), halves[1] = int(j);
      }
    if (best < INFINITY) {
      f.people.push_back(pair);
      subject = int(f.people.size()) - 1;
    }
    // Else one whose box is shorter or taller than the subject's but whose points are the
    // subject's, at its scale: the legs left the image (a person walking towards the
    // camera), or came back.
    int single = -1;
    for (size_t c = 0; c < nc && subject < 0; ++c) {
      const double cost_c = !free(c) ? INFINITY : continuation_cost(ref, f.people[c], d, opt, true);
      if (cost_c < best) best = cost_c, single = int(c);
    }
    if (subject < 0) subject = single, halves[0] = single, halves[1] = -1;
    // A newcomer whose candidate the subject took was the subject: its track ends here.
    for (size_t t = 1; t < nt; ++t)
      if (of_track[t] >= 0 && (of_track[t] == halves[0] || of_track[t] == halves[1])) ended[t] = true, of_track[t] = -1;
  }
  // Every track that took a candidate moves on (the subject's only when taken as such);
  // candidates nobody claimed start tracks of their own, but for a second detection of the
  // subject (a detector's duplicate, or part of the body) on the subject's box.
  if (subject >= 0) {
    const Track last = tracks[0];
    if (subject < int(nc) && before[size_t(subject)] < INFINITY && !(from_last[size_t(subject)] <= before[size_t(subject)]))
      tracks[0] = subject_before;  // continued from the sighting before the last
    subject_before = last;
    update(tracks[0], f.people[size_t(subject)], frame);
  }
  for (size_t t = 1; t < nt; ++t)
    if (of_track[t] >= 0) update(tracks[t], f.people[size_t(of_track[t])], frame);
  for (size_t c = 0; c < nc; ++c)
    if (of_candidate[c] < 0 && !(box_iou(f.people[c].bbox, tracks[0].last.bbox) > kDuplicateIou))
      tracks.push_back(new_track(f.people[c], frame));
  for (size_t t = nt; t-- > 1;)
    if (ended[t]) tracks.erase(tracks.begin() + std::ptrdiff_t(t));
  return subject;
}

}  // namespace

TrackSummary track_subject(std::vector<Keypoints2D>& frames, const TrackOptions& opt) {
  TrackSummary s;
  s.lost.assign(frames.size(), false);
  size_t f = 0;
  for (; f < frames.size(); ++f) {
    const int c = initial_choice(frames[f], opt);
    frames[f].select(c);
    if (c >= 0) {
      s.first = int(f);
      s.chosen = c;
      break;
    }
  }
  if (s.first < 0 && (opt.person_index >= 0 || opt.has_box))
    throw std::invalid_argument(opt.person_index >= 0 ? "--person-index " + std::to_string(opt.person_index) + ": no frame has that person"
                                                      : std::string("--person-box: no person overlaps it in any frame"));
  if (s.first < 0) return s;
  std::vector<Track> tracks{new_track(frames[f].people[size_t(s.chosen)], int(f))};
  Track subject_before{Person{}, -1};  // the subject's sighting before its last (last_seen -1: none)
  for (size_t i = 0; i < frames[f].people.size(); ++i)
    if (int(i) != s.chosen && !(box_iou(frames[f].people[i].bbox, tracks[0].last.bbox) > kDuplicateIou))
      tracks.push_back(new_track(frames[f].people[i], int(f)));
  for (++f; f < frames.size(); ++f) {
    const int c = associate(frames[f], tracks, subject_before, int(f), opt);
    frames[f].select(c);
    if (c < 0 && !frames[f].people.empty()) {
      s.lost[f] = true;
      ++s.lost_frames;
    }
    // Forget the others' tracks long unseen (the subject's is kept, its tolerance widening).
    tracks.erase(std::remove_if(tracks.begin() + 1, tracks.end(), [&](const Track& t) { return int(f) - t.last_seen > kForgetFrames; }),
                 tracks.end());
  }
  return s;
}

}  // namespace phd
