#include "smpl/body_layer.h"

#include <stdexcept>
#include <string>

namespace smpl {

using nn::Shape;
using nn::Tensor;

namespace {
template <typename T>
Tensor<T> constant_view(const std::vector<T>& v, const Shape& s) {
  return Tensor<T>{const_cast<T*>(v.data()), nullptr, s};  // read-only by convention
}
}  // namespace

template <typename T>
BodyLayer<T>::BodyLayer(const BodyModel& model) : m_(&model) {
  const int B = model.B;
  j_template_.assign(model.J_template.begin(), model.J_template.end());
  j_dirs_.assign(model.J_shapedirs.begin(), model.J_shapedirs.end());
  std::vector<int> all(size_t(model.V));
  for (int v = 0; v < model.V; ++v) all[size_t(v)] = v;
  all_ = make_subset(all);
  std::vector<int> pts = model.surface_vertex_ids;
  pts.insert(pts.end(), model.extra_vertex_ids.begin(), model.extra_vertex_ids.end());
  points_ = make_subset(pts);
  extra_ = make_subset(model.extra_vertex_ids);
  eye_.assign(23 * 9, T(0));
  for (int j = 0; j < 23; ++j) eye_[size_t(j) * 9] = eye_[size_t(j) * 9 + 4] = eye_[size_t(j) * 9 + 8] = T(1);
  (void)B;
}

template <typename T>
typename BodyLayer<T>::Subset BodyLayer<T>::make_subset(const std::vector<int>& ids) const {
  const BodyModel& m = *m_;
  Subset s;
  s.ids = ids;
  const size_t P = ids.size(), B = size_t(m.B);
  s.rest.resize(P * 3);
  s.dirs.resize(P * 3 * B);
  s.weights.resize(P * kJoints);
  if (!m.posedirs.empty()) s.pose.resize(P * 3 * kPoseBlend);
  for (size_t i = 0; i < P; ++i) {
    const size_t v = size_t(ids[i]);
    for (int c = 0; c < 3; ++c) {
      s.rest[i * 3 + size_t(c)] = T(m.v_template[v * 3 + size_t(c)]);
      for (size_t b = 0; b < B; ++b) s.dirs[(i * 3 + size_t(c)) * B + b] = T(m.shapedirs[(v * 3 + size_t(c)) * B + b]);
      for (size_t k = 0; k < s.pose.size() / (P * 3); ++k)
        s.pose[(i * 3 + size_t(c)) * kPoseBlend + k] = T(m.posedirs[(v * 3 + size_t(c)) * kPoseBlend + k]);
    }
    for (int j = 0; j < kJoints; ++j) s.weights[i * kJoints + size_t(j)] = T(m.weights[v * kJoints + size_t(j)]);
  }
  return s;
}

namespace {
template <typename T>
void check_inputs(const BodyModel& m, const Tensor<T>& beta, const Tensor<T>& pose, const Tensor<T>* transl) {
  if (pose.ndim() != 3 || pose.dim(1) != kJoints || pose.dim(2) != 3)
    throw std::invalid_argument("body model: pose must be [N, 24, 3], got " + pose.shape.str());
  const int N = pose.dim(0);
  if (beta.ndim() != 2 || (beta.dim(0) != N && beta.dim(0) != 1) || beta.dim(1) > m.B)
    throw std::invalid_argument("body model: beta must be [N or 1, <= " + std::to_string(m.B) + "], got " + beta.shape.str());
  if (transl && (transl->ndim() != 2 || transl->dim(0) != N || transl->dim(1) != 3))
    throw std::invalid_argument("body model: transl must be [N, 3], got " + transl->shape.str());
}
}  // namespace

template <typename T>
typename BodyLayer<T>::Posed BodyLayer<T>::pose_skeleton(nn::Tape<T>& tp, const Tensor<T>& beta, const Tensor<T>& pose,
                                                         const Tensor<T>* transl) const {
  check_inputs(*m_, beta, pose, transl);
  const int N = pose.dim(0), nb = beta.dim(1), B = m_->B;
  // Joints of the shaped rest mesh: J_template + J_shapedirs[:, :nb] beta.
  Tensor<T> jd = constant_view(j_dirs_, Shape{kJoints * 3, B});
  if (nb < B) jd = nn::slice(tp, jd, 1, 0, nb);
  Tensor<T> jt = constant_view(j_template_, Shape{kJoints * 3});
  Tensor<T> J = nn::reshape(tp, nn::linear(tp, beta, jd, &jt), Shape{beta.dim(0), kJoints, 3});
  if (beta.dim(0) != N) J = nn::add(tp, tp.zeros(Shape{N, kJoints, 3}), J);  // broadcast to every frame
  Posed out;
  out.joints_rest = J;
  out.G = nn::kinematic_chain(tp, nn::rodrigues(tp, pose), J, m_->parents);
  Tensor<T> posed = nn::reshape(tp, nn::slice(tp, out.G, 3, 3, 4), Shape{N, kJoints, 3});
  if (transl) posed = nn::add(tp, posed, nn::reshape(tp, *transl, Shape{N, 1, 3}));
  out.joints = posed;
  return out;
}

template <typename T>
Tensor<T> BodyLayer<T>::skin_subset(nn::Tape<T>& tp, const Subset& s, const Tensor<T>& beta, const Tensor<T>& R, const Posed& posed,
                                    const Tensor<T>* transl) const {
  const int N = posed.G.dim(0), P = int(s.ids.size()), nb = beta.dim(1), B = m_->B;
  Tensor<T> dirs = constant_view(s.dirs, Shape{P * 3, B});
  if (nb < B) dirs = nn::slice(tp, dirs, 1, 0, nb);
  Tensor<T> rest = constant_view(s.rest, Shape{P * 3});
  Tensor<T> X = nn::reshape(tp, nn::linear(tp, beta, dirs, &rest), Shape{beta.dim(0), P, 3});
  if (!s.pose.empty()) {  // pose blend shapes from vec(R_j - I), j = 1..23
    Tensor<T> eye = constant_view(eye_, Shape{23, 3, 3});
    Tensor<T> feat = nn::reshape(tp, nn::sub(tp, nn::slice(tp, R, 1, 1, kJoints), eye), Shape{N, kPoseBlend});
    Tensor<T> pd = constant_view(s.pose, Shape{P * 3, kPoseBlend});
    X = nn::add(tp, X, nn::reshape(tp, nn::linear(tp, feat, pd), Shape{N, P, 3}));
  }
  Tensor<T> Y = nn::skin(tp, posed.G, posed.joints_rest, X, constant_view(s.weights, Shape{P, kJoints}));
  if (transl) Y = nn::add(tp, Y, nn::reshape(tp, *transl, Shape{N, 1, 3}));
  return Y;
}

template <typename T>
Tensor<T> BodyLayer<T>::joints24(nn::Tape<T>& tp, const Tensor<T>& beta, const Tensor<T>& pose, const Tensor<T>* transl) const {
  return pose_skeleton(tp, beta, pose, transl).joints;
}

template <typename T>
Tensor<T> BodyLayer<T>::vertices(nn::Tape<T>& tp, const Tensor<T>& beta, const Tensor<T>& pose, const Tensor<T>* transl) const {
  const Posed p = pose_skeleton(tp, beta, pose, transl);
  const Tensor<T> R = m_->posedirs.empty() ? Tensor<T>{} : nn::rodrigues(tp, pose);
  return skin_subset(tp, all_, beta, R, p, transl);
}

template <typename T>
Tensor<T> BodyLayer<T>::joints45(nn::Tape<T>& tp, const Tensor<T>& beta, const Tensor<T>& pose, const Tensor<T>* transl) const {
  const Posed p = pose_skeleton(tp, beta, pose, transl);
  const Tensor<T> R = m_->posedirs.empty() ? Tensor<T>{} : nn::rodrigues(tp, pose);
  return nn::concat(tp, {p.joints, skin_subset(tp, extra_, beta, R, p, transl)}, 1);
}

template <typename T>
Tensor<T> BodyLayer<T>::points(nn::Tape<T>& tp, const Tensor<T>& beta, const Tensor<T>& pose, const Tensor<T>* transl) const {
  const Posed p = pose_skeleton(tp, beta, pose, transl);
  const Tensor<T> R = m_->posedirs.empty() ? Tensor<T>{} : nn::rodrigues(tp, pose);
  const Tensor<T> Y = skin_subset(tp, points_, beta, R, p, transl);
  return nn::concat(tp, {nn::slice(tp, Y, 1, 0, kSurface), p.joints, nn::slice(tp, Y, 1, kSurface, kSurface + kExtra)}, 1);
}

template class BodyLayer<float>;
template class BodyLayer<double>;

}  // namespace smpl
