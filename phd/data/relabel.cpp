#include "phd/data/relabel.h"

#include <algorithm>
#include <array>
#include <cmath>

namespace phd {

namespace {

// A point of a frame: 0-16 the COCO-17 keypoints, 17-22 the feet (kFeet, left then right).
constexpr int kFootPoint = smpl::kCocoKeypoints;

struct Pair {
  int left, right;
};

// The left/right pairs of each part, in SwapPart order.
const std::vector<Pair>& part_pairs(int part) {
  static const std::array<std::vector<Pair>, kSwapPartCount> pairs = {{
      {{1, 2}, {3, 4}},  // eyes, ears
      {{5, 6}},
      {{11, 12}},
      {{7, 8}},
      {{9, 10}},
      {{13, 14}},
      {{15, 16}, {kFootPoint + 0, kFootPoint + 3}, {kFootPoint + 1, kFootPoint + 4}, {kFootPoint + 2, kFootPoint + 5}},
  }};
  return pairs[size_t(part)];
}

float* point(Keypoints2D& f, int p) { return p < kFootPoint ? f.coco + 3 * p : f.feet + 3 * (p - kFootPoint); }
const float* point(const Keypoints2D& f, int p) { return p < kFootPoint ? f.coco + 3 * p : f.feet + 3 * (p - kFootPoint); }

bool seen(const Keypoints2D& f, int p) { return point(f, p)[2] > 0; }

bool part_seen(const Keypoints2D& f, int part) {
  for (const Pair& q : part_pairs(part))
    if (seen(f, q.left) || seen(f, q.right)) return true;
  return false;
}

// The subject's size: its box's diagonal, else the extent of its seen points (0 when none).
double diagonal(const Keypoints2D& f) {
  if (f.bbox[2] > 0 && f.bbox[3] > 0) return std::hypot(double(f.bbox[2]), double(f.bbox[3]));
  double x0 = INFINITY, y0 = INFINITY, x1 = -INFINITY, y1 = -INFINITY;
  for (int p = 0; p < kFootPoint + kFeet; ++p) {
    if (!seen(f, p)) continue;
    const float* q = point(f, p);
    x0 = std::min(x0, double(q[0])), x1 = std::max(x1, double(q[0]));
    y0 = std::min(y0, double(q[1])), y1 = std::max(y1, double(q[1]));
  }
  return x1 > x0 || y1 > y0 ? std::hypot(x1 - x0, y1 - y0) : 0;
}

// The part's points' moves from frame a (labels swapped when sa) to frame b (when sb), each
// in box diagonals and at most cap; points not seen in both count nothing.
double move_cost(const Keypoints2D& a, bool sa, const Keypoints2D& b, bool sb, int part, double scale, double cap) {
  if (!(scale > 0)) return 0;
  double cost = 0;
  for (const Pair& q : part_pairs(part))
    for (int side = 0; side < 2; ++side) {
      const int pa = (side == 0) != sa ? q.left : q.right;
      const int pb = (side == 0) != sb ? q.left : q.right;
      if (!seen(a, pa) || !seen(b, pb)) continue;
      const float *u = point(a, pa), *v = point(b, pb);
      cost += std::min(cap, std::hypot(double(u[0] - v[0]), double(u[1] - v[1])) / scale);
    }
  return cost;
}

// The cost of a frame's labels swapped: penalty per pair of the part seen in it (either side).
double swap_cost(const Keypoints2D& f, int part, double penalty) {
  int pairs = 0;
  for (const Pair& q : part_pairs(part)) pairs += seen(f, q.left) || seen(f, q.right);
  return penalty * pairs;
}

// The least-cost labels (0 as detected, 1 swapped) of one part over one path of frames.
std::vector<uint8_t> best_labels(const std::vector<Keypoints2D>& frames, const std::vector<int>& path, int part,
                                 const RelabelOptions& opt) {
  const size_t n = path.size();
  std::vector<std::array<double, 2>> cost(n);
  std::vector<std::array<uint8_t, 2>> from(n, {{0, 0}});
  cost[0] = {0, swap_cost(frames[size_t(path[0])], part, opt.penalty)};
  for (size_t j = 1; j < n; ++j) {
    const Keypoints2D &a = frames[size_t(path[j - 1])], &b = frames[size_t(path[j])];
    const double scale = 0.5 * (diagonal(a) + diagonal(b)), unary[2] = {0, swap_cost(b, part, opt.penalty)};
    for (int sb = 0; sb < 2; ++sb) {
      const double keep = cost[j - 1][0] + move_cost(a, false, b, sb, part, scale, opt.cap);
      const double swap = cost[j - 1][1] + move_cost(a, true, b, sb, part, scale, opt.cap);
      from[j][size_t(sb)] = swap < keep;  // ties keep the detector's labels
      cost[j][size_t(sb)] = std::min(keep, swap) + unary[sb];
    }
  }
  std::vector<uint8_t> labels(n);
  labels[n - 1] = cost[n - 1][1] < cost[n - 1][0];
  for (size_t j = n - 1; j > 0; --j) labels[j - 1] = from[j][labels[j]];
  return labels;
}

// The paths of one part: runs of the frames that show it, broken by a gap in the frame
// numbers or by more than max_gap frames in a row without it.
std::vector<std::vector<int>> part_paths(const std::vector<Keypoints2D>& frames, const std::vector<uint8_t>& breaks, int part,
                                         int max_gap) {
  std::vector<std::vector<int>> paths;
  int last = -1;
  bool broken = false;
  for (size_t i = 0; i < frames.size(); ++i) {
    broken = broken || (i < breaks.size() && breaks[i]);
    if (frames[i].subject < 0 || !part_seen(frames[i], part)) continue;
    if (last < 0 || broken || int(i) - last - 1 > max_gap) paths.emplace_back();
    paths.back().push_back(int(i));
    last = int(i), broken = false;
  }
  return paths;
}

}  // namespace

const char* swap_part_name(int part) {
  static const char* names[kSwapPartCount] = {"face", "shoulders", "hips", "elbows", "wrists", "knees", "ankles"};
  return part >= 0 && part < kSwapPartCount ? names[part] : "?";
}

std::vector<uint32_t> fix_left_right_swaps(std::vector<Keypoints2D>& frames, const std::vector<uint8_t>& breaks,
                                           const RelabelOptions& opt) {
  std::vector<uint32_t> swapped(frames.size(), 0);
  for (int part = 0; part < kSwapPartCount; ++part)
    for (const std::vector<int>& path : part_paths(frames, breaks, part, opt.max_gap)) {
      const std::vector<uint8_t> labels = best_labels(frames, path, part, opt);
      for (size_t j = 0; j < path.size(); ++j) {
        if (!labels[j]) continue;
        Keypoints2D& f = frames[size_t(path[j])];
        for (const Pair& q : part_pairs(part)) std::swap_ranges(point(f, q.left), point(f, q.left) + 3, point(f, q.right));
        swapped[size_t(path[j])] |= 1u << part;
      }
    }
  return swapped;
}

}  // namespace phd
