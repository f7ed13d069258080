// smpl/rotation.h — the project's one rotation library (double precision).
//
// Conventions: rotation matrices act on column vectors (x' = R x); axis-angle is a
// 3-vector whose direction is the axis and whose norm is the angle in radians (right
// hand rule); 6D is the first two COLUMNS of R stacked [R00 R10 R20 R01 R11 R21]
// (Zhou et al., CVPR 2019), mapped back by Gram-Schmidt. The differentiable versions
// used inside fitting are tensor ops (nn::rodrigues); these are for data handling.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>  // cross products
#include <Eigen/LU>        // determinants

namespace smpl {

using Mat3 = Eigen::Matrix3d;
using Vec3 = Eigen::Vector3d;

// Rodrigues, with a series expansion near angle 0.
Mat3 axis_angle_to_matrix(const Vec3& w);
// The inverse; the angle is in [0, pi]. Robust at 0 and near pi.
Vec3 matrix_to_axis_angle(const Mat3& R);
// The nearest rotation in the Frobenius norm (SVD; a reflection is flipped).
Mat3 project_to_so3(const Mat3& M);
Mat3 rot6d_to_matrix(const double r6[6]);
void matrix_to_rot6d(const Mat3& R, double r6[6]);
// Intrinsic rotations about the named axes applied left to right, as BVH channels
// list them: order "ZXY" gives R = Rz(a0) Rx(a1) Ry(a2). Angles in radians.
Mat3 euler_to_matrix(const double angles[3], const char order[3]);
Mat3 axis_rotation(char axis, double angle);  // about 'X', 'Y' or 'Z'
// The smallest rotation taking direction `from` onto direction `to` (any non-zero
// lengths); for opposite directions, a half turn about an axis perpendicular to both.
Mat3 minimal_rotation(const Vec3& from, const Vec3& to);
// Geodesic angle between two rotations, radians in [0, pi].
double rotation_angle_between(const Mat3& A, const Mat3& B);

}  // namespace smpl
