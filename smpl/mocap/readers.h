// smpl/mocap/readers.h — motion capture clips: BVH and Acclaim ASF/AMC (CMU) readers, one
// representation for both.
//
// A Clip is a skeleton (joints with rest offsets) and, per frame, the root position and
// one GLOBAL rotation per joint. Units are metres and radians. Rotations act on column
// vectors (smpl/rotation.h). Forward kinematics, for a joint j with parent q:
//
//   p_root = root_position[f]
//   p_j    = p_q + G_q (offset_j + t_j[f])        G = global rotation, identity at rest
//
// offset_j is the rest offset in the rest pose's world axes and t_j[f] an optional
// per-frame extra translation (a BVH position channel on a non-root joint, an ASF
// tx/ty/tz/l dof), zero for most files. So G_q is the orientation of the segments that
// leave joint q, and the rest pose is G = I with t = 0.
//
// BVH (read_bvh): one joint per ROOT/JOINT, in file (depth-first) order, at the origin
// of that BVH joint; each End Site is a joint named "<parent>_end" (numbered
// "<parent>_end2"... if a joint has several) at the End Site, without channels
// (G = the parent's G). G_j = G_q Rl_j with Rl_j the product of j's rotation channels in
// the listed order (ZXY -> Rz Rx Ry, as smpl::euler_to_matrix). Position channels,
// wherever they are listed, translate before the rotations: the joint's local transform
// is T(offset + t) Rl. The root position is offset + its position channels. Frame
// values follow the order of the CHANNELS lines. fps = 1 / Frame Time, rounded to an
// integer when within 1e-4 of one (0.00833333 s -> 120). Lengths are multiplied by
// scale (default 0.01: the CMU BVH files are in centimetres). One ROOT per file.
// (The CMU "DAZ-friendly" BVH conversions start with one extra near-T-pose frame: BVH
// frame k + 1 is AMC frame k, AMC frame numbers starting at 1.)
//
// ASF/AMC (read_asf, read_amc): "root" is joint 0, at the root position. Every ASF bone b
// contributes the joint named b at the END of the bone (its start is its parent bone's
// end, or the root); joints follow the :hierarchy depth first, each "<b>_start" (below)
// just before b. For the CMU skeleton:
//   lhipjoint = left hip joint centre   lfemur = left knee   ltibia = left ankle
//   lfoot = left toe base (ball of the foot)   ltoes = left toe tip
//   lowerback, upperback = two points up the spine   thorax = base of the neck
//   lowerneck = mid neck   upperneck = top of the neck (skull base)   head = upper head
//   lclavicle = left shoulder   lhumerus = left elbow   lradius = left wrist
//   lwrist, lhand, lfingers = points along the hand in line with the forearm (the wrist
//   bone's ry dof is the forearm twist)   lthumb = thumb tip;   r... the same, right.
// offset_b = direction_b * length_b (direction normalised; rest-pose world axes).
// Bone rotations chain as R_b = R_parent(b) C_b M_b C_b^-1 (root: R_root = C M C^-1
// with C from `orientation` in the root's `axis` order), C_b the bone's `axis ax ay az
// ORDER` rotation and M_b the AMC dof rotation; both compose in the Acclaim (fixed axes,
// first letter first) order: "XYZ" -> Rz Ry Rx, "dof rx ry rz" -> Rz Ry Rx. The bone's
// end is its start + R_b offset_b. To keep the FK above exact, the G stored at a point
// is the rotation of the bone(s) leaving it:
//   * a point where exactly one bone c starts has G = R_c (so joint "lfemur", the knee,
//     carries the shin's rotation, like the BVH joint at the knee);
//   * where several bones start (the root; thorax; lwrist, rwrist in CMU), the point has
//     G = the rotation of the bone ending there (root: R_root); a starting bone without
//     rotation dofs (R_c = R_parent: lhipjoint, rhipjoint) hangs from it directly, and
//     each one with rotation dofs hangs from an extra zero-offset joint "<c>_start" at
//     the same point with G = R_c (CMU: lowerback_start, lowerneck_start,
//     lclavicle_start, rclavicle_start, lhand_start, lthumb_start, rhand_start,
//     rthumb_start);
//   * a bone end where nothing starts (head, ltoes, lfingers, ...) has G = its own R_b.
// The root position per frame is `position` + (TX, TY, TZ). A bone's tx ty tz dofs
// move its end (and what hangs from it) by R_parent C t, its l dof by R_b direction l
// (both in t of the bone's joint); its start, the parent's end, stays. Lengths in metres: ASF length x 0.0254 / (:units length), e.g. CMU's
// "length 0.45" makes one unit 1/0.45 inch = 0.056444 m. Angles follow ":units angle"
// (deg or rad), unless the AMC says :DEGREES or :RADIANS. AMC carries no frame rate
// (CMU captured at 120 Hz).
//
// Errors (malformed or truncated files, unknown names) throw nn::IoError
// "PATH:LINE: problem"; a missing file throws "PATH: cannot open: ...".
#pragma once

