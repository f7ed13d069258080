// smpl/export/motion.cpp — the exporters' shared input checks and per-frame skeleton.
#include "smpl/export/motion.h"

#include <cmath>
#include <stdexcept>

namespace anim {

const char* const kSmplJointNames[smpl::kJoints] = {
    "Pelvis", "L_Hip",    "R_Hip",    "Spine1", "L_Knee",     "R_Knee",     "Spine2",  "L_Ankle", "R_Ankle", "Spine3",  "L_Foot", "R_Foot",
    "Neck",   "L_Collar", "R_Collar", "Head",   "L_Shoulder", "R_Shoulder", "L_Elbow", "R_Elbow", "L_Wrist", "R_Wrist", "L_Hand", "R_Hand"};

namespace {

bool all_finite(const double* v, int n) {
  for (int k = 0; k < n; ++k)
    if (!std::isfinite(v[k])) return false;
  return true;
}

}  // namespace

void check_motion(const smpl::BodyModel& model, const Motion& motion, const std::string& what) {
  auto bad = [&](const std::string& why) { throw std::invalid_argument(what + ": cannot export the motion: " + why); };
  const int N = motion.frames();
  if (int(motion.beta.size()) > model.B)
    bad("beta has " + std::to_string(motion.beta.size()) + " components, the model " + std::to_string(model.B));
  if (!all_finite(motion.beta.data(), int(motion.beta.size()))) bad("beta is not finite");
  if (int(motion.pelvis.size()) != N) bad(std::to_string(N) + " poses but " + std::to_string(motion.pelvis.size()) + " pelvis positions");
  if (!motion.valid.empty() && int(motion.valid.size()) != N)
    bad(std::to_string(N) + " poses but " + std::to_string(motion.valid.size()) + " valid flags");
  if (!(motion.fps > 0) || !std::isfinite(motion.fps)) bad("fps must be positive");
  bool any = false;
  for (int i = 0; i < N; ++i) {
    if (!motion.valid.empty() && !motion.valid[size_t(i)]) continue;
    if (!all_finite(motion.pose[size_t(i)].data(), 72) || !all_finite(motion.pelvis[size_t(i)].data(), 3))
      bad("frame " + std::to_string(i) + " is marked valid but is not finite");
    any = true;
  }
  if (!any) bad(N == 0 ? "no frames" : "no valid frame");
}

std::vector<int> held_frames(const Motion& motion) {
  const int N = motion.frames();
  auto valid = [&](int i) { return motion.valid.empty() || motion.valid[size_t(i)]; };
  std::vector<int> src(size_t(N), -1);
  int last = -1;
  for (int i = 0; i < N; ++i) {
    if (valid(i)) last = i;
    src[size_t(i)] = last;
  }
  // Frames before the first valid one take the first valid one.
  int first = -1;
  for (int i = 0; i < N && first < 0; ++i)
    if (valid(i)) first = i;
  for (int i = 0; i < N && src[size_t(i)] < 0; ++i) src[size_t(i)] = first;
  return src;
}

smpl::Mat3 output_axes(RootFrame frame) {
  return frame == RootFrame::World ? smpl::Vec3(1, -1, -1).asDiagonal().toDenseMatrix() : smpl::Mat3::Identity();
}

std::vector<FramePose> export_poses(const Motion& motion, const ExportOptions& options) {
  const smpl::Mat3 C = output_axes(options.frame);
  const std::vector<int> src = held_frames(motion);
  std::vector<FramePose> out(src.size());
  for (size_t i = 0; i < src.size(); ++i) {
    const std::array<double, 72>& p = motion.pose[size_t(src[i])];
    const std::array<double, 3>& t = motion.pelvis[size_t(src[i])];
    for (int j = 0; j < smpl::kJoints; ++j) out[i].R[j] = smpl::axis_angle_to_matrix(smpl::Vec3(p[3 * j], p[3 * j + 1], p[3 * j + 2]));
    out[i].R[0] = C * out[i].R[0];
    out[i].pelvis = C * smpl::Vec3(t[0], t[1], t[2]);
  }
  return out;
}

}  // namespace anim
