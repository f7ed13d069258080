// smpl/export/smpl_npz.cpp — SMPL parameters of a motion as .npz (smpl_npz.h).
#include "smpl/export/smpl_npz.h"

#include <vector>

#include "nn/io/io.h"
#include "nn/io/npz.h"
#include "smpl/rotation.h"

namespace anim {

std::string smpl_npz_bytes(const smpl::BodyModel& model, const Motion& motion, const ExportOptions& options, const std::string& what) {
  check_motion(model, motion, what);
  const int F = motion.frames();
  const std::vector<FramePose> frames = export_poses(motion, options);
  const std::vector<int> src = held_frames(motion);
  const std::vector<double> J = model.shaped_joints(motion.beta.data(), int(motion.beta.size()));
  std::vector<double> poses(size_t(F) * 72), trans(size_t(F) * 3);
  std::vector<bool> valid(static_cast<size_t>(F));
  for (int i = 0; i < F; ++i) {
    const std::array<double, 72>& p = motion.pose[size_t(src[size_t(i)])];
    std::copy(p.begin(), p.end(), poses.begin() + 72 * i);
    const smpl::Vec3 root = smpl::matrix_to_axis_angle(frames[size_t(i)].R[0]);
    for (int k = 0; k < 3; ++k) {
      poses[size_t(72 * i + k)] = root(k);
      trans[size_t(3 * i + k)] = frames[size_t(i)].pelvis(k) - J[size_t(k)];
    }
    valid[size_t(i)] = motion.valid.empty() || motion.valid[size_t(i)];
  }
  npz::NpzFile f;
  f.set("poses", npz::Array::from_f64({F, 72}, poses));
  f.set("trans", npz::Array::from_f64({F, 3}, trans));
  f.set("betas", npz::Array::from_f64({int64_t(motion.beta.size())}, motion.beta));
  f.set("mocap_framerate", npz::Array::from_f64({}, {motion.fps}));
  f.set("valid", npz::Array::from_bool({F}, valid));
  return f.to_bytes();
}

void write_smpl_npz(const std::string& path, const smpl::BodyModel& model, const Motion& motion, const ExportOptions& options) {
  nn::write_file_atomic(path, smpl_npz_bytes(model, motion, options, path));
}

}  // namespace anim
