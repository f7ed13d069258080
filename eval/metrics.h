// eval/metrics.h — pose errors, in the units of the inputs (the callers use metres
// and report millimetres). Joints are [n, 3] arrays; joint 0 is the pelvis.
#pragma once

#include <cstdint>

namespace eval {

// Mean per-joint position error after aligning the pelvis (joint 0) of a onto b's.
double mpjpe(const float* a, const float* b, int n);
// The same after the similarity transform (rotation, translation, scale) that best
// maps a onto b (Umeyama / Procrustes); per_point[n], when given, gets each point's error.
double pa_mpjpe(const float* a, const float* b, int n, double* per_point = nullptr);
// Without any alignment (camera coordinates).
double c_mpjpe(const float* a, const float* b, int n);
// MPJPE's error split along the camera's axes: after aligning the pelvis (joint 0), the
// mean over the joints of the image-plane part |(dx, dy)| into *plane and of the part along
// the view |dz| into *view (camera coordinates, z forward).
void mpjpe_axes(const float* a, const float* b, int n, double* plane, double* view);

// Mean distance of n points after moving a's reference point ra onto b's rb (MVE: the
// mesh vertices with the pelvis joints as references).
double aligned_error(const float* a, const float* b, int n, const float* ra, const float* rb);
// Distance of two points (pelvis error).
double point_error(const float* a, const float* b);
// Acceleration error over a sequence: frames x n points [frames, n, 3] each; the mean over
// the inner frames and points of |(a[t+1] - 2 a[t] + a[t-1]) - (same for b)|. Per frame^2
// (multiply by fps^2 for m/s^2); 0 for fewer than 3 frames. On camera-space joints this is
// the report's accel_cam. With `valid` (one per frame, nonzero: the frame has a result) only
// the frames t whose three frames t-1, t, t+1 are all valid count (a skipped frame's
// zeros never enter); *counted, when given, is set to the number of frames that counted.
double accel_error(const float* a, const float* b, int frames, int n, const uint8_t* valid = nullptr, int* counted = nullptr);
// The same on pelvis-aligned points (point 0 subtracted from every point of its frame):
// the acceleration error that VIBE, TCMR and WHAM report (the report's accel).
double accel_error_aligned(const float* a, const float* b, int frames, int n, const uint8_t* valid = nullptr, int* counted = nullptr);
// The mean over the inner frames and points of |a[t+1] - 2 a[t] + a[t-1]|: a sequence's own
// acceleration (the truth's, as the reference for the two errors), pelvis-aligned or not.
double mean_accel(const float* a, int frames, int n, bool aligned, const uint8_t* valid = nullptr, int* counted = nullptr);

}  // namespace eval
