// smpl/export/smpl_npz.h — a fitted motion as SMPL parameters in one .npz: the layout of
// SMPL's motion datasets (AMASS's poses / trans / betas / mocap_framerate, 3DPW's poses /
// trans), which SMPL's own tools, Blender's SMPL add-on scripts and most research code read
// with np.load.
//
// Arrays (float64 unless said; F frames, B the motion's shape components):
//   poses            [F, 72]  axis-angle, SMPL's joint order: poses[:, 0:3] the root
//                             orientation in the output frame, poses[:, 3j:3j+3] joint j's
//                             rotation relative to its parent (Motion::pose as it is)
//   trans            [F, 3]   SMPL's translation: the posed vertices are the body model's
//                             (root rotated about J(beta)_0) plus trans, so that
//                             trans = pelvis - J(beta)_0 in the output frame (metres)
//   betas            [B]      the shape, in the body model's shape space: SMPL betas when
//                             the fit used an SMPL file (--body-model)
//   mocap_framerate  ()       frames per second (Motion::fps)
//   valid            [F] bool the frames fitted; the others hold a fitted neighbour's values
//                             (motion.h)
// Output frame (ExportOptions::frame, motion.h): World (Y up, the default) or Camera
// (OpenCV camera axes, as results.json). Skipped frames: motion.h.
#pragma once

#include <string>

#include "smpl/body_model.h"
#include "smpl/export/motion.h"

namespace anim {

// The .npz bytes (uncompressed); `what` names the output in messages. Throws
// std::invalid_argument (check_motion).
std::string smpl_npz_bytes(const smpl::BodyModel& model, const Motion& motion, const ExportOptions& options = {},
                           const std::string& what = "<npz>");
// Writes the .npz atomically; throws nn::IoError naming the file, std::invalid_argument as above.
void write_smpl_npz(const std::string& path, const smpl::BodyModel& model, const Motion& motion, const ExportOptions& options = {});

}  // namespace anim
