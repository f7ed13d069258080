// smpl/export/motion.h — a fitted motion as the exporters (BVH, glTF) take it, and the
// conventions they share.
//
// Input: the subject's shape beta and, per video frame, the 24 axis-angle rotations in
// SMPL's layout (pose[0..2] the root orientation in camera axes, pose[3j..3j+2] joint j's
// rotation relative to its parent) and the pelvis position in camera coordinates (OpenCV:
// x right, y down, z forward, metres) — phd::FrameFit's pose and pelvis.
//
// Output frame (ExportOptions::frame), applied to the root rotation and the pelvis only:
//   World   (default) a Y-up frame for 3D tools: camera coordinates turned half a turn
//           about x, (x, y, z) -> (x, -y, -z). The body stands upright (rest pose Y up,
//           as in Blender's and three.js's importers), facing +Z when it faces the
//           camera; the video camera sits at the origin looking down -Z with +Y up,
//           which is exactly a glTF camera without rotation.
//   Camera  camera coordinates unchanged (the body hangs upside down in a Y-up viewer).
//
// The skeleton is the subject's own: joint j rests at J(beta)_j (BodyModel::shaped_joints),
// each joint's bone offset J_j - J_parent(j) in the rest pose's axes, every joint's rest
// rotation the identity. So a joint's exported local rotation is exactly the pose's
// rotation and forward kinematics reproduces the body model's joints.
//
// Skipped frames (valid[i] false) hold the pose and pelvis of the last valid frame
// before them; frames before the first valid one take the first valid one. The frame
// count and timing never change: frame i is at time i / fps.
#pragma once

#include <array>
#include <string>
#include <vector>

#include "smpl/body_model.h"
#include "smpl/rotation.h"

namespace anim {

struct Motion {
  std::vector<double> beta;                   // [<= model.B] shape
  std::vector<std::array<double, 72>> pose;   // [frames] 24 axis-angle rotations, root in camera axes
  std::vector<std::array<double, 3>> pelvis;  // [frames] pelvis position, camera coordinates, metres
  std::vector<bool> valid;                    // [frames], or empty: every frame valid
  double fps = 30;

  int frames() const { return int(pose.size()); }
};

enum class RootFrame { World, Camera };

struct ExportOptions {
  RootFrame frame = RootFrame::World;
  double bvh_units_per_metre = 100;  // BVH lengths in centimetres (CMU's, MotionBuilder's and our reader's default)
};

// SMPL's joint names, as SMPL's own tools and most SMPL BVH/FBX exports spell them.
extern const char* const kSmplJointNames[smpl::kJoints];

// Throws std::invalid_argument, naming `what` (the output file), when the motion does
// not fit the model: sizes differ, beta is longer than the model's, fps is not positive,
// a value is not finite, or no frame is valid.
void check_motion(const smpl::BodyModel& model, const Motion& motion, const std::string& what);
// For each frame, the valid frame whose values it carries (itself when valid).
std::vector<int> held_frames(const Motion& motion);
// The rotation taking camera coordinates to the output frame.
smpl::Mat3 output_axes(RootFrame frame);

// One frame's skeleton in the output frame: the 24 local rotations (R[0] the root's, in
// the output axes) and the pelvis position (metres).
struct FramePose {
  smpl::Mat3 R[smpl::kJoints];
  smpl::Vec3 pelvis;
};
// Frame i of the motion as exported (held_frames applied).
std::vector<FramePose> export_poses(const Motion& motion, const ExportOptions& options);

}  // namespace anim
