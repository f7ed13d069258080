// eval/metrics.h — pose errors, in the units of the inputs (the callers use metres
// and report millimetres). Joints are [n, 3] arrays; joint 0 is the pelvis.
#pragma once

namespace eval {

// Mean per-joint position error after aligning the pelvis (joint 0) of a onto b's.
double mpjpe(const float* a, const float* b, int n);
// The same after the similarity transform (rotation, translation, scale) that best
// maps a onto b (Umeyama / Procrustes).
double pa_mpjpe(const float* a, const float* b, int n);
// Without any alignment (camera coordinates).
double c_mpjpe(const float* a, const float* b, int n);

}  // namespace eval
