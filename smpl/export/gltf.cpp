// smpl/export/gltf.cpp — the binary glTF 2.0 writer (contents in gltf.h).
#include "smpl/export/gltf.h"

#include <algorithm>
#include <cfloat>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <numeric>

#include "nn/io/io.h"
#include "nn/io/json.h"

namespace anim {

using smpl::kJoints;
using smpl::Mat3;
using smpl::Vec3;

namespace {

// glTF's enums.
constexpr int kUnsignedByte = 5121, kUnsignedShort = 5123, kUnsignedInt = 5125, kFloat = 5126;
constexpr int kArrayBuffer = 34962, kElementArrayBuffer = 34963;
constexpr int kJointNode0 = 1;  // node of SMPL joint 0

// Every float the file stores, and every number of its JSON, must be a finite float: a
// viewer reads them as floats (check_motion has seen the inputs finite, but a pelvis of 1e308
// m is inf as a float). Throws std::invalid_argument naming the output and the part.
void check_floats(const float* v, size_t n, const std::string& what, const char* part) {
  for (size_t i = 0; i < n; ++i)
    if (!std::isfinite(v[i]))
      throw std::invalid_argument(what + ": cannot export the motion: the " + part + " are not finite as floats (value " +
                                  std::to_string(i) + ")");
}
bool json_floats_finite(const json::Value& v) {
  if (v.is_number()) return std::fabs(v.as_number()) <= FLT_MAX;  // false for NaN too
  if (v.is_array())
    for (const json::Value& e : v.elements())
      if (!json_floats_finite(e)) return false;
  if (v.is_object())
    for (const json::Value::Member& m : v.members())
      if (!json_floats_finite(m.second)) return false;
  return true;
}

// The binary chunk with its bufferViews and accessors.
struct Bin {
  std::string what;  // the output, in messages
  std::string bytes;
  json::Value views = json::Value::array(), accessors = json::Value::array();

