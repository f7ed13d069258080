#include "smpl/body_model.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>

#include "nn/io/io.h"
#include "nn/io/npz.h"
#include "nn/parallel.h"

namespace smpl {

const int kParents[kJoints] = {-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21};

const int kMirrorJoints[kJoints] = {0, 2, 1, 3, 5, 4, 6, 8, 7, 9, 11, 10, 12, 14, 13, 15, 17, 16, 19, 18, 21, 20, 23, 22};

const char* const kJointNames[kJoints] = {"pelvis",     "left_hip",    "right_hip",    "spine1",      "left_knee",     "right_knee",
                                          "spine2",     "left_ankle",  "right_ankle",  "spine3",      "left_foot",     "right_foot",
                                          "neck",       "left_collar", "right_collar", "head",        "left_shoulder", "right_shoulder",
                                          "left_elbow", "right_elbow", "left_wrist",   "right_wrist", "left_hand",     "right_hand"};

const char* const kExtraNames[kExtra] = {"nose",           "right_eye",   "left_eye",      "right_ear",       "left_ear",    "left_big_toe",
                                         "left_small_toe", "left_heel",   "right_big_toe", "right_small_toe", "right_heel",  "left_thumb",
                                         "left_index",     "left_middle", "left_ring",     "left_pinky",      "right_thumb", "right_index",
                                         "right_middle",   "right_ring",  "right_pinky"};

const int kSmplExtraVertexIds[kExtra] = {332,  6260, 2800, 4071, 583,  3216, 3226, 3387, 6617, 6624, 6787,
                                         2746, 2319, 2445, 2556, 2673, 6191, 5782, 5905, 6016, 6133};
const int kSmplHeightVertexIds[3] = {411, 3439, 6839};

const int kCocoFrom45[kCocoKeypoints] = {24, 26, 25, 28, 27, 16, 17, 18, 19, 20, 21, 1, 2, 4, 5, 7, 8};
const int kBody25From45[kBody25Keypoints] = {24, 12, 17, 19, 21, 16, 18, 20, 0, 2, 5, 8, 1, 4, 7, 25, 26, 27, 28, 29, 30, 31, 32, 33, 34};
const char* const kCocoNames[kCocoKeypoints] = {"nose",           "left_eye",   "right_eye",   "left_ear",   "right_ear",   "left_shoulder",
                                                "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_hip",
                                                "right_hip",      "left_knee",  "right_knee",  "left_ankle", "right_ankle"};

namespace {

[[noreturn]] void bad(const std::string& source, const std::string& what) { throw nn::IoError(source + ": " + what); }

std::string shape_str(const std::vector<int64_t>& s) {
  std::string r = "(";
  for (size_t i = 0; i < s.size(); ++i) r += (i ? ", " : "") + std::to_string(s[i]);
  return r + (s.size() == 1 ? ",)" : ")");
}

// The array, nullptr if absent; an entry that is present but unreadable (a pickled scipy
// sparse matrix or chumpy array, strings, Fortran order) is an error saying how to fix it.
const npz::Array* optional(const npz::NpzFile& f, const std::string& key) {
  if (const std::string* why = f.unreadable(key)) {
    const bool pickled = why->find("pickled") != std::string::npos;
    throw nn::IoError(
        *why + (pickled
                    ? "; store \"" + key + "\" as a plain numeric array (a scipy sparse matrix: m.toarray(); a chumpy array: np.asarray(x))"
                    : std::string()));
  }
  return f.find(key);
}

const npz::Array& need(const npz::NpzFile& f, const std::string& key, const std::vector<int64_t>& shape) {
  const npz::Array* a = optional(f, key);
  if (!a) bad(f.source(), "missing key \"" + key + "\" (not an SMPL-layout body model?)");
  bool ok = a->shape.size() == shape.size();
  for (size_t i = 0; ok && i < shape.size(); ++i) ok = shape[i] < 0 || a->shape[i] == shape[i];
  if (!ok) bad(f.source(), "\"" + key + "\" has shape " + shape_str(a->shape) + ", expected " + shape_str(shape) + " (-1: any)");
  return *a;
}

std::vector<int> to_ids(const npz::Array& a, int limit, const std::string& source, const std::string& key) {
  std::vector<int> out;
  for (int64_t v : a.to_i64()) {
    if (v < 0 || v >= limit)
      bad(source, "\"" + key + "\" holds index " + std::to_string(v) + ", outside [0, " + std::to_string(limit) + ")");
    out.push_back(int(v));
  }
  return out;
}

}  // namespace

BodyModel BodyModel::load(const std::string& path) {
  const npz::NpzFile f = npz::NpzFile::load(path);
  BodyModel m;
  m.source = path;
  const npz::Array& vt = need(f, "v_template", {-1, 3});
  m.V = int(vt.shape[0]);
  m.v_template = vt.to_f64();
  const npz::Array& sd = need(f, "shapedirs", {m.V, 3, -1});
  m.B = int(sd.shape[2]);
  m.shapedirs = sd.to_f64();
  if (const npz::Array* pd = optional(f, "posedirs")) {
    if (pd->shape != std::vector<int64_t>{m.V, 3, kPoseBlend})
      bad(path, "\"posedirs\" has shape " + shape_str(pd->shape) + ", expected (" + std::to_string(m.V) + ", 3, 207)");
    m.posedirs = pd->to_f64();
    if (std::all_of(m.posedirs.begin(), m.posedirs.end(), [](double x) { return x == 0; })) m.posedirs.clear();
  }
  m.J_regressor = need(f, "J_regressor", {kJoints, m.V}).to_f64();
  m.weights = need(f, "weights", {m.V, kJoints}).to_f64();
  // Rows sum to one in double precision (float32 files are off by ~1e-7).
  for (int v = 0; v < m.V; ++v) {
    double* w = m.weights.data() + size_t(v) * kJoints;
    double sum = 0;
    for (int j = 0; j < kJoints; ++j) sum += w[j];
    if (!(sum > 0.5 && sum < 1.5))
      bad(path, "\"weights\": the blend weights of vertex " + std::to_string(v) + " sum to " + std::to_string(sum) + ", not 1");
    for (int j = 0; j < kJoints; ++j) w[j] /= sum;
  }
  const npz::Array& fa = need(f, "f", {-1, 3});
  m.F = int(fa.shape[0]);
  m.faces = to_ids(fa, m.V, path, "f");
  const std::vector<int64_t> kt = need(f, "kintree_table", {2, kJoints}).to_i64();
  for (int j = 0; j < kJoints; ++j) {
    const int64_t p = kt[size_t(j)];
    m.parents[j] = (j == 0 && (p < 0 || p >= (int64_t(1) << 31))) ? -1 : int(p);
    if (m.parents[j] != kParents[j])
      bad(path, "kintree_table: parent of joint " + std::to_string(j) + " is " + std::to_string(p) + ", SMPL's is " +
                    std::to_string(kParents[j]));
  }
  const bool ours = f.unreadable("extra_joint_vertex_ids") || f.find("extra_joint_vertex_ids") != nullptr;
  if (ours) {
    m.extra_vertex_ids = to_ids(need(f, "extra_joint_vertex_ids", {kExtra}), m.V, path, "extra_joint_vertex_ids");
    m.surface_vertex_ids = to_ids(need(f, "surface_vertex_ids", {kSurface}), m.V, path, "surface_vertex_ids");
    m.mirror_vertex_ids = to_ids(need(f, "mirror_vertex_ids", {m.V}), m.V, path, "mirror_vertex_ids");
    const std::vector<int> h = to_ids(need(f, "height_vertex_ids", {3}), m.V, path, "height_vertex_ids");
    std::copy(h.begin(), h.end(), m.height_vertex_ids);
    m.mean_height = need(f, "mean_height", {}).to_f64()[0];
    m.mean_weight = need(f, "mean_weight", {}).to_f64()[0];
  } else if (m.V == 6890) {  // the real SMPL mesh: its known ids
    m.extra_vertex_ids.assign(kSmplExtraVertexIds, kSmplExtraVertexIds + kExtra);
    std::copy(kSmplHeightVertexIds, kSmplHeightVertexIds + 3, m.height_vertex_ids);
  } else {
    bad(path, "missing key \"extra_joint_vertex_ids\": only SMPL's 6890-vertex mesh has known keypoint vertices");
  }
  m.finalize();
  if (!ours) {
    m.surface_vertex_ids = choose_surface_vertices(m);
    m.mirror_vertex_ids = compute_mirror_vertices(m);
    const double zero[1] = {0};
    m.mean_height = body_height(m, zero, 0);
    m.mean_weight = body_weight(m, zero, 0);
  }
  return m;
}

void BodyModel::save(const std::string& path) const { nn::write_file_atomic(path, to_bytes()); }

std::string BodyModel::to_bytes() const {
  npz::NpzFile f;
  auto f64 = [](std::vector<int64_t> shape, const std::vector<double>& v) { return npz::Array::from_f64(shape, v); };
  // The large arrays in float32, as SMPL ships them.
  auto f32 = [](std::vector<int64_t> shape, const std::vector<double>& v) {
    return npz::Array::from_f32(shape, std::vector<float>(v.begin(), v.end()));
  };
  auto i64 = [](std::vector<int64_t> shape, const std::vector<int>& v) {
    return npz::Array::from_i64(shape, std::vector<int64_t>(v.begin(), v.end()));
  };
  f.set("v_template", f32({V, 3}, v_template));
  f.set("shapedirs", f32({V, 3, B}, shapedirs));
  if (!posedirs.empty()) f.set("posedirs", f32({V, 3, kPoseBlend}, posedirs));
  f.set("J_regressor", f32({kJoints, V}, J_regressor));
  f.set("weights", f32({V, kJoints}, weights));
  f.set("f", i64({F, 3}, faces));
  std::vector<int> kt(2 * kJoints);
  for (int j = 0; j < kJoints; ++j) {
    kt[size_t(j)] = parents[j];
    kt[size_t(kJoints + j)] = j;
  }
  f.set("kintree_table", i64({2, kJoints}, kt));
  f.set("extra_joint_vertex_ids", i64({kExtra}, extra_vertex_ids));
  f.set("surface_vertex_ids", i64({kSurface}, surface_vertex_ids));
  f.set("mirror_vertex_ids", i64({V}, mirror_vertex_ids));
  f.set("height_vertex_ids", i64({3}, std::vector<int>(height_vertex_ids, height_vertex_ids + 3)));
  f.set("mean_height", f64({}, {mean_height}));
  f.set("mean_weight", f64({}, {mean_weight}));
  return f.to_bytes(/*compress=*/true);
}

void BodyModel::finalize() {
  auto check = [&](bool ok, const std::string& what) {
    if (!ok) bad(source.empty() ? "<body model>" : source, what);
  };
  check(V > 0 && F > 0, "empty mesh");
  check(B >= 1, "no shape components (shapedirs has 0 columns): fitting needs at least one");
  check(v_template.size() == size_t(V) * 3 && shapedirs.size() == size_t(V) * 3 * B, "v_template / shapedirs sizes");
  check(posedirs.empty() || posedirs.size() == size_t(V) * 3 * kPoseBlend, "posedirs size");
  check(J_regressor.size() == size_t(kJoints) * V && weights.size() == size_t(V) * kJoints, "J_regressor / weights sizes");
  check(faces.size() == size_t(F) * 3, "faces size");
  check(extra_vertex_ids.size() == size_t(kExtra), "extra_joint_vertex_ids needs 21 ids");
  for (int v : faces) check(v >= 0 && v < V, "face index out of range");
  for (int v : extra_vertex_ids) check(v >= 0 && v < V, "keypoint vertex id out of range");
  for (int v : height_vertex_ids) check(v >= 0 && v < V, "height vertex id out of range");
  // Every array finite: a NaN or infinity here would make every fit non-finite.
  const std::pair<const char*, const std::vector<double>*> arrays[] = {{"v_template", &v_template},
                                                                       {"shapedirs", &shapedirs},
                                                                       {"posedirs", &posedirs},
                                                                       {"J_regressor", &J_regressor},
                                                                       {"weights", &weights}};
  for (const auto& a : arrays)
    for (size_t i = 0; i < a.second->size(); ++i)
      check(std::isfinite((*a.second)[i]), std::string("\"") + a.first + "\" value " + std::to_string(i) + " is not finite");
  for (int j = 0; j < kJoints; ++j) {
    double s = 0;
    for (int v = 0; v < V; ++v) s += J_regressor[size_t(j) * V + v];
    check(std::fabs(s - 1) < 0.1, "\"J_regressor\" row " + std::to_string(j) + " sums to " + std::to_string(s) +
                                      ", not 1 (a joint must be a weighted mean of vertices)");
  }
  J_template.assign(size_t(kJoints) * 3, 0.0);
  J_shapedirs.assign(size_t(kJoints) * 3 * B, 0.0);
  for (int j = 0; j < kJoints; ++j)
    for (int v = 0; v < V; ++v) {
      const double r = J_regressor[size_t(j) * V + v];
      if (r == 0) continue;
      for (int c = 0; c < 3; ++c) {
        J_template[size_t(j) * 3 + c] += r * v_template[size_t(v) * 3 + c];
        for (int b = 0; b < B; ++b) J_shapedirs[(size_t(j) * 3 + c) * B + b] += r * shapedirs[(size_t(v) * 3 + c) * B + b];
      }
    }
}

std::vector<double> BodyModel::shaped_vertices(const double* beta, int nbeta) const {
  nbeta = std::min(nbeta, B);
  std::vector<double> out(v_template);
  for (size_t i = 0; i < out.size(); ++i)
    for (int b = 0; b < nbeta; ++b) out[i] += shapedirs[i * size_t(B) + b] * beta[b];
  return out;
}

std::vector<double> BodyModel::shaped_joints(const double* beta, int nbeta) const {
  nbeta = std::min(nbeta, B);
  std::vector<double> out(J_template);
  for (size_t i = 0; i < out.size(); ++i)
    for (int b = 0; b < nbeta; ++b) out[i] += J_shapedirs[i * size_t(B) + b] * beta[b];
  return out;
}

std::vector<int> BodyModel::vertex_part() const {
  std::vector<int> part(size_t(V), 0);
  for (int v = 0; v < V; ++v) {
    const double* w = weights.data() + size_t(v) * kJoints;
    part[size_t(v)] = int(std::max_element(w, w + kJoints) - w);
  }
  return part;
}

// ---------------------------------------------------------------------------
// Measurements

namespace {
// Position of vertex v of the shaped mesh, and its shape directions.
void shaped_vertex(const BodyModel& m, int v, const double* beta, int nbeta, double out[3]) {
  for (int c = 0; c < 3; ++c) {
    out[c] = m.v_template[size_t(v) * 3 + c];
    for (int b = 0; b < nbeta; ++b) out[c] += m.shapedirs[(size_t(v) * 3 + c) * m.B + b] * beta[b];
  }
}
}  // namespace

double body_height(const BodyModel& m, const double* beta, int nbeta, double* grad) {
  nbeta = std::min(nbeta, m.B);
  double h[3], l[3], r[3], d[3];
  shaped_vertex(m, m.height_vertex_ids[0], beta, nbeta, h);
  shaped_vertex(m, m.height_vertex_ids[1], beta, nbeta, l);
  shaped_vertex(m, m.height_vertex_ids[2], beta, nbeta, r);
  for (int c = 0; c < 3; ++c) d[c] = h[c] - 0.5 * (l[c] + r[c]);
  const double H = std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
  if (grad && H > 0)
    for (int b = 0; b < nbeta; ++b) {
      double g = 0;
      for (int c = 0; c < 3; ++c) {
        const auto S = [&](int v) { return m.shapedirs[(size_t(v) * 3 + c) * m.B + b]; };
        g += d[c] / H * (S(m.height_vertex_ids[0]) - 0.5 * (S(m.height_vertex_ids[1]) + S(m.height_vertex_ids[2])));
      }
      grad[b] += g;
    }
  return H;
}

double body_volume(const BodyModel& m, const double* beta, int nbeta, double* grad) {
  nbeta = std::min(nbeta, m.B);
  const std::vector<double> v = m.shaped_vertices(beta, nbeta);
  double vol = 0;
  std::vector<double> dv(grad ? v.size() : 0, 0.0);  // d volume / d vertex
  for (int f = 0; f < m.F; ++f) {
    const double* a = &v[size_t(m.faces[size_t(f) * 3]) * 3];
    const double* b = &v[size_t(m.faces[size_t(f) * 3 + 1]) * 3];
    const double* c = &v[size_t(m.faces[size_t(f) * 3 + 2]) * 3];
    const double bc[3] = {b[1] * c[2] - b[2] * c[1], b[2] * c[0] - b[0] * c[2], b[0] * c[1] - b[1] * c[0]};
    vol += (a[0] * bc[0] + a[1] * bc[1] + a[2] * bc[2]) / 6;
    if (grad) {
      const double ca[3] = {c[1] * a[2] - c[2] * a[1], c[2] * a[0] - c[0] * a[2], c[0] * a[1] - c[1] * a[0]};
      const double ab[3] = {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
      for (int k = 0; k < 3; ++k) {
        dv[size_t(m.faces[size_t(f) * 3]) * 3 + k] += bc[k] / 6;
        dv[size_t(m.faces[size_t(f) * 3 + 1]) * 3 + k] += ca[k] / 6;
        dv[size_t(m.faces[size_t(f) * 3 + 2]) * 3 + k] += ab[k] / 6;
      }
    }
  }
  if (grad)
    for (size_t i = 0; i < dv.size(); ++i)
      for (int b = 0; b < nbeta; ++b) grad[b] += dv[i] * m.shapedirs[i * size_t(m.B) + b];
  return vol;
}

double body_weight(const BodyModel& m, const double* beta, int nbeta, double* grad) {
  std::vector<double> g(grad ? size_t(std::min(nbeta, m.B)) : 0, 0.0);
  const double w = kBodyDensity * body_volume(m, beta, nbeta, grad ? g.data() : nullptr);
  for (size_t b = 0; b < g.size(); ++b) grad[b] += kBodyDensity * g[b];
  return w;
}

VolumePolynomial::VolumePolynomial(const BodyModel& m, int nbeta) : nb_(std::min(nbeta, m.B)) {
  const int nb = nb_;
  const size_t n1 = size_t(nb), n2 = n1 * n1, n3 = n2 * n1;
  // Faces in fixed chunks, each summed in order, chunks added in order: deterministic.
  constexpr int kChunk = 512;
  const int chunks = (m.F + kChunk - 1) / kChunk;
  std::vector<std::vector<double>> part(static_cast<size_t>(chunks));
  nn::parallel_for(chunks, [&](int64_t ch) {
    std::vector<double>& acc = part[size_t(ch)];
    acc.assign(1 + n1 + n2 + n3, 0.0);
    double* a1 = acc.data() + 1;
    double* a2 = a1 + n1;
    double* a3 = a2 + n2;
    std::vector<double> BxC(n2 * 3);
    auto cross = [](const double* x, const double* y, double* o) {
      o[0] = x[1] * y[2] - x[2] * y[1];
      o[1] = x[2] * y[0] - x[0] * y[2];
      o[2] = x[0] * y[1] - x[1] * y[0];
    };
    auto dot = [](const double* x, const double* y) { return x[0] * y[0] + x[1] * y[1] + x[2] * y[2]; };
    const int f_end = std::min(m.F, int(ch + 1) * kChunk);
    std::vector<double> D(3 * n1 * 3);  // per corner, per component: the shape direction
    for (int f = int(ch) * kChunk; f < f_end; ++f) {
      const double* v0[3];
      double* dirs[3] = {&D[0], &D[3 * n1], &D[6 * n1]};
      for (int k = 0; k < 3; ++k) {
        const size_t v = size_t(m.faces[size_t(f) * 3 + size_t(k)]);
        v0[k] = &m.v_template[v * 3];
        for (int i = 0; i < nb; ++i)
          for (int c = 0; c < 3; ++c) dirs[k][size_t(i) * 3 + size_t(c)] = m.shapedirs[(v * 3 + size_t(c)) * size_t(m.B) + size_t(i)];
      }
      const double *a0 = v0[0], *b0 = v0[1], *c0 = v0[2];
      const double *A = dirs[0], *B = dirs[1], *C = dirs[2];
      double bc[3], ca[3], ab[3], t[3];
      cross(b0, c0, bc);
      cross(c0, a0, ca);
      cross(a0, b0, ab);
      acc[0] += dot(a0, bc);
      for (int i = 0; i < nb; ++i) a1[i] += dot(A + 3 * i, bc) + dot(B + 3 * i, ca) + dot(C + 3 * i, ab);
      for (int i = 0; i < nb; ++i)
        for (int j = 0; j < nb; ++j) {
          double s = 0;
          cross(A + 3 * i, B + 3 * j, t);
          s += dot(c0, t);
          cross(b0, C + 3 * j, t);
          s += dot(A + 3 * i, t);
          cross(B + 3 * i, C + 3 * j, t);
          s += dot(a0, t);
          a2[size_t(i) * n1 + size_t(j)] += s;
        }
      for (int j = 0; j < nb; ++j)
        for (int k = 0; k < nb; ++k) cross(B + 3 * j, C + 3 * k, &BxC[(size_t(j) * n1 + size_t(k)) * 3]);
      for (int i = 0; i < nb; ++i)
        for (size_t jk = 0; jk < n2; ++jk) a3[size_t(i) * n2 + jk] += dot(A + 3 * i, &BxC[jk * 3]);
    }
  });
  c1_.assign(n1, 0.0);
  c2_.assign(n2, 0.0);
  c3_.assign(n3, 0.0);
  for (const std::vector<double>& acc : part) {
    c0_ += acc[0];
    for (size_t i = 0; i < n1; ++i) c1_[i] += acc[1 + i];
    for (size_t i = 0; i < n2; ++i) c2_[i] += acc[1 + n1 + i];
    for (size_t i = 0; i < n3; ++i) c3_[i] += acc[1 + n1 + n2 + i];
  }
}

double VolumePolynomial::volume(const double* beta, double* grad) const {
  const int nb = nb_;
  const size_t n1 = size_t(nb), n2 = n1 * n1;
  double v = c0_;
  for (int i = 0; i < nb; ++i) v += c1_[size_t(i)] * beta[i];
  for (int i = 0; i < nb; ++i)
    for (int j = 0; j < nb; ++j) v += c2_[size_t(i) * n1 + size_t(j)] * beta[i] * beta[j];
  for (int i = 0; i < nb; ++i)
    for (int j = 0; j < nb; ++j) {
      const double bij = beta[i] * beta[j];
      const double* row = &c3_[size_t(i) * n2 + size_t(j) * n1];
      for (int k = 0; k < nb; ++k) v += row[k] * bij * beta[k];
    }
  if (grad)
    for (int m = 0; m < nb; ++m) {
      double g = c1_[size_t(m)];
      for (int j = 0; j < nb; ++j) g += (c2_[size_t(m) * n1 + size_t(j)] + c2_[size_t(j) * n1 + size_t(m)]) * beta[j];
      for (int j = 0; j < nb; ++j)
        for (int k = 0; k < nb; ++k)
          g += (c3_[size_t(m) * n2 + size_t(j) * n1 + size_t(k)] + c3_[size_t(j) * n2 + size_t(m) * n1 + size_t(k)] +
                c3_[size_t(j) * n2 + size_t(k) * n1 + size_t(m)]) *
               beta[j] * beta[k];
      grad[m] += g / 6;
    }
  return v / 6;
}

double VolumePolynomial::weight(const double* beta, double* grad) const {
  std::vector<double> g(grad ? size_t(nb_) : 0, 0.0);
  const double w = kBodyDensity * volume(beta, grad ? g.data() : nullptr);
  for (size_t b = 0; b < g.size(); ++b) grad[b] += kBodyDensity * g[b];
  return w;
}

double shoulder_width(const BodyModel& m, const double* beta, int nbeta, double* grad) {
  nbeta = std::min(nbeta, m.B);
  const std::vector<double> J = m.shaped_joints(beta, nbeta);
  double d[3];
  for (int c = 0; c < 3; ++c) d[c] = J[16 * 3 + size_t(c)] - J[17 * 3 + size_t(c)];
  const double w = std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
  if (grad && w > 0)
    for (int b = 0; b < nbeta; ++b)
      for (int c = 0; c < 3; ++c)
        grad[b] += d[c] / w * (m.J_shapedirs[(16 * 3 + size_t(c)) * m.B + b] - m.J_shapedirs[(17 * 3 + size_t(c)) * m.B + b]);
  return w;
}

// ---------------------------------------------------------------------------
// Point sets

std::vector<int> choose_surface_vertices(const BodyModel& m, int count) {
  const std::vector<int> part = m.vertex_part();
  auto denser = [](int j) {  // head, wrists, hands, ankles, feet
    return j == 15 || j == 20 || j == 21 || j == 22 || j == 23 || j == 7 || j == 8 || j == 10 || j == 11;
  };
  const double* X = m.v_template.data();
  int seed = 0;
  double best = std::numeric_limits<double>::infinity();
  for (int v = 0; v < m.V; ++v) {
    double d = 0;
    for (int c = 0; c < 3; ++c) d += (X[3 * v + c] - m.J_template[size_t(c)]) * (X[3 * v + c] - m.J_template[size_t(c)]);
    if (d < best) {
      best = d;
      seed = v;
    }
  }
  std::vector<double> dmin(size_t(m.V), std::numeric_limits<double>::infinity());
  std::vector<int> chosen;
  int next = seed;
  for (int k = 0; k < count && k < m.V; ++k) {
    chosen.push_back(next);
    const double* c = X + 3 * size_t(next);
    nn::parallel_for(
        m.V,
        [&](int64_t v) {
          const double dx = X[3 * v] - c[0], dy = X[3 * v + 1] - c[1], dz = X[3 * v + 2] - c[2];
          const double d = std::sqrt(dx * dx + dy * dy + dz * dz) * (denser(part[size_t(v)]) ? 1.5 : 1.0);
          if (d < dmin[size_t(v)]) dmin[size_t(v)] = d;
        },
        4096);
    next = int(std::max_element(dmin.begin(), dmin.end()) - dmin.begin());  // first maximum: deterministic
  }
  return chosen;
}

std::vector<int> compute_mirror_vertices(const BodyModel& m) {
  std::vector<int> mirror(size_t(m.V), 0);
  const double* X = m.v_template.data();
  nn::parallel_for(
      m.V,
      [&](int64_t v) {
        const double q[3] = {-X[3 * v], X[3 * v + 1], X[3 * v + 2]};
        double best = std::numeric_limits<double>::infinity();
        int arg = 0;
        for (int u = 0; u < m.V; ++u) {
          const double dx = X[3 * u] - q[0], dy = X[3 * u + 1] - q[1], dz = X[3 * u + 2] - q[2];
          const double d = dx * dx + dy * dy + dz * dz;
          if (d < best) {
            best = d;
            arg = u;
          }
        }
        mirror[size_t(v)] = arg;
      },
      64);
  return mirror;
}

// ---------------------------------------------------------------------------
// OBJ

void write_obj(const std::string& path, const float* v, int V, const std::vector<int>& faces) {
  std::string s;
  s.reserve(size_t(V) * 36 + faces.size() * 8);
  char line[96];
  for (int i = 0; i < V; ++i) {
    std::snprintf(line, sizeof line, "v %.6f %.6f %.6f\n", v[3 * i], v[3 * i + 1], v[3 * i + 2]);
    s += line;
  }
  for (size_t f = 0; f + 2 < faces.size(); f += 3) {
    std::snprintf(line, sizeof line, "f %d %d %d\n", faces[f] + 1, faces[f + 1] + 1, faces[f + 2] + 1);
    s += line;
  }
  nn::write_file_atomic(path, s);
}

void write_obj(const std::string& path, const std::vector<double>& vertices, const std::vector<int>& faces) {
  std::vector<float> v(vertices.begin(), vertices.end());
  write_obj(path, v.data(), int(v.size() / 3), faces);
}

}  // namespace smpl