#include <string>
#include <vector>

#include <Eigen/Core>

namespace mocap {

using Mat3 = Eigen::Matrix3d;
using Vec3 = Eigen::Vector3d;

struct Joint {
  std::string name;
  int parent = -1;             // index of the parent joint (always smaller), -1 for the root
  Vec3 offset = Vec3::Zero();  // rest offset from the parent joint (root: rest position), metres, rest world axes
};

struct Clip {
  std::string source;         // the file(s) it came from
  double fps = 0;             // frames per second
  std::vector<Joint> joints;  // joints[0] is the root; parents come before children
  int frames = 0;
  std::vector<Vec3> root_position;  // [frames] metres, world
  std::vector<Mat3> rotations;      // [frames * joints] global rotation G of each joint, world
  std::vector<Vec3> translations;   // [frames * joints] t_j (parent's frame, metres), or empty when all zero

  int joint_count() const { return int(joints.size()); }
  const Mat3& rotation(int frame, int joint) const { return rotations[size_t(frame) * joints.size() + size_t(joint)]; }
  // Forward kinematics of one frame: global joint positions in metres (and the global
  // rotations, a copy of this frame's). Either output may be null. Throws
  // std::out_of_range for a frame outside [0, frames).
  void pose(int frame, std::vector<Mat3>* global_rotations, std::vector<Vec3>* positions) const;
  std::vector<Vec3> positions(int frame) const;
  // The rest pose (G = I, t = 0): joint positions in metres.
  std::vector<Vec3> rest_positions() const;
  int find(const std::string& name) const;  // -1 if absent
  // The clip at another frame rate, same start time and duration: output frame i is at
  // time i / fps; rotations by slerp, translations by lerp between the two nearest
  // input frames (an input frame hit exactly is copied). Throws std::invalid_argument
  // for fps <= 0.
  Clip resampled(double fps) const;
};

// BVH. scale converts the file's length unit to metres.
Clip read_bvh(const std::string& path, double scale = 0.01);
Clip parse_bvh(const std::string& text, const std::string& source, double scale = 0.01);

// The parsed ASF skeleton (angles in radians, lengths in ASF units).
enum class Dof { RX, RY, RZ, TX, TY, TZ, L };
struct AsfBone {
  std::string name;
  int parent = -1;                // index into Asf::bones, -1 for the root
  Vec3 direction = Vec3::Zero();  // unit, rest world axes
  double length = 0;
  Vec3 axis = Vec3::Zero();  // the `axis` angles (radians) about x, y, z
  char axis_order[3] = {'X', 'Y', 'Z'};
  std::vector<Dof> dofs;  // in AMC value order
};
struct Asf {
  std::string source;
  double metres_per_unit = 0.0254;  // 0.0254 / (:units length)
  bool degrees = true;              // :units angle
  std::vector<Dof> root_order;      // AMC value order of the root ("order TX TY TZ RX RY RZ")
  char root_axis[3] = {'X', 'Y', 'Z'};
  Vec3 root_position = Vec3::Zero();        // ASF units
  Vec3 root_orientation = Vec3::Zero();     // radians about x, y, z
  std::vector<AsfBone> bones;               // parents before children (hierarchy order)
  int find(const std::string& name) const;  // -1 if absent
};

Asf read_asf(const std::string& path);
Asf parse_asf(const std::string& text, const std::string& source);
// An AMC motion of this skeleton, as a Clip (joints as described above).
Clip read_amc(const Asf& asf, const std::string& amc_path, double fps = 120);
Clip parse_amc(const Asf& asf, const std::string& text, const std::string& source, double fps = 120);
// The skeleton alone: a Clip with no frames (its rest_positions() is the ASF rest pose).
Clip asf_skeleton(const Asf& asf);

}  // namespace mocap
