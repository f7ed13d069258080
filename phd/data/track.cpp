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

// The COCO points seen.
int seen_points(const Person& p) {
  int n = 0;
  for (int k = 0; k < smpl::kCocoKeypoints; ++k) n += p.coco[3 * k + 2] > 0;
  return n;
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
  if (b.head_top[2] > m.head_top[2]) std::copy(b.head_top, b.head_top + 3, m.head_top);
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
  // Its last sighting that was no fragment of it (a fragment: fewer than half the points of
  // the most it showed since kForgetFrames frames before its last whole sighting): two
  // points of a body that a passer-by hides say little of where the rest is, or of its size
  // (followed from them alone the subject was lost for good once the passer-by had gone).
  // With the motion it had then.
  Person whole;
  int whole_seen = 0, most = 0;
  double whole_vx = 0, whole_vy = 0;
  bool beside = false;  // seen in a frame where the subject was too
};
Track new_track(const Person& p, int frame, bool beside) {
  Track t;
  t.last = t.whole = p;
  t.last_seen = t.whole_seen = t.born = frame;
  t.most = seen_points(p);
  t.beside = beside;
  return t;
}

// Where a person seen at p is expected `gap` frames later: its points and box moved by its
// motion, for at most kPredictFrames frames (a person who stops does not fly on).
constexpr int kPredictFrames = 3;
Person moved(Person p, double vx, double vy, int gap) {
  const double n = std::min(gap, kPredictFrames);
  const float dx = float(vx * n), dy = float(vy * n);
  for (int k = 0; k < smpl::kCocoKeypoints; ++k) p.coco[3 * k] += dx, p.coco[3 * k + 1] += dy;
  p.bbox[0] += dx, p.bbox[1] += dy;
  return p;
}

// Others' tracks unseen for longer than this are forgotten; a track's whole sighting is
// used for as long.
constexpr int kForgetFrames = 30;

// A sighting moved to where the person is expected, and the frames since it.
struct Ref {
  Person p;
  int gap;
};
// Where t's person is expected in `frame`: from its last sighting, and from its last whole
// one when the last was a fragment.
std::vector<Ref> expected(const Track& t, int frame) {
  std::vector<Ref> r{{moved(t.last, t.vx, t.vy, frame - t.last_seen), frame - t.last_seen}};
  if (t.whole_seen != t.last_seen && frame - t.whole_seen <= kForgetFrames)
    r.push_back({moved(t.whole, t.whole_vx, t.whole_vy, frame - t.whole_seen), frame - t.whole_seen});
  return r;
}

// How well c continues the track seen at refs: the best of its references (+inf when none
// qualifies).
double track_cost(const std::vector<Ref>& refs, const Person& c, double max_d, const TrackOptions& opt, bool shared = false) {
  double cost = INFINITY;
  for (const Ref& r : refs) cost = std::min(cost, continuation_cost(r.p, c, max_d, opt, shared));
  return cost;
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
  const int n = seen_points(p);
  if (frame - t.whole_seen > kForgetFrames) t.most = n;  // it is seen so now
  if (2 * n >= t.most) t.whole = p, t.whole_seen = frame, t.whole_vx = t.vx, t.whole_vy = t.vy, t.most = std::max(t.most, n);
}

// The tolerance on the keypoint distance after `gap` frames unseen.
double max_distance(int gap, const TrackOptions& opt) { return opt.max_distance * (1 + opt.widen_per_frame * std::max(0, gap - 1)); }

// A candidate within this much cost of another track's claim on it could be either person.
constexpr double kAmbiguous = 0.15;
// A detection overlapping the subject's box by more than this is the subject's again.
constexpr double kDuplicateIou = 0.5;

// Frame f's candidates given to the tracks (tracks[0] the subject), see associate().
class Association {
 public:
  Association(Keypoints2D& f, std::vector<Track>& tracks, Track& before, int frame, const TrackOptions& opt)
      : f_(f), tracks_(tracks), before_(before), frame_(frame), opt_(opt), nt_(tracks.size()), nc_(f.people.size()) {}
  int run() {
    costs();
    pair_up();
    subject_ = of_track_[0];
    if (subject_ >= 0) doubt();
    if (of_track_[0] < 0) from_parts();
    commit();
    return subject_;
  }

