#include "phd/train/motion_data.h"

#include <algorithm>
#include <climits>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <set>
#include <stdexcept>

#include "nn/io/io.h"
#include "nn/io/npz.h"
#include "nn/progress.h"
#include "smpl/mocap/readers.h"
#include "smpl/mocap/retarget.h"

namespace phd {

std::vector<int> PoseDataset::split_frames(int split) const {
  std::vector<int> out;
  for (int i = 0; i < frames(); ++i)
    if (clip_split[size_t(clip[size_t(i)])] == split) out.push_back(i);
  return out;
}

int default_split(const std::string& name) {
  static const char* const kVal[] = {"07_12", "08_11", "09_10"};
  static const char* const kHeldOut[] = {"005_16", "005_17", "006_14", "006_15"};
  if (name.rfind("16_", 0) == 0) return 1;
  for (const char* v : kVal)
    if (name == v) return 1;
  for (const char* v : kHeldOut)
    if (name == v) return 2;
  return 0;
}

namespace {
const char* const kSplitNames[] = {"train", "val", "heldout"};
}  // namespace

const char* split_name(int split) {
  if (split < 0 || split > 2) throw std::invalid_argument("split " + std::to_string(split) + " is not 0, 1 or 2");
  return kSplitNames[split];
}

int split_index(const std::string& name) {
  for (int i = 0; i < 3; ++i)
    if (name == kSplitNames[i]) return i;
  return -1;
}

std::string canonical_clip_name(const std::string& name) {
  const size_t u = name.find('_');
  if (u == std::string::npos || u == 0 || u + 1 == name.size()) return name;
  for (size_t i = 0; i < name.size(); ++i)
    if (i != u && (name[i] < '0' || name[i] > '9')) return name;
  if (u > 6 || name.size() - u - 1 > 6) return name;
  char buf[32];
  std::snprintf(buf, sizeof buf, "%02d_%02d", std::atoi(name.c_str()), std::atoi(name.c_str() + u + 1));
  return buf;
}

void PoseDataset::save(const std::string& path) const {
  npz::NpzFile f;
  const int64_t N = frames(), C = int64_t(clip_names.size());
  f.set("poses", npz::Array::from_f32({N, smpl::kPoseDims}, poses));
  f.set("transl", npz::Array::from_f32({N, 3}, transl));
  f.set("clip", npz::Array::from_i32({N}, std::vector<int32_t>(clip.begin(), clip.end())));
  std::string names;
  for (const std::string& n : clip_names) names += (names.empty() ? "" : "\n") + n;
  f.set("clip_names", npz::Array::from_u8({int64_t(names.size())}, std::vector<uint8_t>(names.begin(), names.end())));
  f.set("clip_subject", npz::Array::from_i32({C}, std::vector<int32_t>(clip_subject.begin(), clip_subject.end())));
  f.set("clip_split", npz::Array::from_u8({C}, std::vector<uint8_t>(clip_split.begin(), clip_split.end())));
  f.set("fps", npz::Array::from_f64({}, {fps}));
  f.save(path, /*compress=*/true);
}

PoseDataset PoseDataset::load(const std::string& path) {
  const npz::NpzFile f = npz::NpzFile::load(path);
  PoseDataset d;
  auto need = [&](const char* key) -> const npz::Array& { return f.at(key); };
  auto bad = [&](const std::string& what) { return nn::IoError(path + ": " + what); };
  // Integers checked in int64 before they become ints (clip 2^32 read as clip 0).
  auto ints = [&](const char* key, int64_t lo, int64_t hi) {
    std::vector<int> out;
    for (int64_t v : need(key).to_i64()) {
      if (v < lo || v > hi)
        throw bad(std::string("\"") + key + "\" holds " + std::to_string(v) + ", outside [" + std::to_string(lo) + ", " +
                  std::to_string(hi) + "]");
      out.push_back(int(v));
    }
    return out;
  };
  d.poses = need("poses").to_f32();
  d.transl = need("transl").to_f32();
  for (const auto& [key, v] : {std::make_pair("poses", &d.poses), std::make_pair("transl", &d.transl)})
    for (size_t i = 0; i < v->size(); ++i)
      if (!std::isfinite((*v)[i])) throw bad(std::string("\"") + key + "\" value " + std::to_string(i) + " is not finite");
  d.clip = ints("clip", 0, INT_MAX);
  const npz::Array& names = need("clip_names");
  std::string s(names.data.begin(), names.data.end());
  for (size_t at = 0; at <= s.size();) {
    const size_t nl = s.find('\n', at);
    d.clip_names.push_back(s.substr(at, nl == std::string::npos ? std::string::npos : nl - at));
    if (nl == std::string::npos) break;
    at = nl + 1;
  }
  d.clip_subject = ints("clip_subject", INT_MIN, INT_MAX);
  d.clip_split = ints("clip_split", 0, 2);
  const std::vector<double> fps = need("fps").to_f64();
  if (fps.size() != 1 || !(fps[0] > 0 && fps[0] <= 1000))
    throw bad("\"fps\" must be one frame rate in (0, 1000], it holds " +
              (fps.size() == 1 ? nn::number_text(fps[0]) : std::to_string(fps.size()) + " numbers"));
  d.fps = fps[0];
  const size_t N = d.clip.size(), C = d.clip_names.size();
  if (d.poses.size() != N * smpl::kPoseDims || d.transl.size() != N * 3 || d.clip_subject.size() != C || d.clip_split.size() != C)
    throw nn::IoError(path + ": pose dataset arrays disagree in length");
  for (int c : d.clip)
    if (c < 0 || size_t(c) >= C) throw nn::IoError(path + ": clip index out of range");
  return d;
}

std::vector<ClipFile> find_clips(const std::string& folder) {
  std::vector<ClipFile> out;
  std::vector<std::string> stack = {folder};
  while (!stack.empty()) {
    const std::string dir = stack.back();
    stack.pop_back();
    const std::vector<std::string> names = nn::list_dir(dir);
    std::string asf;
    for (const std::string& n : names)
      if (n.size() > 4 && n.compare(n.size() - 4, 4, ".asf") == 0) asf = dir + "/" + n;
    for (const std::string& n : names) {
      const std::string p = dir + "/" + n;
      if (nn::is_dir(p)) {
        stack.push_back(p);
        continue;
      }
      const bool bvh = n.size() > 4 && n.compare(n.size() - 4, 4, ".bvh") == 0;
      const bool amc = n.size() > 4 && n.compare(n.size() - 4, 4, ".amc") == 0;
      if (!bvh && !amc) continue;
      if (amc && asf.empty()) throw nn::IoError(p + ": an AMC clip needs an .asf skeleton in its folder");
      ClipFile c;
      c.name = n.substr(0, n.size() - 4);
      c.path = p;
      c.asf = amc ? asf : "";
      c.subject = std::atoi(c.name.c_str());
      if (c.name.find('_') == std::string::npos) c.subject = -1;
      out.push_back(c);
    }
  }
  std::sort(out.begin(), out.end(), [](const ClipFile& a, const ClipFile& b) {
    return a.name != b.name ? a.name < b.name : a.asf.empty() > b.asf.empty();  // BVH first
  });
  return out;
}

PoseDataset build_pose_dataset(const BuildOptions& opt, const smpl::BodyModel& model) {
  std::vector<ClipFile> files = find_clips(opt.folder);
  // One source per clip name: the BVH where both formats exist.
  files.erase(std::unique(files.begin(), files.end(), [](const ClipFile& a, const ClipFile& b) { return a.name == b.name; }), files.end());
  if (files.empty()) throw nn::IoError(opt.folder + ": no .bvh or .amc clips found");
  std::set<std::string> names;
  for (const ClipFile& f : files) names.insert(f.name);
  std::vector<ClipFile> kept;
  for (const ClipFile& f : files) {
    const std::string c = canonical_clip_name(f.name);
    if (c != f.name && names.count(c)) {
      std::fprintf(stderr, "phd_data: %s left out: the same CMU trial as %s\n", f.path.c_str(), c.c_str());
      continue;
    }
    kept.push_back(f);
  }
  files = kept;
  PoseDataset d;
  d.fps = opt.fps;
  std::vector<double> beta(size_t(model.B), 0.0);
  std::map<std::string, mocap::Asf> skeletons;
  nn::ProgressBar bar("retargeting", long(files.size()), "clips");
  for (size_t i = 0; i < files.size(); ++i) {
    const ClipFile& cf = files[i];
    mocap::Clip clip;
    if (cf.asf.empty()) {
      clip = mocap::read_bvh(cf.path);
    } else {
      if (!skeletons.count(cf.asf)) skeletons[cf.asf] = mocap::read_asf(cf.asf);
      clip = mocap::read_amc(skeletons[cf.asf], cf.path);
    }
    const smpl::JointMap map = smpl::JointMap::detect(clip, opt.joint_maps);
    clip = smpl::drop_first_frames(clip, map.drop_first_frames).resampled(opt.fps);
    const smpl::Motion m = smpl::retarget(clip, map, model, beta.data(), model.B);
    const int c = int(d.clip_names.size());
    d.clip_names.push_back(cf.name);
    d.clip_subject.push_back(cf.subject);
    d.clip_split.push_back(default_split(cf.name));
    for (int f = 0; f < m.frames; ++f) {
      d.poses.insert(d.poses.end(), m.pose.begin() + f * smpl::kPoseDims, m.pose.begin() + (f + 1) * smpl::kPoseDims);
      d.transl.insert(d.transl.end(), m.transl.begin() + f * 3, m.transl.begin() + (f + 1) * 3);
      d.clip.push_back(c);
    }
    bar.update(long(i + 1), cf.name);
  }
  bar.finish();
  return d;
}

}  // namespace phd
