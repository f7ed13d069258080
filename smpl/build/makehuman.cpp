#include "smpl/build/makehuman.h"

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <map>
#include <set>
#include <stdexcept>

#include <Eigen/Dense>

#include "nn/io/io.h"
#include "nn/io/json.h"
#include "nn/kernels.h"
#include "nn/parallel.h"
#include "nn/rng.h"
#include "smpl/rotation.h"

namespace smpl {

namespace {

constexpr int kAllVerts = 19158;   // base.obj, helpers included
constexpr int kBodyVerts = 13380;  // the "body" group: vertices 0 .. 13379
constexpr double kDecimetre = 0.1;
// In the PCA the joints weigh as much as this many times their coordinates, so that
// the shape space spans how the rig's joints move (72 numbers against 40,140).
constexpr double kJointScale = 10.0;

// ---------------------------------------------------------------------------
// The rig's bones on SMPL's 24 joints. Weights of all listed bones merge into the
// joint; the joint sits at the mean of the heads of its location bones.
struct BoneMap {
  const char* joint;
  std::vector<const char*> weight_bones;
  std::vector<const char*> location_bones;
};

const std::vector<BoneMap>& bone_map() {
  static const std::vector<BoneMap> m = {
      {"pelvis", {"Root", "pelvis"}, {"pelvis"}},
      {"left_hip", {"thigh_l"}, {"thigh_l"}},
      {"right_hip", {"thigh_r"}, {"thigh_r"}},
      {"spine1", {"spine_01"}, {"spine_01"}},
      {"left_knee", {"calf_l"}, {"calf_l"}},
      {"right_knee", {"calf_r"}, {"calf_r"}},
      {"spine2", {"spine_02"}, {"spine_02"}},
      {"left_ankle", {"foot_l"}, {"foot_l"}},
      {"right_ankle", {"foot_r"}, {"foot_r"}},
      {"spine3", {"spine_03"}, {"spine_03"}},
      {"left_foot", {"ball_l"}, {"ball_l"}},
      {"right_foot", {"ball_r"}, {"ball_r"}},
      {"neck", {"neck_01"}, {"neck_01"}},
      {"left_collar", {"clavicle_l"}, {"clavicle_l"}},
      {"right_collar", {"clavicle_r"}, {"clavicle_r"}},
      {"head", {"head"}, {"head"}},
      {"left_shoulder", {"upperarm_l"}, {"upperarm_l"}},
      {"right_shoulder", {"upperarm_r"}, {"upperarm_r"}},
      {"left_elbow", {"lowerarm_l"}, {"lowerarm_l"}},
      {"right_elbow", {"lowerarm_r"}, {"lowerarm_r"}},
      {"left_wrist", {"hand_l"}, {"hand_l"}},
      {"right_wrist", {"hand_r"}, {"hand_r"}},
      {"left_hand",
       {"thumb_01_l", "thumb_02_l", "thumb_03_l", "index_01_l", "index_02_l", "index_03_l", "middle_01_l", "middle_02_l", "middle_03_l",
        "ring_01_l", "ring_02_l", "ring_03_l", "pinky_01_l", "pinky_02_l", "pinky_03_l"},
       {"index_01_l", "middle_01_l", "ring_01_l", "pinky_01_l"}},  // SMPL's hand joint: at the knuckles
      {"right_hand",
       {"thumb_01_r", "thumb_02_r", "thumb_03_r", "index_01_r", "index_02_r", "index_03_r", "middle_01_r", "middle_02_r", "middle_03_r",
        "ring_01_r", "ring_02_r", "ring_03_r", "pinky_01_r", "pinky_02_r", "pinky_03_r"},
       {"index_01_r", "middle_01_r", "ring_01_r", "pinky_01_r"}},
  };
  return m;
}

// ---------------------------------------------------------------------------
// Files

struct Mesh {
  std::vector<double> v;                // [kAllVerts, 3] decimetres
  std::vector<std::vector<int>> polys;  // zero-based
};

Mesh read_obj(const std::string& path) {
  const std::string text = nn::read_file(path);
  Mesh m;
  size_t pos = 0;
  int line_no = 0;
  while (pos < text.size()) {
    size_t end = text.find('\n', pos);
    if (end == std::string::npos) end = text.size();
    const std::string line = text.substr(pos, end - pos);
    pos = end + 1;
    ++line_no;
    if (line.size() > 2 && line[0] == 'v' && line[1] == ' ') {
      double x, y, z;
      if (std::sscanf(line.c_str() + 2, "%lf %lf %lf", &x, &y, &z) != 3)
        throw nn::IoError(path + ":" + std::to_string(line_no) + ": bad vertex line");
      m.v.insert(m.v.end(), {x, y, z});
    } else if (line.size() > 2 && line[0] == 'f' && line[1] == ' ') {
      std::vector<int> poly;
      const char* p = line.c_str() + 2;
      while (*p) {
        while (*p == ' ') ++p;
        if (!*p || *p == '\r') break;
        char* e;
        const long idx = std::strtol(p, &e, 10);
        if (e == p) throw nn::IoError(path + ":" + std::to_string(line_no) + ": bad face line");
        poly.push_back(int(idx) - 1);
        p = e;
        while (*p && *p != ' ') ++p;  // skip /vt/vn
      }
      m.polys.push_back(poly);
    }
  }
  if (int(m.v.size() / 3) != kAllVerts)
    throw nn::IoError(path + ": expected " + std::to_string(kAllVerts) + " vertices (MakeHuman hm08), found " +
                      std::to_string(m.v.size() / 3));
  return m;
}

// A shape target: sparse vertex offsets in decimetres.
struct Target {
  std::vector<int> idx;
  std::vector<float> d;  // [n, 3]
};

Target read_target(const std::string& path) {
  Target t;
  if (!nn::file_exists(path)) return t;  // a missing target means no offset
  const std::string text = nn::gunzip(nn::read_file(path), path);
  const char* p = text.c_str();
  const char* end = p + text.size();
  while (p < end) {
    while (p < end && (*p == '\n' || *p == '\r' || *p == ' ')) ++p;
    if (p >= end) break;
    if (*p == '#') {
      while (p < end && *p != '\n') ++p;
      continue;
    }
    char* e;
    const long i = std::strtol(p, &e, 10);
    float d[3];
    const char* q = e;
    for (float& x : d) {
      x = std::strtof(q, &e);
      q = e;
    }
    if (e == p || i < 0 || i >= kAllVerts) throw nn::IoError(path + ": bad target line");
    t.idx.push_back(int(i));
    t.d.insert(t.d.end(), d, d + 3);
    p = q;
    while (p < end && *p != '\n') ++p;
  }
  return t;
}

// A vertex id of a MakeHuman JSON file: a whole number naming one of base.obj's vertices.
int vertex_id(const json::Value& v, const std::string& path, const std::string& where) {
  const double x = v.as_number();
  if (!(x >= 0 && x < kAllVerts) || x != std::floor(x))
    throw nn::IoError(path + ": " + where + ": vertex id " + json::Value(x).dump() + " is not a vertex of base.obj (0 .. " +
                      std::to_string(kAllVerts - 1) + ")");
  return int(x);
}

std::map<std::string, std::vector<int>> read_groups(const std::string& path) {
  const json::Value js = json::Value::parse(nn::read_file(path), path);
  std::map<std::string, std::vector<int>> g;
  for (const auto& m : js.members()) {
    std::vector<int>& ids = g[m.first];
    for (const json::Value& r : m.second.elements())
      for (int i = vertex_id(r[0], path, "group \"" + m.first + "\""), last = vertex_id(r[1], path, "group \"" + m.first + "\""); i <= last;
           ++i)
        ids.push_back(i);
  }
  return g;
}

// ---------------------------------------------------------------------------
// Phenotypes and their meshes

struct Phenotype {
  double gender, age, muscle, weight, height, proportions;
  double race[3];  // african, asian, caucasian; sums to 1
};

// Piecewise-linear macro weights (the breakpoints of MakeHuman's targets/macrodetails/macro.json).
void blend2(double x, double lo, double hi, const char* a, const char* b, std::map<std::string, double>& w) {
  const double t = (x - lo) / (hi - lo);
  w[a] += 1 - t;
  w[b] += t;
}

std::map<std::string, double> macro_weights(const char* var, double x) {
  std::map<std::string, double> w;
  const std::string v = var;
  if (v == "gender") blend2(x, 0, 1, "female", "male", w);
  if (v == "age") {
    if (x < 0.1875)
      blend2(x, 0, 0.1875, "baby", "child", w);
    else if (x < 0.5)
      blend2(x, 0.1875, 0.5, "child", "young", w);
    else
      blend2(x, 0.5, 1, "young", "old", w);
  }
  if (v == "muscle" || v == "weight") {
    const std::string mn = "min" + v, av = "average" + v, mx = "max" + v;
    if (x < 0.5)
      blend2(x, 0, 0.5, mn.c_str(), av.c_str(), w);
    else
      blend2(x, 0.5, 1, av.c_str(), mx.c_str(), w);
  }
  if (v == "height") {
    if (x < 0.5)
      w["minheight"] = 1 - x / 0.5;
    else
      w["maxheight"] = (x - 0.5) / 0.5;
  }
  if (v == "proportions") {
    if (x < 0.5)
      w["uncommonproportions"] = 1 - x / 0.5;
    else
      w["idealproportions"] = (x - 0.5) / 0.5;
  }
  return w;
}

class TargetLibrary {
 public:
  explicit TargetLibrary(const std::string& dir) : dir_(dir + "/targets/macrodetails/") {}