 private:
  // A track never seen beside the subject (born while the subject was unseen, and not seen
  // with it since) may be the subject itself, come back in part first (walking into the
  // image: a knee, then the leg, then the body), so it neither makes the subject doubtful
  // nor keeps its candidate from it. (By its birth alone, a track of the subject's first fragment back outlived the subject's
  // return through another and took its candidate for good.)
  bool newcomer(int t) const {
    const Track& k = tracks_[size_t(t)];
    return t > 0 && !k.beside;
  }
  // The tolerance widens with the frames since the track's last sighting (`seen`); others'
  // for at most kPredictFrames frames (a track seen once, 30 frames before, took the
  // subject's upper half, where the detector had split it in two).
  double tolerance(size_t t, int seen) const {
    return max_distance(t == 0 ? frame_ - seen : std::min(frame_ - seen, kPredictFrames + 1), opt_);
  }
  void costs();
  void pair_up();
  void doubt();
  void from_parts();
  void commit();

  Keypoints2D& f_;
  std::vector<Track>& tracks_;
  Track& before_;
  const int frame_;
  const TrackOptions& opt_;
  const size_t nt_, nc_;
  std::vector<double> cost_;         // [nt, nc] from where each person is expected
  std::vector<double> from_last_;    // the subject's row from its last sighting
  std::vector<double> from_before_;  // and from the one before
  std::vector<int> of_track_, of_candidate_;
  std::vector<bool> ended_;
  int halves_[2] = {-1, -1};  // the candidates the subject was made of, when not its own
  int subject_ = -1;
};

void Association::costs() {
  cost_.assign(nt_ * nc_, INFINITY);
  from_before_.assign(nc_, INFINITY);
  for (size_t t = 0; t < nt_; ++t) {
    const std::vector<Ref> refs = expected(tracks_[t], frame_);
    for (size_t c = 0; c < nc_; ++c) {
      cost_[t * nc_ + c] = track_cost(refs, f_.people[c], tolerance(t, tracks_[t].last_seen), opt_);
    }
  }
  // The subject may also continue its sighting before the last: the last may have been
  // someone else taken for it (a frame spliced in from another video, the subject hidden
  // behind a look-alike), and followed from there the subject was lost for good.
  from_last_.assign(cost_.begin(), cost_.begin() + std::ptrdiff_t(nc_));
  if (before_.last_seen < 0) return;
  const std::vector<Ref> refs = expected(before_, frame_);
  for (size_t c = 0; c < nc_; ++c) {
    from_before_[c] = track_cost(refs, f_.people[c], tolerance(0, tracks_[0].last_seen), opt_);
    cost_[c] = std::min(cost_[c], from_before_[c]);
  }
}

// The pair of least cost first, each track and candidate at most once (ties to the lower
// indices: deterministic).
void Association::pair_up() {
  of_track_.assign(nt_, -1), of_candidate_.assign(nc_, -1);
  for (;;) {
    size_t bt = 0, bc = 0;
    double best = INFINITY;
    for (size_t t = 0; t < nt_; ++t)
      for (size_t c = 0; c < nc_; ++c)
        if (of_track_[t] < 0 && of_candidate_[c] < 0 && cost_[t * nc_ + c] < best) best = cost_[t * nc_ + c], bt = t, bc = c;
    if (!(best < INFINITY)) break;
    of_track_[bt] = int(bc), of_candidate_[bc] = int(bt);
  }
}

// Another person's track that continues the subject's candidate nearly as well, moving on as
// it moved or stopped where it was last seen (a bystander who stops in front of the
// subject), makes the frame doubtful.
void Association::doubt() {
  const size_t c = size_t(subject_);
  for (size_t t = 1; t < nt_; ++t) {
    if (newcomer(int(t))) continue;
    Track& k = tracks_[t];
    const double stopped = continuation_cost(k.last, f_.people[c], tolerance(t, k.last_seen), opt_);
    if (std::min(cost_[t * nc_ + c], stopped) < cost_[c] + kAmbiguous) {
      // Either person may be the one seen: the other's track waits there, standing (its
      // last sighting's time kept, so that a long doubt ends with it forgotten).
      subject_ = -1;
      k.last = f_.people[c];
      k.vx = k.vy = 0;
    }
  }
}

