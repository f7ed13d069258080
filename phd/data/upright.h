// phd/data/upright.h — a video whose frames are turned by quarter turns, e.g. a phone video
// decoded without its rotation flag: the person lies along the image's x axis or stands on
// its head. The prior was trained on upright cameras (a roll of a few degrees), so such a
// video is fitted in a virtual camera turned upright, which is exact (a turn of the image
// about the principal point is a rotation of the camera about its optical axis), and the
// results are turned back into the video's camera.
//
// One quarter turn T takes pixel (x, y) of a W x H image to (H - 1 - y, x) of an H x W one
// (clockwise as seen; pixel (0, 0) is the centre of the top-left pixel, smpl/camera.h); its
// camera has fx' = fy, fy' = fx, cx' = H - 1 - cy, cy' = cx, and a point X of the video's
// camera is quarter_turn_rotation(1) X in it (x' = -y, y' = x, z' = z).
#pragma once

#include <vector>

#include "smpl/camera.h"
#include "smpl/rotation.h"

namespace phd {

// The camera of the image turned k quarter turns (k mod 4; negative: the other way).
smpl::Camera turn_camera(const smpl::Camera& K, int k);
// Points (x, y, confidence) [n * 3] of an image of camera K, turned k quarter turns, in place.
// Points that are not seen (confidence <= 0 or non-finite coordinates) are left as they are.
void turn_points(float* pts, int n, const smpl::Camera& K, int k);
// The rotation taking the video camera's coordinates into those of the camera turned k times.
smpl::Mat3 quarter_turn_rotation(int k);

// How a video stands: per frame whose shoulders and hips are seen (confidence >= min_conf),
// the quarter turns (0-3) that bring its torso's direction (hips to shoulders) nearest the
// image's up; the video's turns are the most voted when they are more than half of the votes
// (else 0: upright, or no consensus, e.g. a handstand among upright frames).
struct UprightVote {
  int turns = 0;      // the quarter turns to apply
  int votes[4] = {};  // frames voting for 0, 1, 2, 3 turns
  int voting = 0;     // frames with the torso seen
};
UprightVote upright_turns(const std::vector<const float*>& coco_frames, double min_conf = 0.2);

// A camera rolled by theta about its optical axis sees the point X of the original camera at
// R_z(theta) X; with square pixels (roll_camera: fx' = fy' = sqrt(fx fy), the principal point
// kept) its image is the original's turned by theta about the principal point, exactly.
// torso_roll: the theta that turns the COCO-17 torso (hips' to shoulders' midpoint) onto the
// image's up; false (theta 0) when a shoulder or hip is not seen at min_conf. SHAPify's
// rest frame is fitted so rolled (the person stands upright, so the torso's slant is the
// camera's roll and the view's perspective).
bool torso_roll(const float* coco, double* theta, double min_conf = 0.2);
smpl::Camera roll_camera(const smpl::Camera& K);
// Points (x, y, confidence) [n * 3] of camera K into roll_camera(K) rolled by theta, in
// place (unseen points left as they are).
void roll_points(float* pts, int n, const smpl::Camera& K, double theta);

}  // namespace phd
