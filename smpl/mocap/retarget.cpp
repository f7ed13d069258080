#include "smpl/mocap/retarget.h"

#include <algorithm>
#include <cmath>

#include <Eigen/SVD>

#include "nn/io/io.h"
#include "nn/io/json.h"
#include "smpl/rotation.h"

namespace smpl {

JointMap JointMap::load(const std::string& path) {
  json::Value js;
  try {
    js = json::Value::parse(nn::read_file(path), path);
  } catch (const json::Error& e) {
    throw nn::IoError(e.what());
  }
  JointMap m;
  try {
    m.name = js.at("name").as_string();
    const json::Value& joints = js.at("joints");
    m.sources.resize(kJoints);
    for (int j = 0; j < kJoints; ++j) {
      const json::Value* v = joints.find(kJointNames[j]);
      if (!v) throw nn::IoError(path + ": no entry for SMPL joint \"" + std::string(kJointNames[j]) + "\"");
      for (const json::Value& n : v->elements()) m.sources[size_t(j)].push_back(n.as_string());
      if (m.sources[size_t(j)].empty()) throw nn::IoError(path + ": joint \"" + std::string(kJointNames[j]) + "\" maps to nothing");
    }
    if (const json::Value* d = js.find("drop_first_frames")) {
      const double k = d->as_number();
      if (!(k >= 0 && k <= 1000 && k == std::floor(k))) throw nn::IoError(path + ": \"drop_first_frames\" must be an integer in [0, 1000]");
      m.drop_first_frames = int(k);
    }
    for (const auto& kv : joints.members()) {
      bool known = false;
      for (const char* n : kJointNames) known = known || kv.first == n;
      if (!known) throw nn::IoError(path + ": unknown SMPL joint name \"" + kv.first + "\"");
    }
  } catch (const json::Error& e) {
    throw nn::IoError(path + ": " + e.what());
  }
  return m;
}

JointMap JointMap::detect(const mocap::Clip& clip, const std::string& folder) {
  std::string missing;
  const std::string dir = nn::resource_path(folder);
  for (const char* file : {"cmu_daz_bvh.json", "cmu_asf.json", "cmu_names_bvh.json", "cmu_motionbuilder_bvh.json", "cc_base_bvh.json"}) {
    const JointMap m = load(dir + "/" + file);
    std::string absent;
    for (const auto& names : m.sources)
      for (const std::string& n : names)
        if (clip.find(n) < 0) absent += (absent.empty() ? "" : ", ") + n;
    if (absent.empty()) return m;
    missing += std::string("\n  ") + file + ": no " + absent;
  }
  throw nn::IoError(clip.source + ": no joint map fits this skeleton:" + missing);
}

mocap::Clip drop_first_frames(const mocap::Clip& clip, int k) {
  mocap::Clip out = clip;
  k = std::max(0, std::min(k, clip.frames));
  const size_t J = clip.joints.size();
  out.frames = clip.frames - k;
  out.root_position.erase(out.root_position.begin(), out.root_position.begin() + k);
  out.rotations.erase(out.rotations.begin(), out.rotations.begin() + std::ptrdiff_t(size_t(k) * J));
  if (!out.translations.empty()) out.translations.erase(out.translations.begin(), out.translations.begin() + std::ptrdiff_t(size_t(k) * J));
  return out;
}

std::vector<Vec3> landmarks(const mocap::Clip& clip, const JointMap& map, int frame, bool rest) {
  const std::vector<mocap::Vec3> p = rest ? clip.rest_positions() : clip.positions(frame);
  std::vector<Vec3> out(kJoints, Vec3::Zero());
  for (int j = 0; j < kJoints; ++j) {
    for (const std::string& n : map.sources[size_t(j)]) out[size_t(j)] += p[size_t(clip.find(n))];
    out[size_t(j)] /= double(map.sources[size_t(j)].size());
  }
  return out;
}

namespace {

// The rotation R minimising sum_k w_k |R a_k - b_k|^2 over unit vectors (Kabsch); with
// one vector, the minimal rotation.
Mat3 align(const std::vector<Vec3>& a, const std::vector<Vec3>& b) {
  if (a.size() == 1) return minimal_rotation(a[0], b[0]);
  Mat3 H = Mat3::Zero();
  for (size_t k = 0; k < a.size(); ++k) H += b[k].normalized() * a[k].normalized().transpose();
  return project_to_so3(H);
}

std::vector<std::vector<int>> children() {
  std::vector<std::vector<int>> ch(kJoints);
  for (int j = 1; j < kJoints; ++j) ch[size_t(kParents[j])].push_back(j);
  return ch;
}

double leg_length(const std::vector<Vec3>& J) {
  return 0.5 * ((J[1] - J[4]).norm() + (J[4] - J[7]).norm() + (J[2] - J[5]).norm() + (J[5] - J[8]).norm());
}

}  // namespace

Motion retarget(const mocap::Clip& clip, const JointMap& map, const BodyModel& model, const double* beta, int nbeta) {
  for (const auto& names : map.sources)
    for (const std::string& n : names)
      if (clip.find(n) < 0) throw nn::IoError(clip.source + ": joint \"" + n + "\" of map \"" + map.name + "\" is not in the skeleton");
  const std::vector<double> Jm = model.shaped_joints(beta, nbeta);
  std::vector<Vec3> ours(kJoints);
  for (int j = 0; j < kJoints; ++j) ours[size_t(j)] = Vec3(Jm[size_t(j) * 3], Jm[size_t(j) * 3 + 1], Jm[size_t(j) * 3 + 2]);
  const std::vector<Vec3> src_rest = landmarks(clip, map, 0, true);
  const auto ch = children();
  // Rest alignment per joint; a leaf takes its parent's.
  Mat3 A[kJoints];
  for (int j = 0; j < kJoints; ++j) {
    if (ch[size_t(j)].empty()) {
      A[j] = A[kParents[j]];
      continue;
    }
    std::vector<Vec3> a, b;
    for (int c : ch[size_t(j)]) {
      const Vec3 s = src_rest[size_t(c)] - src_rest[size_t(j)];
      if (s.norm() < 1e-6) continue;  // the source places both at one point: no direction
      a.push_back(ours[size_t(c)] - ours[size_t(j)]);
      b.push_back(s);
    }
    A[j] = a.empty() ? (j == 0 ? Mat3::Identity() : A[kParents[j]]) : align(a, b);
  }
  std::vector<int> rot_joint(kJoints);
  for (int j = 0; j < kJoints; ++j) rot_joint[size_t(j)] = clip.find(map.sources[size_t(j)][0]);

  Motion m;
  m.source = clip.source;
  m.fps = clip.fps;
  m.frames = clip.frames;
  m.scale = leg_length(ours) / leg_length(src_rest);
  m.pose.assign(size_t(clip.frames) * kPoseDims, 0.0);
  m.transl.assign(size_t(clip.frames) * 3, 0.0);
  std::vector<mocap::Mat3> G;
  std::vector<mocap::Vec3> P;
  double src_floor = 1e300;
  for (int f = 0; f < clip.frames; ++f) {
    clip.pose(f, &G, &P);
    Mat3 Gs[kJoints];
    for (int j = 0; j < kJoints; ++j) {
      Gs[j] = G[size_t(rot_joint[size_t(j)])] * A[j];
      const Mat3 local = j == 0 ? Gs[0] : Mat3(Gs[kParents[j]].transpose() * Gs[j]);
      const Vec3 w = matrix_to_axis_angle(local);
      for (int c = 0; c < 3; ++c) m.pose[size_t(f) * kPoseDims + size_t(j) * 3 + size_t(c)] = w(c);
    }
    Vec3 pelvis = Vec3::Zero();
    for (const std::string& n : map.sources[0]) pelvis += P[size_t(clip.find(n))];
    pelvis /= double(map.sources[0].size());
    for (int c = 0; c < 3; ++c) m.transl[size_t(f) * 3 + size_t(c)] = m.scale * pelvis(c) - ours[0](c);
    for (int j : {7, 8, 10, 11})
      for (const std::string& n : map.sources[size_t(j)]) src_floor = std::min(src_floor, P[size_t(clip.find(n))].y());
  }
  // Lift so that the model's lowest foot joint matches the source's, scaled.
  double our_floor = 1e300;
  for (int f = 0; f < clip.frames; ++f) {
    const std::vector<Vec3> J = motion_joints(model, beta, nbeta, m, f);
    for (int j : {7, 8, 10, 11}) our_floor = std::min(our_floor, J[size_t(j)].y());
  }
  if (clip.frames > 0) {
    const double lift = m.scale * src_floor - our_floor;
    for (int f = 0; f < clip.frames; ++f) m.transl[size_t(f) * 3 + 1] += lift;
  }
  return m;
}

std::vector<Vec3> motion_joints(const BodyModel& model, const double* beta, int nbeta, const Motion& m, int frame) {
  const std::vector<double> Jm = model.shaped_joints(beta, nbeta);
  std::vector<Vec3> J(kJoints), out(kJoints);
  Mat3 G[kJoints];
  for (int j = 0; j < kJoints; ++j) {
    J[size_t(j)] = Vec3(Jm[size_t(j) * 3], Jm[size_t(j) * 3 + 1], Jm[size_t(j) * 3 + 2]);
    const double* w = &m.pose[size_t(frame) * kPoseDims + size_t(j) * 3];
    const Mat3 R = axis_angle_to_matrix(Vec3(w[0], w[1], w[2]));
    if (j == 0) {
      G[0] = R;
      out[0] = J[0];
    } else {
      const int p = kParents[j];
      G[j] = G[p] * R;
      out[size_t(j)] = out[size_t(p)] + G[p] * (J[size_t(j)] - J[size_t(p)]);
    }
  }
  const Vec3 t(m.transl[size_t(frame) * 3], m.transl[size_t(frame) * 3 + 1], m.transl[size_t(frame) * 3 + 2]);
  for (Vec3& p : out) p += t;
  return out;
}

void mirror_pose(const double in[kPoseDims], double out[kPoseDims]) {
  double tmp[kPoseDims];
  for (int j = 0; j < kJoints; ++j) {
    const double* w = in + 3 * kMirrorJoints[j];
    tmp[3 * j] = w[0];
    tmp[3 * j + 1] = -w[1];
    tmp[3 * j + 2] = -w[2];
  }
  std::copy(tmp, tmp + kPoseDims, out);
}

}  // namespace smpl
