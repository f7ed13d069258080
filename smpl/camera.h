// smpl/camera.h — the one pinhole camera of the project: intrinsics in pixels and the
// image size, used by the synthetic data, the fitting, the renderer and the file readers.
//
// Camera frame: OpenCV's (x right, y down, z forward), metres. Pixel coordinates put
// (0, 0) at the centre of the top-left pixel.
#pragma once

namespace smpl {

struct Camera {
  double fx = 1500, fy = 1500, cx = 960, cy = 540;  // pixels
  int width = 1920, height = 1080;                  // pixels
};

// Pixel coordinates uv[2] of the camera-space point p[3] (z > 0).
inline void project(const Camera& K, const float* p, float* uv) {
  uv[0] = float(K.fx * p[0] / p[2] + K.cx);
  uv[1] = float(K.fy * p[1] / p[2] + K.cy);
}

}  // namespace smpl