  // The mesh of a phenotype, all vertices, metres.
  std::vector<double> mesh(const std::vector<double>& base, const Phenotype& ph) {
    std::vector<double> v = base;
    const auto G = macro_weights("gender", ph.gender), A = macro_weights("age", ph.age), M = macro_weights("muscle", ph.muscle),
               W = macro_weights("weight", ph.weight), H = macro_weights("height", ph.height),
               P = macro_weights("proportions", ph.proportions);
    const char* races[3] = {"african", "asian", "caucasian"};
    for (const auto& g : G)
      for (const auto& a : A) {
        const double ga = g.second * a.second;
        if (ga == 0) continue;
        for (int r = 0; r < 3; ++r) add(v, races[r] + ("-" + g.first + "-" + a.first), ga * ph.race[r]);
        for (const auto& m : M)
          for (const auto& w : W) {
            const double gamw = ga * m.second * w.second;
            if (gamw == 0) continue;
            const std::string stem = g.first + "-" + a.first + "-" + m.first + "-" + w.first;
            add(v, "universal-" + stem, gamw);
            for (const auto& h : H) add(v, "height/" + stem + "-" + h.first, gamw * h.second);
            for (const auto& p : P) add(v, "proportions/" + stem + "-" + p.first, gamw * p.second);
          }
      }
    for (double& x : v) x *= kDecimetre;
    return v;
  }

