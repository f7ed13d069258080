// smpl/export/bvh.cpp — the BVH writer (conventions in bvh.h).
#include "smpl/export/bvh.h"

#include <algorithm>
#include <cmath>
#include <cstdarg>
#include <cstdio>
#include <stdexcept>

#include "nn/io/io.h"

namespace anim {

using smpl::kJoints;
using smpl::Mat3;
using smpl::Vec3;

namespace {

void appendf(std::string& out, const char* fmt, ...) __attribute__((format(printf, 2, 3)));
void appendf(std::string& out, const char* fmt, ...) {
  char buf[256];
  va_list ap, again;
  va_start(ap, fmt);
  va_copy(again, ap);
  const int n = std::vsnprintf(buf, sizeof buf, fmt, ap);
  va_end(ap);
  if (n >= int(sizeof buf)) {  // never cut a line short: the whole text, however long
    std::string big(size_t(n) + 1, '\0');
    std::vsnprintf(&big[0], big.size(), fmt, again);
    big.resize(size_t(n));
    out += big;
  } else if (n > 0) {
    out.append(buf, size_t(n));
  }
  va_end(again);
}

// The last line of defence for every number written (check_motion has seen the inputs
// finite, but the units or the shape can still carry one past a double, or past any
// sensible size): a non-finite value, or one beyond kMaxValue in the file's units, refuses
// the export instead of writing "inf" or a 300-digit number.
constexpr double kMaxValue = 1e9;
void check_value(double v, const std::string& what, const std::string& where) {
  if (!std::isfinite(v) || std::fabs(v) > kMaxValue)
    throw std::invalid_argument(what + ": cannot export the motion: " + where + " is " + (std::isfinite(v) ? "beyond 1e9" : "not finite") +
                                " (" + nn::number_text(v) + ")");
}

// a + 2 pi k nearest to ref.
double nearest_turn(double a, double ref) { return a + 2 * M_PI * std::round((ref - a) / (2 * M_PI)); }

// The End Site offset of each leaf joint (zero for the others), metres: see bvh.h.
std::vector<Vec3> end_sites(const smpl::BodyModel& model, const std::vector<double>& verts, const std::vector<double>& J) {
  const std::vector<int> part = model.vertex_part();
  std::vector<Vec3> sum(kJoints, Vec3::Zero());
  std::vector<int> count(kJoints, 0);
  for (int v = 0; v < model.V; ++v) {
    sum[size_t(part[size_t(v)])] += Vec3(verts[3 * size_t(v)], verts[3 * size_t(v) + 1], verts[3 * size_t(v) + 2]);
    ++count[size_t(part[size_t(v)])];
  }
  std::vector<Vec3> end(kJoints, Vec3::Zero());
  for (int j = 0; j < kJoints; ++j) {
    const Vec3 at(J[3 * j], J[3 * j + 1], J[3 * j + 2]);
    if (count[size_t(j)] > 0) end[size_t(j)] = sum[size_t(j)] / count[size_t(j)] - at;
    if (end[size_t(j)].norm() < 1e-3) {
      const int p = model.parents[j];
      end[size_t(j)] = p < 0 ? Vec3(0, 0.1, 0) : Vec3(at - Vec3(J[3 * p], J[3 * p + 1], J[3 * p + 2]));
    }
  }
  return end;
}

void write_joint(std::string& out, int j, int depth, const std::vector<double>& J, const std::vector<Vec3>& ends, double s) {
  const std::string pad(size_t(2 * depth), ' ');
  const int p = smpl::kParents[j];
  const Vec3 off = p < 0 ? Vec3::Zero() : Vec3(J[3 * j] - J[3 * p], J[3 * j + 1] - J[3 * p + 1], J[3 * j + 2] - J[3 * p + 2]);
  appendf(out, "%s%s %s\n%s{\n", pad.c_str(), p < 0 ? "ROOT" : "JOINT", kSmplJointNames[j], pad.c_str());
  appendf(out, "%s  OFFSET %.6f %.6f %.6f\n", pad.c_str(), off.x() * s, off.y() * s, off.z() * s);
  appendf(out, "%s  CHANNELS %s\n", pad.c_str(),
          p < 0 ? "6 Xposition Yposition Zposition Zrotation Yrotation Xrotation" : "3 Zrotation Yrotation Xrotation");
  bool leaf = true;
  for (int c = j + 1; c < kJoints; ++c)
    if (smpl::kParents[c] == j) {
      write_joint(out, c, depth + 1, J, ends, s);
      leaf = false;
    }
  if (leaf) {
    const Vec3& e = ends[size_t(j)];
    appendf(out, "%s  End Site\n%s  {\n%s    OFFSET %.6f %.6f %.6f\n%s  }\n", pad.c_str(), pad.c_str(), pad.c_str(), e.x() * s, e.y() * s,
            e.z() * s, pad.c_str());
  }
  appendf(out, "%s}\n", pad.c_str());
}

}  // namespace

Vec3 euler_zyx(const Mat3& R, const Vec3* prev) {
  // R = Rz(a) Ry(b) Rx(c): R20 = -sin b, R10 / R00 = tan a, R21 / R22 = tan c.
  const double cb = std::hypot(R(0, 0), R(1, 0));
  Vec3 e;
  if (cb > 1e-9) {
    e = Vec3(std::atan2(R(1, 0), R(0, 0)), std::atan2(-R(2, 0), cb), std::atan2(R(2, 1), R(2, 2)));
  } else {  // gimbal lock (b = +-90 degrees): only a -+ c is defined; take c = 0
    e = Vec3(std::atan2(-R(0, 1), R(1, 1)), std::atan2(-R(2, 0), cb), 0);
  }
  if (!prev) return e;
  // The other triple of the same rotation is (a + pi, pi - b, c + pi); each angle also
  // repeats every full turn.
  Vec3 best = e;
  double best_d = INFINITY;
  for (const Vec3& c : {e, Vec3(e.x() + M_PI, M_PI - e.y(), e.z() + M_PI)}) {
    Vec3 u;
    for (int k = 0; k < 3; ++k) u(k) = nearest_turn(c(k), (*prev)(k));
    const double d = (u - *prev).squaredNorm();
    if (d < best_d) {
      best_d = d;
      best = u;
    }
  }
  return best;
}

std::string bvh_text(const smpl::BodyModel& model, const Motion& motion, const ExportOptions& options, const std::string& what) {
  check_motion(model, motion, what);
  if (!(options.bvh_units_per_metre > 0)) throw std::invalid_argument(what + ": bvh_units_per_metre must be positive");
  const int nb = int(motion.beta.size());
  const std::vector<double> J = model.shaped_joints(motion.beta.data(), nb);
  const std::vector<Vec3> ends = end_sites(model, model.shaped_vertices(motion.beta.data(), nb), J);
  const double s = options.bvh_units_per_metre;
  for (int j = 0; j < kJoints; ++j)
    for (int k = 0; k < 3; ++k) {
      check_value(J[3 * size_t(j) + size_t(k)] * s, what, std::string("the rest joint ") + kSmplJointNames[j]);
      check_value(ends[size_t(j)](k) * s, what, std::string("the end site of ") + kSmplJointNames[j]);
    }
  std::string out = "HIERARCHY\n";
  write_joint(out, 0, 0, J, ends, s);

  // Frame values in file order: depth first, as write_joint visits the joints.
  std::vector<int> order, stack{0};
  while (!stack.empty()) {
    const int q = stack.back();
    stack.pop_back();
    order.push_back(q);
    for (int c = kJoints - 1; c > q; --c)  // pushed last to first: popped in index order
      if (smpl::kParents[c] == q) stack.push_back(c);
  }
  const std::vector<FramePose> poses = export_poses(motion, options);
  appendf(out, "MOTION\nFrames: %d\nFrame Time: %.9g\n", motion.frames(), 1.0 / motion.fps);
  std::vector<Vec3> prev(kJoints);
  for (size_t i = 0; i < poses.size(); ++i) {
    const FramePose& f = poses[i];
    const std::string frame = "frame " + std::to_string(i);
    for (int k = 0; k < 3; ++k) check_value(f.pelvis(k) * s, what, frame + "'s pelvis position");
    appendf(out, "%.6f %.6f %.6f", f.pelvis.x() * s, f.pelvis.y() * s, f.pelvis.z() * s);
    for (int j : order) {
      prev[size_t(j)] = euler_zyx(f.R[j], i ? &prev[size_t(j)] : nullptr);
      const Vec3 d = prev[size_t(j)] * (180 / M_PI);
      for (int k = 0; k < 3; ++k) check_value(d(k), what, frame + "'s " + kSmplJointNames[j] + " rotation");
      appendf(out, " %.6f %.6f %.6f", d.x(), d.y(), d.z());
    }
    out += '\n';
  }
  return out;
}

void write_bvh(const std::string& path, const smpl::BodyModel& model, const Motion& motion, const ExportOptions& options) {
  nn::write_file_atomic(path, bvh_text(model, motion, options, path));
}

}  // namespace anim
