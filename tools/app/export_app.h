// tools/app/export_app.h — `phd_body export RESULTS.json --bvh FILE --gltf FILE`: a finished
// phd_fit run's motion as an animation, without fitting again (smpl/export/).
#pragma once

namespace app {

int export_command(int argc, char** argv);

}  // namespace app