 private:
  std::string dir_;
  std::map<std::string, Target> cache_;

  void add(std::vector<double>& v, const std::string& name, double weight) {
    if (weight == 0) return;
    auto it = cache_.find(name);
    if (it == cache_.end()) it = cache_.emplace(name, read_target(dir_ + name + ".target.gz")).first;
    const Target& t = it->second;
    for (size_t k = 0; k < t.idx.size(); ++k)
      for (int c = 0; c < 3; ++c) v[size_t(t.idx[k]) * 3 + size_t(c)] += weight * double(t.d[k * 3 + size_t(c)]);
  }
};

// Adults, both sexes (or one), the full range of build: documented in the README.
Phenotype sample_phenotype(nn::Rng& rng, const std::string& gender) {
  auto beta22 = [&] {  // Beta(2, 2): the median of three uniforms
    double u[3] = {rng.uniform(), rng.uniform(), rng.uniform()};
    std::sort(u, u + 3);
    return u[1];
  };
  Phenotype p;
  if (gender == "female")
    p.gender = rng.uniform(0.0, 0.1);
  else if (gender == "male")
    p.gender = rng.uniform(0.9, 1.0);
  else {  // arcsine, Beta(1/2, 1/2): mostly clearly female or male
    const double s = std::sin(1.5707963267948966 * rng.uniform());
    p.gender = s * s;
  }
  p.age = rng.uniform(0.5, 0.875);  // 25 to ~70 years
  p.muscle = beta22();
  p.weight = 0.35 + 0.65 * beta22();  // MakeHuman's 0.5 is lean: centred at 0.675
  // MakeHuman's height macro spans about a metre from 0 to 1; N(0.5, 0.08) gives a
  // within-sex spread of about 7 cm, as in adult populations.
  p.height = std::min(1.0, std::max(0.0, rng.normal(0.5, 0.08)));
  p.proportions = beta22();
  double s = 0;
  for (double& r : p.race) s += (r = -std::log(1 - rng.uniform()));  // Dirichlet(1, 1, 1)
  for (double& r : p.race) r /= s;
  return p;
}

// ---------------------------------------------------------------------------
// Rig

struct Rig {
  std::vector<std::vector<int>> location_vertices;  // per SMPL joint: vertices whose mean places it
  std::vector<double> weights;                      // [kBodyVerts, 24], rows sum to 1
};

Rig read_rig(const std::string& dir, const std::map<std::string, std::vector<int>>& groups) {
  const std::string rig_path = dir + "/rigs/standard/rig.game_engine.json";
  const std::string w_path = dir + "/rigs/standard/weights.game_engine.json";
  const json::Value rig = json::Value::parse(nn::read_file(rig_path), rig_path);
  const json::Value wj = json::Value::parse(nn::read_file(w_path), w_path);
  const json::Value& bw = wj.at("weights");
  Rig r;
  r.weights.assign(size_t(kBodyVerts) * kJoints, 0.0);
  std::set<std::string> used;
  for (int j = 0; j < kJoints; ++j) {
    const BoneMap& bm = bone_map()[size_t(j)];
    std::vector<int> loc;
    for (const char* b : bm.location_bones) {
      const json::Value* bone = rig.find(b);
      if (!bone) throw nn::IoError(rig_path + ": no bone \"" + b + "\"");
      const json::Value& head = bone->at("head");
      const std::string strategy = head.at("strategy").as_string();
      std::vector<int> ids;
      if (strategy == "CUBE") {
        const std::string cube = head.at("cube_name").as_string();
        auto g = groups.find(cube);
        if (g == groups.end()) throw nn::IoError(rig_path + ": bone \"" + b + "\" uses unknown vertex group \"" + cube + "\"");
        ids = g->second;
      } else {
        for (const json::Value& v : head.at("vertex_indices").elements())
          ids.push_back(vertex_id(v, rig_path, std::string("bone \"") + b + "\""));
      }
      // Mean of means: each location bone counts once.
      for (int v : ids) loc.push_back(v);
      loc.push_back(-int(ids.size()) - 1);  // group separator, see joint_positions()
    }
    r.location_vertices.push_back(loc);
    for (const char* b : bm.weight_bones) {
      used.insert(b);
      const json::Value* list = bw.find(b);
      if (!list) continue;
      for (const json::Value& e : list->elements()) {
        const int v = vertex_id(e[0], w_path, std::string("weights of \"") + b + "\"");
        if (v < kBodyVerts) r.weights[size_t(v) * kJoints + size_t(j)] += e[1].as_number();
      }
    }
  }
  for (const auto& m : bw.members())
    if (!used.count(m.first)) throw nn::IoError(w_path + ": bone \"" + m.first + "\" is not mapped onto an SMPL joint");
  for (int v = 0; v < kBodyVerts; ++v) {
    double s = 0;
    for (int j = 0; j < kJoints; ++j) s += r.weights[size_t(v) * kJoints + size_t(j)];
    if (s <= 0) throw nn::IoError(w_path + ": body vertex " + std::to_string(v) + " has no skinning weight");
    for (int j = 0; j < kJoints; ++j) r.weights[size_t(v) * kJoints + size_t(j)] /= s;
  }
  return r;
}

// [24, 3] from a full mesh: the mean over location bones of the mean of their vertices.
std::vector<double> joint_positions(const Rig& rig, const std::vector<double>& v) {
  std::vector<double> J(size_t(kJoints) * 3, 0.0);
  for (int j = 0; j < kJoints; ++j) {
    double acc[3] = {0, 0, 0}, group[3] = {0, 0, 0};
    int ngroups = 0;
    for (int id : rig.location_vertices[size_t(j)]) {
      if (id < 0) {
        const int n = -id - 1;
        for (int c = 0; c < 3; ++c) {
          acc[c] += group[c] / n;
          group[c] = 0;
        }
        ++ngroups;
        continue;
      }
      for (int c = 0; c < 3; ++c) group[c] += v[size_t(id) * 3 + size_t(c)];
    }
    for (int c = 0; c < 3; ++c) J[size_t(j) * 3 + size_t(c)] = acc[c] / ngroups;
  }
  return J;
}

// ---------------------------------------------------------------------------
// Re-posing into SMPL's T-pose: the arm chain (shoulder -> elbow -> wrist -> hand)
// rotated so that each bone points along +-X, by the minimal rotation, through the
// model's own skinning. v: body vertices [kBodyVerts, 3]; J: [24, 3]; both updated.

void t_pose(std::vector<double>& v, std::vector<double>& J, const std::vector<double>& weights) {
  auto joint = [&](int j) { return Vec3(J[size_t(j) * 3], J[size_t(j) * 3 + 1], J[size_t(j) * 3 + 2]); };
  Mat3 local[kJoints];
  for (Mat3& R : local) R.setIdentity();
  for (int side = 0; side < 2; ++side) {
    const Vec3 target(side == 0 ? 1.0 : -1.0, 0, 0);
    const int chain[4] = {16 + side, 18 + side, 20 + side, 22 + side};  // shoulder, elbow, wrist, hand
    Mat3 global = Mat3::Identity();                                     // the chain's parents stay unrotated
    for (int k = 0; k < 3; ++k) {
      const Vec3 bone = global * (joint(chain[k + 1]) - joint(chain[k]));
      const Mat3 align = minimal_rotation(bone, target);
      local[chain[k]] = global.transpose() * align * global;
      global = global * local[chain[k]];
    }
  }
  // Forward kinematics, then skinning.
  Mat3 G[kJoints];
  Vec3 t[kJoints];
  for (int j = 0; j < kJoints; ++j) {
    const int p = kParents[j];
    if (p < 0) {
      G[j] = local[j];
      t[j] = joint(j);
    } else {
      G[j] = G[p] * local[j];
      t[j] = G[p] * (joint(j) - joint(p)) + t[p];
    }
  }
  std::vector<double> out(v.size());
  for (int i = 0; i < kBodyVerts; ++i) {
    const Vec3 x(v[size_t(i) * 3], v[size_t(i) * 3 + 1], v[size_t(i) * 3 + 2]);
    Vec3 y = Vec3::Zero();
    for (int j = 0; j < kJoints; ++j) {
      const double w = weights[size_t(i) * kJoints + size_t(j)];
      if (w != 0) y += w * (G[j] * (x - joint(j)) + t[j]);
    }
    for (int c = 0; c < 3; ++c) out[size_t(i) * 3 + size_t(c)] = y(c);
  }
  v = out;
  for (int j = 0; j < kJoints; ++j)
    for (int c = 0; c < 3; ++c) J[size_t(j) * 3 + size_t(c)] = t[j](c);
}

// ---------------------------------------------------------------------------
// Topology: triangles of the body and caps over its holes (the eye sockets), so that
// the volume is that of a closed surface.

std::vector<int> body_triangles(const Mesh& mesh, int* caps) {
  std::vector<int> tri;
  for (const auto& p : mesh.polys) {
    bool body = p.size() >= 3;
    for (int v : p) body = body && v < kBodyVerts;
    if (!body) continue;
    for (size_t k = 1; k + 1 < p.size(); ++k) tri.insert(tri.end(), {p[0], p[k], p[k + 1]});
  }
  std::map<std::pair<int, int>, int> edge_count;
  for (size_t f = 0; f < tri.size(); f += 3)
    for (int k = 0; k < 3; ++k) {
      const int a = tri[f + size_t(k)], b = tri[f + size_t((k + 1) % 3)];
      ++edge_count[{std::min(a, b), std::max(a, b)}];
    }
  std::map<int, int> next;  // boundary half-edges as the faces orient them
  for (size_t f = 0; f < tri.size(); f += 3)
    for (int k = 0; k < 3; ++k) {
      const int a = tri[f + size_t(k)], b = tri[f + size_t((k + 1) % 3)];
      if (edge_count[{std::min(a, b), std::max(a, b)}] == 1) next[a] = b;
    }
  *caps = 0;
  std::set<int> seen;
  for (const auto& e : next) {
    if (seen.count(e.first)) continue;
    std::vector<int> loop;
    int a = e.first;
    while (!seen.count(a) && next.count(a)) {
      seen.insert(a);
      loop.push_back(a);
      a = next[a];
    }
    if (a != e.first || loop.size() < 3) continue;  // not a simple closed loop: leave it
    for (size_t i = 1; i + 1 < loop.size(); ++i) tri.insert(tri.end(), {loop[0], loop[i + 1], loop[i]});
    ++*caps;
  }
  return tri;
}

// ---------------------------------------------------------------------------
// Keypoint vertices by geometric rules on a mesh with its joint cubes (A-pose base).

int nearest_body_vertex(const std::vector<double>& v, const Vec3& q) {
  int best = 0;
  double bd = 1e300;
  for (int i = 0; i < kBodyVerts; ++i) {
    const double d = (Vec3(v[size_t(i) * 3], v[size_t(i) * 3 + 1], v[size_t(i) * 3 + 2]) - q).squaredNorm();
    if (d < bd) {
      bd = d;
      best = i;
    }
  }
  return best;
}

std::vector<int> keypoint_vertices(const std::vector<double>& v, const std::map<std::string, std::vector<int>>& groups,
                                   const std::vector<int>& part, const std::string& src) {
  auto P = [&](int i) { return Vec3(v[size_t(i) * 3], v[size_t(i) * 3 + 1], v[size_t(i) * 3 + 2]); };
  auto cube = [&](const std::string& name) {
    auto g = groups.find(name);
    if (g == groups.end() || g->second.empty()) throw nn::IoError(src + ": no vertex group \"" + name + "\"");
    Vec3 m = Vec3::Zero();
    for (int i : g->second) m += P(i);
    return Vec3(m / double(g->second.size()));
  };
  // argmax of score over body vertices passing a filter
  auto best = [&](auto filter, auto score) {
    int arg = -1;
    double s = -1e300;
    for (int i = 0; i < kBodyVerts; ++i)
      if (filter(i) && score(i) > s) {
        s = score(i);
        arg = i;
      }
    if (arg < 0) throw std::runtime_error("keypoint rule matched no vertex");
    return arg;
  };
  const Vec3 le = cube("joint-l-eye"), re = cube("joint-r-eye");
  const double eye_y = 0.5 * (le.y() + re.y());
  const double eye_r = 0.12 * (le - re).norm() / 0.5;  // ~ eyeball radius, from the eye spacing
  std::vector<int> ids(kExtra);
  // nose: the most forward vertex near the midline below the eyes
  ids[0] =
      best([&](int i) { return part[size_t(i)] == 15 && std::abs(P(i).x()) < 0.01 && P(i).y() < eye_y; }, [&](int i) { return P(i).z(); });
  ids[1] = nearest_body_vertex(v, re + Vec3(0, 0, eye_r));  // right eye: the cornea
  ids[2] = nearest_body_vertex(v, le + Vec3(0, 0, eye_r));
  // ears: the most lateral head vertex at eye height
  auto ear = [&](double sign) {
    return best([&](int i) { return part[size_t(i)] == 15 && std::abs(P(i).y() - eye_y) < 0.03; }, [&](int i) { return sign * P(i).x(); });
  };
  ids[3] = ear(-1);
  ids[4] = ear(+1);
  // toes: the tip beyond the last joint cube of toe 1 (big) and toe 5 (small)
  auto tip = [&](const std::string& a, const std::string& b) {
    const Vec3 pa = cube(a), pb = cube(b);
    return nearest_body_vertex(v, pb + 0.6 * (pb - pa));
  };
  auto heel = [&](double sign) {  // among foot and ankle vertices near the ground, the most posterior
    double ground = 1e300;
    for (int i = 0; i < kBodyVerts; ++i)
      if (sign * P(i).x() > 0) ground = std::min(ground, P(i).y());
    return best(
        [&](int i) {
          const int j = part[size_t(i)];
          return sign * P(i).x() > 0 && (j == 7 || j == 8 || j == 10 || j == 11) && P(i).y() < ground + 0.03;
        },
        [&](int i) { return -P(i).z(); });
  };
  ids[5] = tip("joint-l-toe-1-2", "joint-l-toe-1-3");
  ids[6] = tip("joint-l-toe-5-3", "joint-l-toe-5-4");
  ids[7] = heel(+1);
  ids[8] = tip("joint-r-toe-1-2", "joint-r-toe-1-3");
  ids[9] = tip("joint-r-toe-5-3", "joint-r-toe-5-4");
  ids[10] = heel(-1);
  for (int f = 1; f <= 5; ++f) {
    const std::string n = std::to_string(f);
    ids[size_t(10 + f)] = tip("joint-l-finger-" + n + "-3", "joint-l-finger-" + n + "-4");
    ids[size_t(15 + f)] = tip("joint-r-finger-" + n + "-3", "joint-r-finger-" + n + "-4");
  }
  return ids;
}

// ---------------------------------------------------------------------------
// The build's steps

void tell(const Progress& progress, const std::string& what, double f) {
  if (progress) progress(what, f);
}

// The left/right map of the body vertices.
std::vector<int> read_mirror(const std::string& dir) {
  std::vector<int> mirror(size_t(kBodyVerts), -1);
  const std::string path = dir + "/mesh_metadata/hm08.mirror";
  const std::string text = nn::read_file(path);
  const char* p = text.c_str();
  char* e;
  while (*p) {
    const long a = std::strtol(p, &e, 10);
    if (e == p) break;
    const long b = std::strtol(e, &e, 10);
    p = e;
    while (*p && *p != '\n') ++p;
    if (a >= 0 && a < kBodyVerts) {
      if (b < 0 || b >= kBodyVerts) throw nn::IoError(path + ": body vertex " + std::to_string(a) + " mirrors outside the body");
      mirror[size_t(a)] = int(b);
    }
  }
  for (int i = 0; i < kBodyVerts; ++i)
    if (mirror[size_t(i)] < 0 || mirror[size_t(mirror[size_t(i)])] != i)
      throw nn::IoError(path + ": the mirror map is not an involution at vertex " + std::to_string(i));
  return mirror;
}

// What a build reads from the MakeHuman folder.
struct Sources {
  explicit Sources(const std::string& dir) : dir(dir), targets(dir) {}

