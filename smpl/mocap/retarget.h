// smpl/mocap/retarget.h — motion capture onto the body model's 24 joints.
//
// The source skeleton's rotations are transferred, not copied: for each SMPL joint j
// the rest-pose alignment A_j (the rotation taking the model's rest bone directions
// from j to its children onto the source's, by Kabsch) is found once per skeleton, and
// per frame the joint's global rotation is G_j = G_src(j) A_j, with G_src(j) the
// source's global rotation at the joint the map names first. Bone directions then agree
// with the source's whatever the two rest poses, and twist comes along. Relative
// rotations theta_j = G_parent^T G_j; the pelvis orientation phi = G_0.
//
// Scale: the pelvis path is the source's times (model leg length / source leg length),
// so the subject's proportions set the step length, not the source actor's; the clip
// is then lifted so that the model's lowest foot joint over the clip stands where the
// source's (scaled) does.
#pragma once

#include <string>
#include <vector>

#include "smpl/body_model.h"
#include "smpl/mocap/readers.h"
#include "smpl/rotation.h"

namespace smpl {

// Per SMPL joint, the source joints whose mean position places it (data, read from a
// JSON file: smpl/mocap/joint_maps/*.json).
struct JointMap {
  std::string name;
  std::vector<std::vector<std::string>> sources;  // [24]
  int drop_first_frames = 0;                      // leading frames that are not motion (a converter's T-pose)
  static JointMap load(const std::string& path);  // throws nn::IoError naming the file
  // The map that fits a clip: every name found in it (cmu_daz_bvh, cmu_asf, cmu_names_bvh,
  // cmu_motionbuilder_bvh or cc_base_bvh in `folder`, found by nn::resource_path so that the default works
  // from any working directory). Throws if none fits, naming the missing joints.
  static JointMap detect(const mocap::Clip& clip, const std::string& folder = "smpl/mocap/joint_maps");
};

struct Motion {
  std::string source;
  double fps = 0;
  int frames = 0;
  std::vector<double> pose;    // [frames, 72]: phi (world axes) then theta, axis-angle
  std::vector<double> transl;  // [frames, 3]: the body model's translation (pelvis = J0 + transl), world, Y up
  double scale = 1;            // model leg length / source leg length
};

// The clip without its first k frames (k >= frames: no frames left); the map's
// drop_first_frames is applied by the caller, before resampling.
mocap::Clip drop_first_frames(const mocap::Clip& clip, int k);

// Source landmark positions per SMPL joint for one frame [24] (metres, source world).
std::vector<Vec3> landmarks(const mocap::Clip& clip, const JointMap& map, int frame, bool rest = false);

// beta: the body's shape (nbeta components). The clip should already be at the wanted
// frame rate (mocap::Clip::resampled).
Motion retarget(const mocap::Clip& clip, const JointMap& map, const BodyModel& model, const double* beta, int nbeta);

// The 24 posed joints of a motion frame on the model (world), for checks and pictures.
std::vector<Vec3> motion_joints(const BodyModel& model, const double* beta, int nbeta, const Motion& m, int frame);

// Left/right mirror of a pose [72] (x -> -x): joints swapped, each axis-angle
// (a, b, c) -> (a, -b, -c). Applied twice it is the identity.
void mirror_pose(const double in[kPoseDims], double out[kPoseDims]);

}  // namespace smpl
