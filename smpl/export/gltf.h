// smpl/export/gltf.h — a fitted motion as one binary glTF 2.0 file (.glb): the
// subject's skinned mesh and its animation, optionally with the video camera.
//
// Contents (one buffer, the GLB's BIN chunk; every chunk and bufferView 4-byte aligned):
//   node 0       "subject": the mesh, skinned by skin 0, at the scene root without a
//                transform (glTF ignores a skinned mesh node's own transform).
//   nodes 1..24  the joints (kSmplJointNames), node 1 + j for SMPL joint j, nested as
//                SMPL's kinematic tree; rest transform a translation only: the pelvis
//                at J(beta)_0, every other joint at J(beta)_j - J(beta)_parent.
//   node 25      "video camera" (when a camera is given): perspective, yfov =
//                2 atan(height / (2 fy)), aspectRatio width / height, znear 0.01 m.
//                In the World frame it sits at the origin without rotation (glTF
//                cameras look down -Z, +Y up: exactly the video camera there); in the
//                Camera frame it is turned half a turn about x. glTF has no principal
//                point: an off-centre (cx, cy) is not represented.
//   mesh         the rest mesh of beta (BodyModel::shaped_vertices), float POSITION with
//                min/max, NORMAL (area-weighted face normals, unit), indices (unsigned
//                short when V <= 65535, else unsigned int), one grey material.
//   skin         the 24 joints, inverseBindMatrices = translation(-J(beta)_j),
//                JOINTS_0 (unsigned byte) / WEIGHTS_0 (float): each vertex's 4 largest
//                weights of the model, divided by their sum (ties: the lower joint
//                index first; unused slots weight 0 on joint 0).
//   animation    "motion": one keyframe per video frame at time i / fps (LINEAR): a
//                rotation channel per joint (unit quaternions x, y, z, w, the sign kept
//                continuous from frame to frame) and the pelvis node's translation
//                (the pelvis position). Root frame and skipped frames: motion.h.
// Skinning this is SMPL's linear blend skinning with the 4-weight truncation and without
// pose-corrective blend shapes (posedirs; the shipped models have none).
#pragma once

#include <string>

#include "smpl/body_model.h"
#include "smpl/camera.h"
#include "smpl/export/motion.h"

namespace anim {

// The .glb bytes; `what` names the output in messages. Throws std::invalid_argument (check_motion).
std::string glb_bytes(const smpl::BodyModel& model, const Motion& motion, const ExportOptions& options = {},
                      const smpl::Camera* camera = nullptr, const std::string& what = "<glb>");
// Writes the .glb atomically; throws nn::IoError naming the file, std::invalid_argument as above.
void write_glb(const std::string& path, const smpl::BodyModel& model, const Motion& motion, const ExportOptions& options = {},
               const smpl::Camera* camera = nullptr);

}  // namespace anim