  // A bufferView over n bytes at the next 4-byte boundary; target 0: none (animation,
  // inverse bind matrices).
  int view(const void* data, size_t n, int target) {
    bytes.resize((bytes.size() + 3) / 4 * 4, '\0');
    json::Value v = json::Value::object();
    v.set("buffer", 0);
    v.set("byteOffset", bytes.size());
    v.set("byteLength", n);
    if (target) v.set("target", target);
    bytes.append(static_cast<const char*>(data), n);
    views.push_back(std::move(v));
    return int(views.size()) - 1;
  }
  int accessor(int view, size_t offset, int component, size_t count, const char* type, json::Value min = {}, json::Value max = {}) {
    json::Value a = json::Value::object();
    a.set("bufferView", view);
    if (offset) a.set("byteOffset", offset);
    a.set("componentType", component);
    a.set("count", count);
    a.set("type", type);
    if (!min.is_null()) a.set("min", std::move(min));
    if (!max.is_null()) a.set("max", std::move(max));
    accessors.push_back(std::move(a));
    return int(accessors.size()) - 1;
  }
  // Floats of `width` components each, with their per-component min and max (exactly
  // the stored floats, as the validator checks).
  int floats(const std::vector<float>& v, int width, const char* type, int target, bool bounds, const char* part) {
    check_floats(v.data(), v.size(), what, part);
    const int vw = view(v.data(), v.size() * sizeof(float), target);
    if (!bounds) return accessor(vw, 0, kFloat, v.size() / size_t(width), type);
    json::Value lo = json::Value::array(), hi = json::Value::array();
    for (int k = 0; k < width; ++k) {
      float a = INFINITY, b = -INFINITY;
      for (size_t i = size_t(k); i < v.size(); i += size_t(width)) {
        a = std::min(a, v[i]);
        b = std::max(b, v[i]);
      }
      lo.push_back(double(a));
      hi.push_back(double(b));
    }
    return accessor(vw, 0, kFloat, v.size() / size_t(width), type, std::move(lo), std::move(hi));
  }
};

json::Value vec(std::initializer_list<double> v) { return json::Value::array(v.begin(), v.end()); }

// Unit vertex normals: the sum of the adjacent faces' cross products (area-weighted);
// +Y for a vertex no face uses.
std::vector<float> vertex_normals(const std::vector<double>& X, const std::vector<int>& faces, int V) {
  std::vector<Vec3> n(size_t(V), Vec3::Zero());
  auto at = [&](int v) { return Vec3(X[3 * size_t(v)], X[3 * size_t(v) + 1], X[3 * size_t(v) + 2]); };
  for (size_t f = 0; f + 2 < faces.size(); f += 3) {
    const Vec3 c = (at(faces[f + 1]) - at(faces[f])).cross(at(faces[f + 2]) - at(faces[f]));
    for (int k = 0; k < 3; ++k) n[size_t(faces[f + size_t(k)])] += c;
  }
  std::vector<float> out(size_t(V) * 3);
  for (int v = 0; v < V; ++v) {
    const double len = n[size_t(v)].norm();
    const Vec3 u = len > 1e-30 ? Vec3(n[size_t(v)] / len) : Vec3(0, 1, 0);
    for (int k = 0; k < 3; ++k) out[3 * size_t(v) + size_t(k)] = float(u(k));
  }
  return out;
}

// Each vertex's 4 largest weights, renormalised (gltf.h); the float weights sum to 1 as
// closely as floats can (the largest one takes up the rounding).
void top4_weights(const smpl::BodyModel& m, std::vector<uint8_t>* joints, std::vector<float>* weights) {
  joints->assign(size_t(m.V) * 4, 0);
  weights->assign(size_t(m.V) * 4, 0.f);
  for (int v = 0; v < m.V; ++v) {
    const double* w = m.weights.data() + size_t(v) * kJoints;
    int idx[kJoints];
    std::iota(idx, idx + kJoints, 0);
    std::stable_sort(idx, idx + kJoints, [&](int a, int b) { return w[a] > w[b]; });
    double sum = 0;
    for (int k = 0; k < 4; ++k) sum += std::max(0.0, w[idx[k]]);
    if (!(sum > 0)) {  // a vertex without weights follows the pelvis
      (*weights)[4 * size_t(v)] = 1;
      continue;
    }
    float rest = 0;
    for (int k = 0; k < 4; ++k) {
      const float x = float(std::max(0.0, w[idx[k]]) / sum);
      (*joints)[4 * size_t(v) + size_t(k)] = x > 0 ? uint8_t(idx[k]) : 0;
      (*weights)[4 * size_t(v) + size_t(k)] = x;
      if (k) rest += x;
    }
    (*weights)[4 * size_t(v)] = 1.f - rest;
  }
}

// The mesh (accessors into bin) and its primitive.
json::Value mesh_json(const smpl::BodyModel& model, const std::vector<double>& X, Bin& bin) {
  const std::vector<float> pos(X.begin(), X.end());
  json::Value attr = json::Value::object();
  attr.set("POSITION", bin.floats(pos, 3, "VEC3", kArrayBuffer, true, "mesh positions"));
  attr.set("NORMAL", bin.floats(vertex_normals(X, model.faces, model.V), 3, "VEC3", kArrayBuffer, false, "mesh normals"));
  std::vector<uint8_t> joints;
  std::vector<float> weights;
  top4_weights(model, &joints, &weights);
  attr.set("JOINTS_0", bin.accessor(bin.view(joints.data(), joints.size(), kArrayBuffer), 0, kUnsignedByte, size_t(model.V), "VEC4"));
  attr.set("WEIGHTS_0", bin.floats(weights, 4, "VEC4", kArrayBuffer, false, "skin weights"));
  int indices;
  if (model.V <= 65535) {  // 65535 is the primitive restart value of unsigned short
    const std::vector<uint16_t> f(model.faces.begin(), model.faces.end());
    indices = bin.accessor(bin.view(f.data(), f.size() * 2, kElementArrayBuffer), 0, kUnsignedShort, f.size(), "SCALAR");
  } else {
    const std::vector<uint32_t> f(model.faces.begin(), model.faces.end());
    indices = bin.accessor(bin.view(f.data(), f.size() * 4, kElementArrayBuffer), 0, kUnsignedInt, f.size(), "SCALAR");
  }
  json::Value prim = json::Value::object();
  prim.set("attributes", std::move(attr));
  prim.set("indices", indices);
  prim.set("material", 0);
  prim.set("mode", 4);  // triangles
  json::Value mesh = json::Value::object();
  mesh.set("name", "subject");
  mesh.set("primitives", json::Value::array()).push_back(std::move(prim));
  return mesh;
}

// The joint nodes (rest translations only) and the skin with its inverse bind matrices.
void skeleton_json(const std::vector<double>& J, Bin& bin, json::Value& nodes, json::Value& skin) {
  std::vector<float> ibm(size_t(kJoints) * 16, 0.f);
  json::Value joints = json::Value::array();
  for (int j = 0; j < kJoints; ++j) {
    const int p = smpl::kParents[j];
    json::Value n = json::Value::object();
    n.set("name", kSmplJointNames[j]);
    json::Value children = json::Value::array();
    for (int c = j + 1; c < kJoints; ++c)
      if (smpl::kParents[c] == j) children.push_back(kJointNode0 + c);
    if (children.size()) n.set("children", std::move(children));
    const Vec3 at(J[3 * j], J[3 * j + 1], J[3 * j + 2]);
    const Vec3 t = p < 0 ? at : Vec3(at - Vec3(J[3 * p], J[3 * p + 1], J[3 * p + 2]));
    n.set("translation", vec({t.x(), t.y(), t.z()}));
    nodes.push_back(std::move(n));
    joints.push_back(kJointNode0 + j);
    float* m = ibm.data() + 16 * j;  // column-major: translation in elements 12..14
    m[0] = m[5] = m[10] = m[15] = 1.f;
    for (int k = 0; k < 3; ++k) m[12 + k] = float(-at(k));
  }
  skin = json::Value::object();
  skin.set("name", "skeleton");
  skin.set("inverseBindMatrices", bin.floats(ibm, 16, "MAT4", 0, false, "inverse bind matrices"));
  skin.set("joints", std::move(joints));
  skin.set("skeleton", kJointNode0);
}

// The animation: time, one rotation track per joint, the pelvis translation.
json::Value animation_json(const std::vector<FramePose>& poses, double fps, Bin& bin) {
  const size_t N = poses.size();
  std::vector<float> time(N), rot(size_t(kJoints) * N * 4), transl(N * 3);
  for (size_t i = 0; i < N; ++i) {
    time[i] = float(double(i) / fps);
    for (int k = 0; k < 3; ++k) transl[3 * i + size_t(k)] = float(poses[i].pelvis(k));
    for (int j = 0; j < kJoints; ++j) {
      Eigen::Quaterniond q(poses[i].R[j]);
      q.normalize();
      float* o = rot.data() + (size_t(j) * N + i) * 4;
      const double c[4] = {q.x(), q.y(), q.z(), q.w()};
      // Keep the sign continuous so LINEAR (slerp) takes the short way between keys.
      const float* prev = i ? o - 4 : nullptr;
      const double dot = prev ? prev[0] * c[0] + prev[1] * c[1] + prev[2] * c[2] + prev[3] * c[3] : 1.0;
      for (int k = 0; k < 4; ++k) o[k] = float(dot < 0 ? -c[k] : c[k]);
    }
  }
  const int input = bin.floats(time, 1, "SCALAR", 0, true, "key times");  // samplers' inputs need min/max
  check_floats(rot.data(), rot.size(), bin.what, "joint rotations");
  const int rview = bin.view(rot.data(), rot.size() * sizeof(float), 0);
  json::Value samplers = json::Value::array(), channels = json::Value::array();
  auto track = [&](int output, int node, const char* path) {
    json::Value s = json::Value::object();
    s.set("input", input);
    s.set("interpolation", "LINEAR");
    s.set("output", output);
    json::Value target = json::Value::object();
    target.set("node", node);
    target.set("path", path);
    json::Value c = json::Value::object();
    c.set("sampler", int(samplers.size()));
    c.set("target", std::move(target));
    samplers.push_back(std::move(s));
    channels.push_back(std::move(c));
  };
  for (int j = 0; j < kJoints; ++j) track(bin.accessor(rview, size_t(j) * N * 16, kFloat, N, "VEC4"), kJointNode0 + j, "rotation");
  track(bin.floats(transl, 3, "VEC3", 0, false, "pelvis positions"), kJointNode0, "translation");
  json::Value a = json::Value::object();
  a.set("name", "motion");
  a.set("channels", std::move(channels));
  a.set("samplers", std::move(samplers));
  return a;
}

json::Value camera_json(const smpl::Camera& K) {
  json::Value p = json::Value::object();
  p.set("aspectRatio", double(K.width) / K.height);
  p.set("yfov", 2 * std::atan(K.height / (2 * K.fy)));
  p.set("znear", 0.01);
  json::Value c = json::Value::object();
  c.set("name", "video camera");
  c.set("type", "perspective");
  c.set("perspective", std::move(p));
  return c;
}

// std::to_chars writes a round number as 1e+06, which JSON allows but glTF's integer
// properties (byteLength, count, ...) reject as a non-integer: spell every integral
// number outside strings in plain digits.
std::string plain_integers(const std::string& text) {
  std::string out;
  out.reserve(text.size());
  for (size_t i = 0; i < text.size();) {
    const char ch = text[i];
    if (ch == '"') {  // copy the string, escapes included
      size_t e = i + 1;
      while (e < text.size() && text[e] != '"') e += text[e] == '\\' ? 2 : 1;
      out.append(text, i, e + 1 - i);
      i = e + 1;
    } else if (ch == '-' || (ch >= '0' && ch <= '9')) {
      size_t e = i;
      while (e < text.size() && std::strchr("+-.0123456789eE", text[e])) ++e;
      const std::string tok = text.substr(i, e - i);
      const double v = std::strtod(tok.c_str(), nullptr);
      if (tok.find_first_of("eE") != std::string::npos && v == std::floor(v) && std::fabs(v) < 9007199254740992.0) {
        char buf[32];
        std::snprintf(buf, sizeof buf, "%.0f", v);
        out += buf;
      } else {
        out += tok;
      }
      i = e;
    } else {
      out += ch;
      ++i;
    }
  }
  return out;
}

void put_u32(std::string& s, uint32_t v) {
  for (int k = 0; k < 4; ++k) s += char((v >> (8 * k)) & 0xff);
}

// The GLB container: header, JSON chunk (space padded), BIN chunk (zero padded).
std::string glb(std::string json_text, std::string bin) {
  json_text.resize((json_text.size() + 3) / 4 * 4, ' ');
  bin.resize((bin.size() + 3) / 4 * 4, '\0');
  std::string out;
  out.reserve(28 + json_text.size() + bin.size());
  put_u32(out, 0x46546C67);  // "glTF"
  put_u32(out, 2);
  put_u32(out, uint32_t(12 + 8 + json_text.size() + 8 + bin.size()));
  put_u32(out, uint32_t(json_text.size()));
  put_u32(out, 0x4E4F534A);  // "JSON"
  out += json_text;
  put_u32(out, uint32_t(bin.size()));
  put_u32(out, 0x004E4942);  // "BIN\0"
  out += bin;
  return out;
}

}  // namespace

std::string glb_bytes(const smpl::BodyModel& model, const Motion& motion, const ExportOptions& options, const smpl::Camera* camera,
                      const std::string& what) {
  check_motion(model, motion, what);
  if (camera && !(camera->fy > 0 && camera->width > 0 && camera->height > 0))
    throw std::invalid_argument(what + ": the camera needs fy > 0 and a positive image size");
  const int nb = int(motion.beta.size());
  Bin bin;
  bin.what = what;
  json::Value nodes = json::Value::array(), skin;
  json::Value body = json::Value::object();
  body.set("name", "subject");
  body.set("mesh", 0);
  body.set("skin", 0);
  nodes.push_back(std::move(body));
  json::Value mesh = mesh_json(model, model.shaped_vertices(motion.beta.data(), nb), bin);
  skeleton_json(model.shaped_joints(motion.beta.data(), nb), bin, nodes, skin);
  json::Value anim = animation_json(export_poses(motion, options), motion.fps, bin);

  json::Value doc = json::Value::object();
  json::Value asset = json::Value::object();
  asset.set("version", "2.0");
  asset.set("generator", "PHD in plain C++ (smpl/export)");
  doc.set("asset", std::move(asset));
  json::Value scene_nodes = vec({0, double(kJointNode0)});
  if (camera) {
    json::Value cam = json::Value::object();
    cam.set("name", "video camera");
    cam.set("camera", 0);
    if (options.frame == RootFrame::Camera) cam.set("rotation", vec({1, 0, 0, 0}));  // half a turn about x: looks down +z, y down
    scene_nodes.push_back(int(nodes.size()));
    nodes.push_back(std::move(cam));
    doc.set("cameras", json::Value::array()).push_back(camera_json(*camera));
  }
  json::Value scene = json::Value::object();
  scene.set("nodes", std::move(scene_nodes));
  doc.set("scene", 0);
  doc.set("scenes", json::Value::array()).push_back(std::move(scene));
  doc.set("nodes", std::move(nodes));
  doc.set("meshes", json::Value::array()).push_back(std::move(mesh));
  json::Value pbr = json::Value::object();
  pbr.set("baseColorFactor", vec({0.8, 0.8, 0.8, 1}));
  pbr.set("metallicFactor", 0);
  pbr.set("roughnessFactor", 0.8);
  json::Value material = json::Value::object();
  material.set("name", "body");
  material.set("pbrMetallicRoughness", std::move(pbr));
  doc.set("materials", json::Value::array()).push_back(std::move(material));
  doc.set("skins", json::Value::array()).push_back(std::move(skin));
  doc.set("animations", json::Value::array()).push_back(std::move(anim));
  json::Value buffer = json::Value::object();
  buffer.set("byteLength", (bin.bytes.size() + 3) / 4 * 4);
  doc.set("buffers", json::Value::array()).push_back(std::move(buffer));
  doc.set("bufferViews", std::move(bin.views));
  doc.set("accessors", std::move(bin.accessors));
  if (!json_floats_finite(doc))
    throw std::invalid_argument(what + ": cannot export the motion: a number of its JSON is not finite as a float");
  return glb(plain_integers(doc.dump()), std::move(bin.bytes));
}

void write_glb(const std::string& path, const smpl::BodyModel& model, const Motion& motion, const ExportOptions& options,
               const smpl::Camera* camera) {
  nn::write_file_atomic(path, glb_bytes(model, motion, options, camera, path));
}

}  // namespace anim
