#include "phd/data/track.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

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
      v = double(p.score) * p.bbox[3];
    }
    if (v > best_value) best_value = v, best = int(i);
  }
  return best_value > -INFINITY ? best : -1;
}

// How well candidate c continues ref (lower is better); +inf when it does not qualify.
double continuation_cost(const Person& ref, const Person& c, double max_d, const TrackOptions& opt) {
  const double h0 = std::max(1.f, ref.bbox[3]), h1 = std::max(1.f, c.bbox[3]);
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

// The candidate of frame f that continues ref, or -1; a merged pair is appended to f.people.
int follow(Keypoints2D& f, const Person& ref, int gap, const TrackOptions& opt) {
  int best = -1;
  double best_cost = INFINITY;
  const double max_d = opt.max_distance * (1 + opt.widen_per_frame * std::max(0, gap - 1));
  for (size_t i = 0; i < f.people.size(); ++i) {
    const double cost = continuation_cost(ref, f.people[i], max_d, opt);
    if (cost < best_cost) best_cost = cost, best = int(i);
  }
  if (best >= 0) return best;
  Person best_pair;
  for (size_t i = 0; i < f.people.size(); ++i)
    for (size_t j = i + 1; j < f.people.size(); ++j) {
      const Person m = merged(f.people[i], f.people[j]);
      const double cost = continuation_cost(ref, m, max_d, opt);
      if (cost < best_cost) best_cost = cost, best_pair = m, best = 0;
    }
  if (best < 0) return -1;
  f.people.push_back(best_pair);
  return int(f.people.size()) - 1;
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
  Person ref = frames[f].people[size_t(s.chosen)];
  int last_seen = int(f);
  for (++f; f < frames.size(); ++f) {
    const int c = follow(frames[f], ref, int(f) - last_seen, opt);
    frames[f].select(c);
    if (c >= 0) {
      ref = frames[f].people[size_t(c)];
      last_seen = int(f);
    } else if (!frames[f].people.empty()) {
      s.lost[f] = true;
      ++s.lost_frames;
    }
  }
  return s;
}

}  // namespace phd
