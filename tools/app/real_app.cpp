// tools/app/real_app.cpp — phd_eval --real: phd_fit on each folder, then eval::score_real.
#include "tools/app/real_app.h"

#include <algorithm>
#include <cstdio>

#include <unistd.h>

#include "eval/real.h"
#include "nn/io/io.h"
#include "nn/io/json.h"
#include "nn/io/staged.h"
#include "phd/data/keypoints_io.h"
#include "tools/app/cli.h"
#include "tools/app/fit_app.h"

namespace app {

namespace {

// The entries of dir whose names start with prefix, sorted.
std::vector<std::string> entries(const std::string& dir, const std::string& prefix) {
  std::vector<std::string> out;
  if (!nn::is_dir(dir)) return out;
  for (const std::string& n : nn::list_dir(dir))
    if (n.compare(0, prefix.size(), prefix) == 0) out.push_back(dir + "/" + n);
  return out;
}

std::string base_name(const std::string& path) {
  std::string p = path;
  while (p.size() > 1 && p.back() == '/') p.pop_back();
  return p.substr(p.find_last_of('/') + 1);
}

// The folder's camera: camera.json, else a Calib*.toml (Pose2Sim's calibration of every
// camera) in it or in its parent, of which phd_fit takes the camera named in the keypoint path.
std::string camera_file(const std::string& dir) {
  if (nn::file_exists(dir + "/camera.json")) return dir + "/camera.json";
  for (const std::string& d : {dir, dir + "/.."})
    for (const char* prefix : {"Calib", "calib"})
      for (const std::string& f : entries(d, prefix))
        if (f.size() > 5 && f.compare(f.size() - 5, 5, ".toml") == 0) return f;
  throw nn::IoError(dir + ": no camera.json (nor a Calib*.toml here or in the folder above)");
}

// phd_fit's arguments for one folder.
std::vector<std::string> fit_args(const RealEvalJob& job, const std::string& dir, const std::string& out) {
  const std::vector<std::string> kp = entries(dir, "keypoints");
  if (kp.empty()) throw nn::IoError(dir + ": no keypoints* folder (the detector's per-frame files)");
  std::vector<std::string> a = {"--keypoints", kp[0], "--out", out};
  if (job.assumed_focal) {
    const smpl::Camera K = phd::read_camera(camera_file(dir));
    a.insert(a.end(), {"--width", std::to_string(K.width), "--height-px", std::to_string(K.height)});
  } else {
    a.insert(a.end(), {"--camera", camera_file(dir)});
  }
  const std::vector<std::string> cal = entries(dir, "calibration");
  if (!job.calibration.empty()) {
    a.insert(a.end(), {"--calibration", job.calibration});
  } else if (!cal.empty()) {
    a.insert(a.end(), {"--calibration", cal[0], "--rest", job.rest});
  } else {
    nn::write_file_atomic(out + ".zero_shape.json", "[0]\n");
    a.insert(a.end(), {"--shape", out + ".zero_shape.json"});
  }
  if (job.height > 0) {
    a.insert(a.end(), {"--height", nn::number_text(job.height), "--weight", nn::number_text(job.weight)});
  } else if (nn::file_exists(dir + "/subject.json")) {
    a.insert(a.end(), {"--subject", dir + "/subject.json"});
  }
  if (job.overlays && nn::file_exists(dir + "/frames")) a.insert(a.end(), {"--frames", dir + "/frames"});
  if (!job.overlays) a.push_back("--no-images");
  a.insert(a.end(), job.fit_args.begin(), job.fit_args.end());
  return a;
}

// The fitted frames of a results.json, for scoring.
std::vector<eval::RealFit> read_fits(const std::string& path) {
  const json::Value js = json::Value::parse(nn::read_file(path), path);
  std::vector<eval::RealFit> fits;
  for (const json::Value& f : js.at("frames").elements()) {
    eval::RealFit r;
    r.ok = f.at("ok").as_bool();
    if (r.ok)
      for (const json::Value& v : f.at("joints45").elements()) r.joints45.push_back(float(v.as_number()));
    fits.push_back(std::move(r));
  }
  return fits;
}

std::string row(const std::string& name, const eval::RealScores& s, int flagged) {
  char b[512];
  if (s.scored == 0) {  // no figure to give: never a row of zeros that reads as a perfect fit
    std::snprintf(b, sizeof b, "| %s | 0 / %d | %d | n/a | n/a | n/a | n/a | n/a | n/a | n/a |", name.c_str(), s.frames, flagged);
    return b;
  }
  std::snprintf(b, sizeof b, "| %s | %d / %d | %d | %.1f | %.1f | %+.0f | %.0f | %d | %.1f / %.1f | %.0f / %.0f (truth %.0f) |",
                name.c_str(), s.scored, s.frames, flagged, s.pa_mpjpe_mm, s.root_aligned_mm, s.depth_mean_mm, s.depth_median_abs_mm,
                s.depth_over_500mm, s.facing_mean_deg, s.facing_median_deg, s.jump_median_mm, s.jump_max_mm, s.truth_jump_median_mm);
  return b;
}

// run_real_eval once OUT's folders are known to come out again on a failure.
int fit_and_score(const RealEvalJob& job) {
  // Each recording's fit goes to OUT/real/<its folder's name>: two of one name would share it.
  for (size_t i = 0; i < job.dirs.size(); ++i)
    for (size_t k = 0; k < i; ++k)
      if (base_name(job.dirs[i]) == base_name(job.dirs[k]))
        throw UsageError("--real: " + job.dirs[k] + " and " + job.dirs[i] + " are both named " + base_name(job.dirs[i]) +
                         ", and each recording's fit goes to OUT/real/<its name>: give folders of different names");
  std::string md =
      "| recording | frames scored | frames flagged | PA-MPJPE (mm) | root-aligned (mm) | mid-hip depth error, mean (mm) | median abs (mm) "
      "| "
      "frames > 0.5 m | facing error mean / median (deg) | depth jump median / max (mm) |\n|---|---|---|---|---|---|---|---|---|---|\n";
  std::string by_point = "| recording |";
  for (const char* n : eval::kRealPointNames) by_point += std::string(" ") + n + " |";
  by_point += "\n|---|";
  for (int k = 0; k < eval::kRealPoints; ++k) by_point += "---|";
  by_point += "\n";
  std::string notes;  // frame counts that differ, recordings with nothing scored
  // OUT/real appears with every recording's fit or not at all: a recording that fails
  // leaves none of the others' (nor a report of them).
  nn::StagedFolder staged(job.out + "/real");
  for (const std::string& dir : job.dirs) {
    const std::string name = base_name(dir);
    const eval::RealTruth truth = eval::load_real_truth(dir + "/truth_markers_camera.json");
    const std::string out = staged.path() + "/" + name;
    std::fprintf(stderr, "phd_eval: fitting %s\n", dir.c_str());
    const FitResult r = fit_app(fit_args(job, dir, out));
    if (r.code != 0) throw nn::IoError(dir + ": phd_fit failed: " + r.message);
    const json::Value results = json::Value::parse(nn::read_file(out + "/results.json"), out + "/results.json");
    int flagged = 0;
    for (const json::Value& f : results.at("frames").elements()) flagged += f.at("flags").size() > 0;
    const eval::RealScores s = eval::score_real(read_fits(out + "/results.json"), truth);
    md += row(name, s, flagged) + "\n";
    by_point += "| " + name + " |";
    for (double e : s.point_pa_mm) by_point += s.scored ? " " + std::to_string(int(std::lround(e))) + " |" : std::string(" n/a |");
    by_point += "\n";
    if (s.truth_frames != s.fitted_frames) {
      const std::string note = truth.source + " has " + std::to_string(s.truth_frames) + " frames, the keypoints " +
                               std::to_string(s.fitted_frames) + ": frame i of one is frame i of the other, the " +
                               std::to_string(s.frames - std::min(s.truth_frames, s.fitted_frames)) + " beyond are not scored";
      std::fprintf(stderr, "phd_eval: warning: %s\n", note.c_str());
      notes += "- " + note + "\n";
    }
    if (s.scored == 0) {
      const std::string note = name + ": no frame scored (none is both fitted and complete in the truth)";
      std::fprintf(stderr, "phd_eval: warning: %s\n", note.c_str());
      notes += "- " + note + "\n";
    }
  }
  std::string report =
      "# Real recordings\n\nphd_fit on each folder as a user runs it (raw detector files), scored against the folder's "
      "3D pseudo-truth (eval/real.h: 13 points, hips, knees, ankles, shoulders, elbows, wrists, nose).\n\n" +
      md + (notes.empty() ? "" : "\n" + notes) +
      "\nPA-MPJPE by point (mm, the mean over the scored frames of each point's error after the frame's alignment):\n\n" + by_point;
  staged.commit();
  nn::write_file_atomic(job.out + "/real_report.md", report);
  std::printf("%s\nwrote %s/real_report.md\n", report.c_str(), job.out.c_str());
  return 0;
}

}  // namespace

int run_real_eval(const RealEvalJob& job) {
  // The folders OUT/real needs that are not there yet (OUT and its missing parents, deepest
  // first): a run that fails removes them again when they are empty, so that it leaves
  // nothing new behind (an empty OUT stayed). A folder that was there before is never removed.
  std::vector<std::string> made;
  for (std::string d = job.out; !d.empty() && !nn::file_exists(d); d = nn::parent_dir(d)) made.push_back(d);
  try {
    return fit_and_score(job);
  } catch (...) {
    for (const std::string& d : made) rmdir(d.c_str());  // an empty folder only: one with entries stays
    throw;
  }
}

}  // namespace app
