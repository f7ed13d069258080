// smpl/export/bvh.h — a fitted motion as BVH on the subject's own skeleton.
//
// Hierarchy: the 24 SMPL joints (kSmplJointNames), children in index order below their
// parent, so the file lists them depth first (Pelvis, L_Hip, L_Knee, ...). Each OFFSET is
// the bone J(beta)_j - J(beta)_parent in the rest pose's axes; the ROOT's OFFSET is zero
// and its position channels carry the absolute pelvis position (Blender, MotionBuilder
// and our reader all read that the same way). Each leaf (feet, head, hands) ends in an
// End Site at the centroid of the mesh vertices it dominates, so importers that draw
// bones see them point into the body part (the bone itself when that centroid is
// within 1 mm of the joint).
// Channels: ROOT "Xposition Yposition Zposition Zrotation Yrotation Xrotation", every
// other joint "Zrotation Yrotation Xrotation": the local rotation R = Rz(z) Ry(y) Rx(x)
// (intrinsic, left to right as listed, as smpl::euler_to_matrix "ZYX"), degrees. The
// angles are unwrapped frame to frame (the nearest of the equivalent triples to the
// previous frame's), so interpolating tools do not spin a joint through 360 degrees.
// Units: lengths times ExportOptions::bvh_units_per_metre (default 100: centimetres).
// Frame Time: 1 / fps. Root frame and skipped frames: smpl/export/motion.h.
// Every value is written with 6 decimals (1e-8 m, 2e-8 rad at the default units).
#pragma once

#include <string>

#include "smpl/body_model.h"
#include "smpl/export/motion.h"

namespace anim {

// The BVH text; `what` names the output in messages. Throws std::invalid_argument (check_motion).
std::string bvh_text(const smpl::BodyModel& model, const Motion& motion, const ExportOptions& options, const std::string& what = "<bvh>");
// Writes the BVH file atomically; throws nn::IoError naming the file, std::invalid_argument as above.
void write_bvh(const std::string& path, const smpl::BodyModel& model, const Motion& motion, const ExportOptions& options = {});

// The intrinsic Z-Y-X Euler angles (radians) of R = Rz(a0) Ry(a1) Rx(a2), of the
// equivalent triples the one nearest `prev` (when given).
smpl::Vec3 euler_zyx(const smpl::Mat3& R, const smpl::Vec3* prev = nullptr);

}  // namespace anim
