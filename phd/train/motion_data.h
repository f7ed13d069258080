// phd/train/motion_data.h — the pose dataset: CMU (or any BVH / ASF+AMC) clips retargeted
// onto the body model at a fixed frame rate, with clip and subject ids and a fixed
// train/validation split.
//
// File (.npz, our writer):
//   poses (N, 72) f4    phi (world axes, Y up) then theta, axis-angle, per frame
//   transl (N, 3) f4    the body model's translation (world), for the mean shape
//   clip (N,) i4        index of the frame's clip
//   clip_names (C,) ... '\n'-joined clip names as u1 bytes ("02_01\n02_02...")
//   clip_subject (C,) i4, clip_split (C,) u1 (0 train, 1 validation, 2 held-out motion kinds)
//   fps ()  f8
#pragma once

#include <string>
#include <vector>

#include "smpl/body_model.h"

namespace phd {

struct PoseDataset {
  double fps = 30;
  std::vector<float> poses;   // [N, 72]
  std::vector<float> transl;  // [N, 3]
  std::vector<int> clip;      // [N]
  std::vector<std::string> clip_names;
  std::vector<int> clip_subject;
  std::vector<int> clip_split;  // 0 train, 1 validation (the benchmark's), 2 held-out motion kinds

  int frames() const { return int(clip.size()); }
  // Frame indices of one split (0 train, 1 validation, 2 held-out motion kinds).
  std::vector<int> split_frames(int split) const;
  int frames_in_split(int split) const { return int(split_frames(split).size()); }
  void save(const std::string& path) const;
  static PoseDataset load(const std::string& path);  // throws nn::IoError
};

// The fixed split: subject 16 and the last clip of subjects 07, 08 and 09 validate (1:
// the validation benchmark's motion); the iClone clips of two motion kinds no other clip
// has, basketball shots (006_14, 006_15) and the coupe-dessous jete en tournant (005_16,
// 005_17), are held out (2); everything else trains.
int default_split(const std::string& clip_name);

// The splits' names, "train", "val", "heldout" for 0, 1, 2 (the benchmark files' and
// phd_data's); split_index gives -1 for another name.
const char* split_name(int split);
int split_index(const std::string& name);

// "SS_TT" with two-digit subject and trial numbers ("002_05" -> "02_05"); the name itself
// when it is not of the form number_number.
std::string canonical_clip_name(const std::string& clip_name);

struct BuildOptions {
  std::string folder;  // searched recursively for *.bvh and *.amc
  double fps = 30;
  std::string joint_maps = "smpl/mocap/joint_maps";  // folder of the joint maps (smpl::JointMap::detect finds it)
};

// Reads every clip (a BVH where both formats exist), drops the frames its joint map says
// are not motion, resamples, retargets onto the model's mean shape. A clip whose canonical
// name (canonical_clip_name) another clip already has under that very name is the same
// CMU trial through another converter and is left out (e.g. iclone/002_05 = asfamc
// 02_05). Progress on stderr.
PoseDataset build_pose_dataset(const BuildOptions& opt, const smpl::BodyModel& model);

// All clip files under a folder: *.bvh, and *.amc with the .asf of their folder.
struct ClipFile {
  std::string name;  // file stem, e.g. "02_01"
  std::string path;
  std::string asf;   // for AMC clips
  int subject = -1;  // the number before '_' in the stem, or -1
};
std::vector<ClipFile> find_clips(const std::string& folder);

}  // namespace phd
