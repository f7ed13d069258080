// smpl/body_layer.h — the differentiable forward of a BodyModel on nn's tape:
// shape blend -> joint regression -> pose blend -> forward kinematics -> skinning.
//
// Three paths, batched over N frames, gradients w.r.t. beta, pose and transl:
//   vertices(): the full mesh                       [N, V, 3]
//   joints45(): the 24 joints + 21 vertex keypoints [N, 45, 3]
//   points():   the prior's 283 points              [N, 283, 3]
//               (238 surface vertices, then the 45 joints)
// Joints never touch the mesh: they come from J_template + J_shapedirs beta
// (precomputed), and the vertex paths skin only the vertices they need.
// Inputs: beta [N or 1, B] (B <= the model's), pose [N, 24, 3] axis-angle (pose[:, 0]
// is the pelvis orientation), transl [N, 3] or none.
#pragma once

#include <vector>

#include "nn/ops.h"
#include "smpl/body_model.h"

namespace smpl {

template <typename T>
class BodyLayer {
 public:
  explicit BodyLayer(const BodyModel& model);
  const BodyModel& model() const { return *m_; }

  nn::Tensor<T> vertices(nn::Tape<T>& tp, const nn::Tensor<T>& beta, const nn::Tensor<T>& pose,
                         const nn::Tensor<T>* transl = nullptr) const;
  nn::Tensor<T> joints45(nn::Tape<T>& tp, const nn::Tensor<T>& beta, const nn::Tensor<T>& pose,
                         const nn::Tensor<T>* transl = nullptr) const;
  nn::Tensor<T> points(nn::Tape<T>& tp, const nn::Tensor<T>& beta, const nn::Tensor<T>& pose, const nn::Tensor<T>* transl = nullptr) const;
  // The 24 posed skeleton joints only [N, 24, 3].
  nn::Tensor<T> joints24(nn::Tape<T>& tp, const nn::Tensor<T>& beta, const nn::Tensor<T>& pose,
                         const nn::Tensor<T>* transl = nullptr) const;

  // Vertex ids of the point path: the 238 surface vertices, then the 21 keypoint vertices.
  const std::vector<int>& point_vertex_ids() const { return points_.ids; }

 private:
  // The constant rows of the model for one subset of vertices.
  struct Subset {
    std::vector<int> ids;
    std::vector<T> rest;     // [P * 3]
    std::vector<T> dirs;     // [P * 3, B]
    std::vector<T> pose;     // [P * 3, 207] or empty
    std::vector<T> weights;  // [P, 24]
  };
  struct Posed {
    nn::Tensor<T> G, joints_rest, joints;  // [N,24,3,4], [N,24,3], [N,24,3] (translated)
  };
  const BodyModel* m_;
  std::vector<T> j_template_, j_dirs_;  // [72], [72, B]
  Subset all_, points_, extra_;
  std::vector<T> eye_;  // 23 identity matrices [23, 3, 3] for the pose feature

  Subset make_subset(const std::vector<int>& ids) const;
  Posed pose_skeleton(nn::Tape<T>& tp, const nn::Tensor<T>& beta, const nn::Tensor<T>& pose, const nn::Tensor<T>* transl) const;
  nn::Tensor<T> skin_subset(nn::Tape<T>& tp, const Subset& s, const nn::Tensor<T>& beta, const nn::Tensor<T>& R, const Posed& posed,
                            const nn::Tensor<T>* transl) const;
};

}  // namespace smpl
