// smpl/build/makehuman.h — builds an SMPL-layout body model from MakeHuman's CC0 data
// (base mesh hm08, macro shape targets, the "game_engine" rig and its weights).
//
// The recipe (documented step by step in makehuman.cpp):
//  1. keep the 13,380 body vertices of base.obj, triangulate the quads, close the eye
//     holes, decimetres -> metres;
//  2. map the rig's bones onto SMPL's 24 joints (bone_map() in makehuman.cpp) and merge their weights;
//  3. sample adult phenotypes (gender, age, muscle, weight, height, proportions, race),
//     build each mesh from the macro targets, place the joints at the means of the
//     rig's joint cubes, re-pose the arms into SMPL's T-pose, and add the left/right
//     mirror image of every sample;
//  4. PCA over [vertices; joints]: v_template = the mean, shapedirs = the components
//     scaled by their standard deviations (beta ~ N(0, I));
//  5. a joint regressor over body vertices that reproduces the joints over the span of
//     the shape space; the keypoint, surface, mirror and height vertex ids.
#pragma once

#include <functional>
#include <string>
#include <vector>

#include "smpl/body_model.h"

namespace smpl {

struct MakeHumanOptions {
  std::string data_dir;            // the makehuman/ folder
  std::string gender = "neutral";  // "neutral", "female" or "male"
  int samples = 1000;              // phenotypes for the shape space (each also mirrored)
  int holdout = 100;               // phenotypes kept out, for the reported errors
  int components = 16;             // shape components kept
  uint64_t seed = 1;
};

struct MakeHumanReport {
  double pca_error_mm_10 = 0, pca_error_mm_all = 0;  // mean vertex error on held-out phenotypes
  double regressor_error_mm = 0;                     // mean joint error on held-out phenotypes (rig vs regressor)
  double regressor_error_p95_mm = 0, regressor_error_max_mm = 0;
  double explained_variance_10 = 0;  // share of the variance in the first 10 components
  double seconds = 0;
};

// Progress: called with (step description, fraction done in [0,1]).
using Progress = std::function<void(const std::string&, double)>;

BodyModel build_from_makehuman(const MakeHumanOptions& opt, MakeHumanReport* report, const Progress& progress);

}  // namespace smpl