// No single candidate continues the subject: two unclaimed detections of one body split in
// two (upper and lower half, say), merged; else one whose box is shorter or taller than the
// subject's but whose points are the subject's, at its scale (the legs left the image, a
// person walking towards the camera, or came back).
void Association::from_parts() {
  const std::vector<Ref> refs = expected(tracks_[0], frame_);
  const double d = tolerance(0, tracks_[0].last_seen);
  double best = INFINITY;
  Person pair;
  // Both halves must lie on the subject's points: a bystander is no half of it.
  auto free = [&](size_t i) { return of_candidate_[i] < 0 || newcomer(of_candidate_[i]); };
  auto on_subject = [&](size_t i) {
    for (const Ref& r : refs)
      if (keypoint_distance(r.p, f_.people[i]) <= d) return free(i);
    return false;
  };
  for (size_t i = 0; i < nc_; ++i)
    for (size_t j = i + 1; j < nc_; ++j) {
      if (!on_subject(i) || !on_subject(j)) continue;
      const Person m = merged(f_.people[i], f_.people[j]);
      const double c = track_cost(refs, m, d, opt_);
      if (c < best) best = c, pair = m, halves_[0] = int(i), halves_[1] = int(j);
    }
  if (best < INFINITY) {
    f_.people.push_back(pair);
    subject_ = int(f_.people.size()) - 1;
  }
  int single = -1;
  for (size_t c = 0; c < nc_ && subject_ < 0; ++c) {
    const double cost_c = !free(c) ? INFINITY : track_cost(refs, f_.people[c], d, opt_, true);
    if (cost_c < best) best = cost_c, single = int(c);
  }
  if (subject_ < 0) subject_ = single, halves_[0] = single, halves_[1] = -1;
  // A newcomer whose candidate the subject took was the subject: its track ends here.
  ended_.assign(nt_, false);
  for (size_t t = 1; t < nt_; ++t)
    if (of_track_[t] >= 0 && (of_track_[t] == halves_[0] || of_track_[t] == halves_[1])) ended_[t] = true, of_track_[t] = -1;
}

// Every track that took a candidate moves on (the subject's only when taken as such);
// candidates nobody claimed start tracks of their own, but for the halves merged into the
// subject and a second detection of the subject (a detector's duplicate, or part of the
// body) on the subject's box. (A half's track stood beside the subject: when the subject
// next went out of view it made the person seen in its place doubtful, and took the
// subject's own candidate on its return, for good.)
void Association::commit() {
  if (subject_ >= 0) {
    const Track last = tracks_[0];
    const size_t s = size_t(subject_);
    if (s < nc_ && from_before_[s] < INFINITY && !(from_last_[s] <= from_before_[s]))
      tracks_[0] = before_;  // continued from the sighting before the last
    before_ = last;
    update(tracks_[0], f_.people[s], frame_);
  }
  for (size_t t = 1; t < nt_; ++t)
    if (of_track_[t] >= 0) update(tracks_[t], f_.people[size_t(of_track_[t])], frame_), tracks_[t].beside |= subject_ >= 0;
  for (size_t c = 0; c < nc_; ++c)
    if (of_candidate_[c] < 0 && int(c) != halves_[0] && int(c) != halves_[1] &&
        !(box_iou(f_.people[c].bbox, tracks_[0].last.bbox) > kDuplicateIou))
      tracks_.push_back(new_track(f_.people[c], frame_, subject_ >= 0));
  for (size_t t = ended_.size(); t-- > 1;)
    if (ended_[t]) tracks_.erase(tracks_.begin() + std::ptrdiff_t(t));
}

// Frame f's candidates given to the tracks (tracks[0] the subject): the pair of least cost
// first. Returns the subject's candidate, or -1 when it has none, or when the candidate it
// took continues another track nearly as well (a bystander crossing in front of the
// subject: no frame can tell them apart, so neither is taken as the subject). A merged pair
// of the unclaimed candidates may continue the subject (appended to f.people).
int associate(Keypoints2D& f, std::vector<Track>& tracks, Track& subject_before, int frame, const TrackOptions& opt) {
  return Association(f, tracks, subject_before, frame, opt).run();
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
  std::vector<Track> tracks{new_track(frames[f].people[size_t(s.chosen)], int(f), true)};
  Track subject_before;  // the subject's sighting before its last (last_seen -1: none)
  subject_before.last_seen = -1;
  for (size_t i = 0; i < frames[f].people.size(); ++i)
    if (int(i) != s.chosen && !(box_iou(frames[f].people[i].bbox, tracks[0].last.bbox) > kDuplicateIou))
      tracks.push_back(new_track(frames[f].people[i], int(f), true));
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