  std::string dir;
  Mesh mesh;
  std::map<std::string, std::vector<int>> groups;
  Rig rig;
  std::vector<int> tri;     // the body's triangles, holes capped
  std::vector<int> mirror;  // per body vertex: its mirror image
  TargetLibrary targets;

  // A phenotype's body vertices and joints, T-posed.
  void make_sample(const Phenotype& ph, std::vector<double>& verts, std::vector<double>& J) {
    const std::vector<double> full = targets.mesh(mesh.v, ph);
    J = joint_positions(rig, full);
    verts.assign(full.begin(), full.begin() + kBodyVerts * 3);
    t_pose(verts, J, rig.weights);
  }
};

void read_sources(Sources& src) {
  const std::string& dir = src.dir;
  src.mesh = read_obj(dir + "/3dobjs/base.obj");
  src.groups = read_groups(dir + "/mesh_metadata/basemesh_vertex_groups.json");
  {
    const auto b = src.groups.find("body");
    if (b == src.groups.end() || b->second.size() != size_t(kBodyVerts) || b->second.front() != 0)
      throw nn::IoError(dir + ": the \"body\" vertex group is not vertices 0.." + std::to_string(kBodyVerts - 1));
  }
  src.rig = read_rig(dir, src.groups);
  int caps = 0;
  src.tri = body_triangles(src.mesh, &caps);
  src.mirror = read_mirror(dir);
}

// Samples: per phenotype a row [vertices; joints] of X, T-posed, and its mirror image
// below it. Returns the held-out phenotypes, drawn after the samples.
std::vector<Phenotype> sample_rows(Sources& src, const MakeHumanOptions& opt, const Progress& progress, Eigen::MatrixXd& X) {
  nn::Rng rng(opt.seed);
  std::vector<Phenotype> holdout_ph;
  for (int s = 0; s < opt.samples + opt.holdout; ++s) {
    const Phenotype ph = sample_phenotype(rng, opt.gender);
    if (s >= opt.samples) {
      holdout_ph.push_back(ph);
      continue;
    }
    std::vector<double> v, J;
    src.make_sample(ph, v, J);
    const std::vector<int>& mirror = src.mirror;
    for (int i = 0; i < kBodyVerts * 3; ++i) X(2 * s, i) = v[size_t(i)];
    for (int i = 0; i < kJoints * 3; ++i) X(2 * s, kBodyVerts * 3 + i) = kJointScale * J[size_t(i)];
    for (int i = 0; i < kBodyVerts; ++i)
      for (int c = 0; c < 3; ++c) X(2 * s + 1, i * 3 + c) = (c == 0 ? -1 : 1) * v[size_t(mirror[size_t(i)]) * 3 + size_t(c)];
    for (int j = 0; j < kJoints; ++j)
      for (int c = 0; c < 3; ++c)
        X(2 * s + 1, kBodyVerts * 3 + j * 3 + c) = kJointScale * (c == 0 ? -1 : 1) * J[size_t(kMirrorJoints[j]) * 3 + size_t(c)];
    if (s % 20 == 0) tell(progress, "building phenotype meshes", 0.05 + 0.55 * s / opt.samples);
  }
  return holdout_ph;
}

struct Pca {
  Eigen::RowVectorXd mean;
  Eigen::MatrixXd comps;  // [D, K] unit-norm principal directions
  std::vector<double> stddev;
  double total_var = 0, var10 = 0;  // all the variance, that of the first 10 components
};

// The first K principal components of the rows of X (X is centred in place).
Pca principal_components(Eigen::MatrixXd& X, int K) {
  const int N = int(X.rows()), D = int(X.cols());
  Pca pc;
  pc.mean = X.colwise().mean();
  X.rowwise() -= pc.mean;
  // Gram matrix X X^T [N, N] (X is column-major in Eigen: pass it as X^T row-major).
  Eigen::MatrixXd gram(N, N);
  nn::gemm<double>(true, false, N, N, D, 1.0, X.data(), N, X.data(), N, 0.0, gram.data(), N);
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(gram);
  pc.comps.resize(D, K);
  pc.stddev.resize(static_cast<size_t>(K));
  pc.total_var = eig.eigenvalues().sum();
  for (int k = 0; k < K; ++k) {
    const int idx = N - 1 - k;  // eigenvalues ascend
    const double lam = std::max(eig.eigenvalues()(idx), 0.0);
    pc.comps.col(k) = X.transpose() * eig.eigenvectors().col(idx) / std::sqrt(lam);
    // Sign convention: the largest entry of each component is positive (reproducible files).
    Eigen::Index at;
    pc.comps.col(k).cwiseAbs().maxCoeff(&at);
    if (pc.comps(at, k) < 0) pc.comps.col(k) *= -1;
    pc.stddev[size_t(k)] = std::sqrt(lam / (N - 1));
    if (k < 10) pc.var10 += lam;
  }
  return pc;
}

// Joint regressor: per joint, weights w over the kCand template vertices nearest to
// it that reproduce the joint exactly over the whole shape space (the mean and every
// component: 3 (1 + K) equations) and sum to one, with the smallest locality-weighted
// norm  sum_k (1 + (d_k / d_0)^2) w_k^2  (d_k: distance to the joint): the
// minimum-norm solution w = L^-1 C^T (C L^-1 C^T)^-1 e of C w = e.
std::vector<double> joint_regressor(const Pca& pc) {
  const Eigen::RowVectorXd& mean = pc.mean;
  const Eigen::MatrixXd& comps = pc.comps;
  const std::vector<double>& stddev = pc.stddev;
  const int K = int(comps.cols());
  std::vector<double> reg(size_t(kJoints) * kBodyVerts, 0.0);
  const int kCand = 3000;  // held-out error falls with the count: 2.2 mm at 300, 1.2 mm at 3000
  const int rows = 3 * (1 + K) + 1;
  for (int j = 0; j < kJoints; ++j) {
    const int jo = kBodyVerts * 3 + j * 3;
    const Vec3 Jm = Vec3(mean(jo), mean(jo + 1), mean(jo + 2)) / kJointScale;
    std::vector<std::pair<double, int>> d;
    for (int i = 0; i < kBodyVerts; ++i) d.push_back({(Vec3(mean(i * 3), mean(i * 3 + 1), mean(i * 3 + 2)) - Jm).norm(), i});
    std::partial_sort(d.begin(), d.begin() + kCand, d.end());
    const double d0 = d[size_t(kCand / 4)].first;
    Eigen::MatrixXd C(rows, kCand);
    Eigen::VectorXd e(rows);
    for (int c = 0; c < 3; ++c) {
      e(c) = mean(jo + c) / kJointScale;
      for (int k = 0; k < K; ++k) e(3 + 3 * k + c) = comps(jo + c, k) * stddev[size_t(k)] / kJointScale;
    }
    e(rows - 1) = 1;
    Eigen::VectorXd inv_l(kCand);
    for (int q = 0; q < kCand; ++q) {
      const int v = d[size_t(q)].second;
      for (int c = 0; c < 3; ++c) {
        C(c, q) = mean(v * 3 + c);
        for (int k = 0; k < K; ++k) C(3 + 3 * k + c, q) = comps(v * 3 + c, k) * stddev[size_t(k)];
      }
      C(rows - 1, q) = 1;
      const double r = d[size_t(q)].first / d0;
      inv_l(q) = 1 / (1 + r * r);
    }
    Eigen::MatrixXd S = C * inv_l.asDiagonal() * C.transpose();
    S.diagonal().array() += 1e-12 * S.diagonal().maxCoeff();
    const Eigen::VectorXd w = inv_l.asDiagonal() * C.transpose() * S.ldlt().solve(e);
    for (int q = 0; q < kCand; ++q) reg[size_t(j) * kBodyVerts + size_t(d[size_t(q)].second)] = w(q);
  }
  return reg;
}

// The model's template, faces, shape space, skinning and mirror map.
BodyModel assemble(const Sources& src, const Pca& pc) {
  const int K = int(pc.comps.cols());
  BodyModel m;
  m.source = src.dir;
  m.V = kBodyVerts;
  m.B = K;
  m.F = int(src.tri.size() / 3);
  m.faces = src.tri;
  m.v_template.assign(pc.mean.data(), pc.mean.data() + kBodyVerts * 3);
  m.shapedirs.assign(size_t(kBodyVerts) * 3 * K, 0.0);
  for (int i = 0; i < kBodyVerts * 3; ++i)
    for (int k = 0; k < K; ++k) m.shapedirs[size_t(i) * K + size_t(k)] = pc.comps(i, k) * pc.stddev[size_t(k)];
  std::copy(kParents, kParents + kJoints, m.parents);
  m.weights = src.rig.weights;
  m.mirror_vertex_ids = src.mirror;
  return m;
}

// Keypoint vertices, from the base mesh with its joint cubes (ids are topological).
std::vector<int> base_keypoint_vertices(const Sources& src) {
  std::vector<double> base_m = src.mesh.v;
  for (double& x : base_m) x *= kDecimetre;
  std::vector<int> part(static_cast<size_t>(kBodyVerts));
  for (int i = 0; i < kBodyVerts; ++i) {
    const double* w = src.rig.weights.data() + size_t(i) * kJoints;
    part[size_t(i)] = int(std::max_element(w, w + kJoints) - w);
  }
  return keypoint_vertices(base_m, src.groups, part, src.dir);
}

// Height: the top of the head and the lowest vertex under each foot.
void choose_height_vertices(BodyModel& m) {
  const double* v = m.v_template.data();
  int top = 0, ls = -1, rs = -1;
  for (int i = 0; i < kBodyVerts; ++i) {
    if (std::abs(v[3 * i]) < 0.02 && v[3 * i + 1] > v[3 * top + 1]) top = i;
    if (v[3 * i] > 0 && (ls < 0 || v[3 * i + 1] < v[3 * ls + 1])) ls = i;
    if (v[3 * i] < 0 && (rs < 0 || v[3 * i + 1] < v[3 * rs + 1])) rs = i;
  }
  m.height_vertex_ids[0] = top;
  m.height_vertex_ids[1] = ls;
  m.height_vertex_ids[2] = rs;
}

// Population means of height and weight over the training phenotypes (not mirrored:
// a mirror image has the same measurements); X: the centred samples.
void measure_population(BodyModel& m, const Eigen::MatrixXd& X, const Pca& pc, int samples) {
  double hs = 0, ws = 0;
  BodyModel probe = m;  // the same ids, one sample's mesh as its template
  probe.B = 0;
  probe.shapedirs.clear();
  for (int s = 0; s < int(X.rows()); s += 2) {
    for (int i = 0; i < kBodyVerts * 3; ++i) probe.v_template[size_t(i)] = X(s, i) + pc.mean(i);
    const double none[1] = {0};
    hs += body_height(probe, none, 0);
    ws += body_weight(probe, none, 0);
  }
  m.mean_height = hs / samples;
  m.mean_weight = ws / samples;
}

// The held-out phenotypes' errors: of the shape space (10 and all components) and of the
// joint regressor against the rig.
void holdout_errors(Sources& src, const std::vector<Phenotype>& holdout_ph, const Pca& pc, const BodyModel& m, MakeHumanReport* report) {
  const Eigen::MatrixXd& comps = pc.comps;
  const int D = int(comps.rows()), K = int(comps.cols());
  double e10 = 0, eall = 0, ej = 0, ejmax = 0;
  std::vector<double> joint_errors;
  for (const Phenotype& ph : holdout_ph) {
    std::vector<double> v, J;
    src.make_sample(ph, v, J);
    Eigen::VectorXd x(D);
    for (int i = 0; i < kBodyVerts * 3; ++i) x(i) = v[size_t(i)];
    for (int i = 0; i < kJoints * 3; ++i) x(kBodyVerts * 3 + i) = kJointScale * J[size_t(i)];
    const Eigen::VectorXd xc = x - pc.mean.transpose();
    const Eigen::VectorXd coef = comps.transpose() * xc;
    for (int which = 0; which < 2; ++which) {
      const int kk = which == 0 ? 10 : K;
      const Eigen::VectorXd rec = comps.leftCols(kk) * coef.head(kk);
      double e = 0;
      for (int i = 0; i < kBodyVerts; ++i) e += (xc.segment(i * 3, 3) - rec.segment(i * 3, 3)).norm();
      (which == 0 ? e10 : eall) += e / kBodyVerts;
    }
    for (int j = 0; j < kJoints; ++j) {
      Vec3 r = Vec3::Zero();
      for (int i = 0; i < kBodyVerts; ++i) {
        const double w = m.J_regressor[size_t(j) * kBodyVerts + size_t(i)];
        if (w != 0) r += w * Vec3(v[size_t(i) * 3], v[size_t(i) * 3 + 1], v[size_t(i) * 3 + 2]);
      }
      const double e = (r - Vec3(J[size_t(j) * 3], J[size_t(j) * 3 + 1], J[size_t(j) * 3 + 2])).norm();
      ej += e;
      ejmax = std::max(ejmax, e);
      joint_errors.push_back(e);
    }
  }
  const double nh = std::max<size_t>(holdout_ph.size(), 1);
  report->pca_error_mm_10 = 1e3 * e10 / nh;
  report->pca_error_mm_all = 1e3 * eall / nh;
  report->regressor_error_mm = 1e3 * ej / (nh * kJoints);
  report->regressor_error_max_mm = 1e3 * ejmax;
  std::sort(joint_errors.begin(), joint_errors.end());
  if (!joint_errors.empty()) report->regressor_error_p95_mm = 1e3 * joint_errors[joint_errors.size() * 95 / 100];
}

}  // namespace

// ---------------------------------------------------------------------------

BodyModel build_from_makehuman(const MakeHumanOptions& opt, MakeHumanReport* report, const Progress& progress) {
  const auto t0 = std::chrono::steady_clock::now();
  if (opt.gender != "neutral" && opt.gender != "female" && opt.gender != "male")
    throw std::invalid_argument("gender must be neutral, female or male, not \"" + opt.gender + "\"");
  if (opt.samples < opt.components || opt.components < 10)
    throw std::invalid_argument("need at least 10 components and more samples than components");

  tell(progress, "reading the base mesh and rig", 0);
  Sources src(opt.data_dir);
  read_sources(src);

  Eigen::MatrixXd X(2 * opt.samples, kBodyVerts * 3 + kJoints * 3);  // row-major use: X.row(i)
  const std::vector<Phenotype> holdout_ph = sample_rows(src, opt, progress, X);

  tell(progress, "principal components", 0.6);
  const Pca pc = principal_components(X, opt.components);
  BodyModel m = assemble(src, pc);

  tell(progress, "joint regressor", 0.75);
  m.J_regressor = joint_regressor(pc);

  tell(progress, "keypoint, surface and height vertices", 0.85);
  m.extra_vertex_ids = base_keypoint_vertices(src);
  choose_height_vertices(m);
  m.finalize();
  // Outward faces: a positive volume.
  {
    const double zero[1] = {0};
    if (body_volume(m, zero, 0) < 0)
      for (size_t f = 0; f < m.faces.size(); f += 3) std::swap(m.faces[f + 1], m.faces[f + 2]);
  }
  m.surface_vertex_ids = choose_surface_vertices(m);

  tell(progress, "measurements and held-out errors", 0.9);
  measure_population(m, X, pc, opt.samples);
  if (report) {
    holdout_errors(src, holdout_ph, pc, m, report);
    report->explained_variance_10 = pc.var10 / pc.total_var;
    report->seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  }
  tell(progress, "done", 1);
  return m;
}

}  // namespace smpl
