// tools/app/export_app.h — `phd_body export RESULTS.json --bvh FILE --gltf FILE --npz FILE`: a
// finished phd_fit run's motion as an animation, without fitting again (smpl/export/); and
// the animation outputs that phd_fit writes the same way.
#pragma once

#include <string>
#include <utility>
#include <vector>

#include "smpl/body_model.h"
#include "smpl/camera.h"
#include "smpl/export/motion.h"

namespace app {

int export_command(int argc, char** argv);

// The animation files asked for ("" where not): --bvh, --gltf, --npz.
struct AnimationPaths {
  std::string bvh, gltf, npz;
  // (option, path) of each, "--bvh" first, the ones not asked included.
  std::vector<std::pair<std::string, std::string>> options() const;
};
// Throws UsageError when two of them name one file, however spelled (tools/app/cli.h normal_path).
void refuse_one_file(const AnimationPaths& paths);
// (path, bytes) of each file asked for, all made (and checked: smpl/export/motion.h
// check_motion) before any is written, so that a motion one exporter refuses leaves no file.
// camera: the video camera in the glTF, or nullptr.
std::vector<std::pair<std::string, std::string>> animation_files(const smpl::BodyModel& model, const anim::Motion& motion,
                                                                 const anim::ExportOptions& options, const smpl::Camera* camera,
                                                                 const AnimationPaths& paths);

}  // namespace app
