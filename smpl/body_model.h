// smpl/body_model.h — a parametric body in SMPL's layout, as read-only data plus
// functions over it (smplfitter's design).
//
// Units are metres; the rest pose stands Y up, facing +Z, the subject's left at +X.
// Shape: beta [B] (unit variance per component). Pose: 24 axis-angle rotations,
// pose[0] the pelvis orientation phi and pose[1..23] the relative joint rotations
// theta. Position: the pelvis-rooted body is translated by p (camera coordinates).
//
// Files: an SMPL-layout .npz (docs/method.md §1): v_template (V,3), shapedirs (V,3,B),
// posedirs (V,3,207) or absent (zero), J_regressor (24,V), weights (V,24),
// kintree_table (2,24) (root parent 4294967295 or -1), f (F,3). Our own files add:
//   extra_joint_vertex_ids (21,)  the vertex keypoints (nose, eyes, ears, toes, heels,
//                                 finger tips; docs/method.md §1 order)
//   surface_vertex_ids (238,)     the prior's surface points
//   mirror_vertex_ids (V,)        left/right mirror of each vertex
//   height_vertex_ids (3,)        head top, left sole, right sole
//   mean_height (), mean_weight () the population means (m, kg) of the shape space
// A real SMPL file lacks them: the known SMPL ids are used, and the surface and mirror
// ids are computed by the same algorithms that made ours.
#pragma once

#include <string>
#include <vector>

namespace smpl {

constexpr int kJoints = 24;                    // skeleton joints
constexpr int kExtra = 21;                     // vertex keypoints
constexpr int kJoints45 = 45;                  // kJoints + kExtra
constexpr int kSurface = 238;                  // surface points of the prior
constexpr int kPoints = 283;                   // kSurface + kJoints45
constexpr int kPoseBlend = 207;                // 23 * 9
constexpr int kPoseDims = kJoints * 3;         // 72: a pose, phi then theta (axis-angle)
constexpr int kThetaDims = (kJoints - 1) * 3;  // 69: theta, the 23 relative rotations
constexpr int kCocoKeypoints = 17;             // COCO-17 keypoints
constexpr int kBody25Keypoints = 25;           // OpenPose BODY_25 keypoints

extern const int kParents[kJoints];
// The left/right counterpart of each joint (the centre line maps to itself).
extern const int kMirrorJoints[kJoints];
extern const char* const kJointNames[kJoints];
extern const char* const kExtraNames[kExtra];
// The 21 vertex keypoints and the height vertices of the real SMPL mesh (6890 vertices).
extern const int kSmplExtraVertexIds[kExtra];
extern const int kSmplHeightVertexIds[3];
// COCO-17 and OpenPose BODY_25 keypoints as indices into the 45 joints.
extern const int kCocoFrom45[kCocoKeypoints];
extern const int kBody25From45[kBody25Keypoints];
extern const char* const kCocoNames[kCocoKeypoints];

struct BodyModel {
  std::string source;  // the file it came from
  int V = 0, F = 0, B = 0;
  std::vector<double> v_template;   // [V, 3]
  std::vector<double> shapedirs;    // [V, 3, B]
  std::vector<double> posedirs;     // [V, 3, 207], empty when all zero
  std::vector<double> J_regressor;  // [24, V]
  std::vector<double> weights;      // [V, 24]
  std::vector<int> faces;           // [F, 3]
  int parents[kJoints];
  std::vector<int> extra_vertex_ids;     // [21]
  std::vector<int> surface_vertex_ids;   // [238]
  std::vector<int> mirror_vertex_ids;    // [V]
  int height_vertex_ids[3] = {0, 0, 0};  // head top, left sole, right sole
  double mean_height = 1.70, mean_weight = 70.0;

  // Derived by finalize(): the joints as a function of beta without touching vertices.
  std::vector<double> J_template;   // [24, 3]  = J_regressor v_template
  std::vector<double> J_shapedirs;  // [24, 3, B]

  // Reads an SMPL-layout .npz (ours or a user's SMPL). Throws nn::IoError naming the
  // file and the problem (missing key, wrong shape, bad kintree, ids out of range).
  static BodyModel load(const std::string& path);
  // Writes our layout (posedirs only if non-empty). Atomic.
  void save(const std::string& path) const;
  std::string to_bytes() const;  // the .npz save() writes
  // Checks sizes and indices, and computes J_template and J_shapedirs.
  void finalize();

  // The zero-pose mesh of shape beta ([B] or fewer leading components): [V, 3].
  std::vector<double> shaped_vertices(const double* beta, int nbeta) const;
  std::vector<double> shaped_joints(const double* beta, int nbeta) const;  // [24, 3]
  // The dominant (largest-weight) joint of each vertex.
  std::vector<int> vertex_part() const;
};

// ---- body measurements of the zero-pose shaped mesh (differentiable in beta) ------
// Each returns the value and, if grad is non-null, adds d value / d beta into grad[0..nbeta).
double body_height(const BodyModel& m, const double* beta, int nbeta, double* grad = nullptr);
double body_volume(const BodyModel& m, const double* beta, int nbeta, double* grad = nullptr);     // m^3
double body_weight(const BodyModel& m, const double* beta, int nbeta, double* grad = nullptr);     // kg, 985 kg/m^3
double shoulder_width(const BodyModel& m, const double* beta, int nbeta, double* grad = nullptr);  // |J16 - J17|
constexpr double kBodyDensity = 985.0;

// The mesh volume as the exact cubic polynomial in beta it is (sum of signed tetrahedra,
// each a triple product of vertices affine in beta), for fast repeated evaluation with
// its gradient (SHAPify evaluates it every iteration). Building it costs
// O(faces * nbeta^3) once; evaluating O(nbeta^3).
class VolumePolynomial {
 public:
  VolumePolynomial(const BodyModel& m, int nbeta);
  int nbeta() const { return nb_; }
  // Volume (m^3) of beta [nbeta]; adds d volume / d beta into grad if non-null.
  double volume(const double* beta, double* grad = nullptr) const;
  double weight(const double* beta, double* grad = nullptr) const;  // kg (kBodyDensity)

 private:
  int nb_;
  double c0_ = 0;
  std::vector<double> c1_, c2_, c3_;  // [nb], [nb, nb], [nb, nb, nb]; volume = (sum) / 6
};

// ---- point sets chosen from the mesh ----------------------------------------------
// 238 well-spread surface vertices: farthest-point sampling over the rest mesh with
// distances scaled by 1.5 on the hands, feet and head (denser extremities), seeded at
// the vertex nearest the pelvis. Deterministic.
std::vector<int> choose_surface_vertices(const BodyModel& m, int count = kSurface);
// For each vertex, the vertex nearest to its mirror image (x -> -x) on the rest mesh.
std::vector<int> compute_mirror_vertices(const BodyModel& m);

// OBJ export of a mesh (vertices [V,3] metres, faces [F,3] zero-based). Atomic.
void write_obj(const std::string& path, const std::vector<double>& vertices, const std::vector<int>& faces);
void write_obj(const std::string& path, const float* vertices, int V, const std::vector<int>& faces);

}  // namespace smpl
