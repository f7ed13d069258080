// tools/app/body_app.cpp — phd_body's commands: build, inspect and picture body models.
#include "tools/app/body_app.h"

#include <algorithm>
#include <cctype>
#include <climits>
#include <cmath>
#include <cstdio>
#include <string>
#include <utility>
#include <vector>

#include "nn/io/io.h"
#include "nn/progress.h"
#include "smpl/body_layer.h"
#include "smpl/body_model.h"
#include "smpl/build/makehuman.h"
#include "smpl/render/render.h"
#include "tools/app/cli.h"
#include "tools/app/export_app.h"

namespace app {

namespace {

const char* kDefaultModel = "weights/body/phd_neutral.npz";

int cmd_make(int argc, char** argv) {
  Cli cli("phd_body make", "Build SMPL-layout body models from MakeHuman's CC0 data.");
  cli.option("makehuman", "../shared/data/makehuman", "the MakeHuman data folder")
      .option("out", "weights/body", "output folder")
      .option("genders", "neutral,female,male", "which models to build (comma separated)")
      .option("samples", "1000", "phenotypes per model (each also mirrored)")
      .option("components", "16", "shape components kept")
      .option("seed", "1", "random seed");
  if (cli.parse_or_help(argc, argv, 2)) return 0;
  const int samples = int(cli.integer("samples", 1, 1000000)), components = int(cli.integer("components", 1, 300));
  const uint64_t seed = uint64_t(cli.integer("seed", 0, LONG_MAX));
  const std::string out = cli.output_path("out");
  // Every name checked before the first build (a bad second name used to come after the
  // first model was built and written); the models are written together at the end.
  std::vector<std::string> genders;
  std::string list = cli.str("genders") + ",";
  for (size_t at; (at = list.find(',')) != std::string::npos; list.erase(0, at + 1)) {
    const std::string g = list.substr(0, at);
    if (g.empty()) continue;
    if (g != "neutral" && g != "female" && g != "male") throw UsageError("--genders: \"" + g + "\" is not neutral, female or male");
    if (std::find(genders.begin(), genders.end(), g) != genders.end()) throw UsageError("--genders: \"" + g + "\" is named twice");
    genders.push_back(g);
  }
  if (genders.empty()) throw UsageError("--genders: no model named (neutral, female and / or male)");
  std::vector<std::pair<std::string, std::string>> files;
  std::string summary;
  for (const std::string& g : genders) {
    smpl::MakeHumanOptions opt;
    opt.data_dir = cli.input_path("makehuman");
    opt.gender = g;
    opt.samples = samples;
    opt.components = components;
    opt.seed = seed;
    nn::ProgressBar bar("phd_" + g, 1000);
    smpl::MakeHumanReport rep;
    smpl::BodyModel m = smpl::build_from_makehuman(opt, &rep, [&](const std::string& step, double f) { bar.update(long(f * 1000), step); });
    bar.finish();
    const std::string path = out + "/phd_" + g + ".npz";
    files.emplace_back(path, m.to_bytes());
    char text[640];
    std::snprintf(text, sizeof text,
                  "%s: %d vertices, %d faces, %d shape components, built in %.1f s\n"
                  "  held-out PCA reconstruction error: %.2f mm mean vertex (10 components), %.2f mm (all %d)\n"
                  "  variance explained by 10 components: %.3f %%\n"
                  "  joint regressor vs the rig's joints on held-out phenotypes: %.2f mm mean, %.2f mm 95th percentile, %.2f mm max\n",
                  path.c_str(), m.V, m.F, m.B, rep.seconds, rep.pca_error_mm_10, rep.pca_error_mm_all, m.B, 100 * rep.explained_variance_10,
                  rep.regressor_error_mm, rep.regressor_error_p95_mm, rep.regressor_error_max_mm);
    summary += text;
  }
  nn::make_dirs(out);
  nn::write_files_atomic(files);  // all the models or none
  std::fputs(summary.c_str(), stdout);
  return 0;
}

int cmd_info(int argc, char** argv) {
  Cli cli("phd_body info FILE", "Print a body model's sizes and measurements.");
  if (cli.parse_or_help(argc, argv, 2)) return 0;
  const std::string path = cli.positional().empty() ? nn::resource_path(kDefaultModel) : cli.positional()[0];
  const smpl::BodyModel m = smpl::BodyModel::load(path);
  std::vector<double> beta(size_t(m.B), 0.0);
  std::printf("%s\n", path.c_str());
  std::printf("  vertices %d, faces %d, joints %d (+%d vertex keypoints), shape dimensions %d, pose blend shapes %s\n", m.V, m.F,
              smpl::kJoints, smpl::kExtra, m.B, m.posedirs.empty() ? "none" : "yes");
  std::printf("  mean shape: height %.3f m, weight %.1f kg, shoulder width %.3f m\n", smpl::body_height(m, beta.data(), m.B),
              smpl::body_weight(m, beta.data(), m.B), smpl::shoulder_width(m, beta.data(), m.B));
  std::printf("  population means: height %.3f m, weight %.1f kg\n", m.mean_height, m.mean_weight);
  if (m.B > 0) {
    beta[0] = -2;
    const double h_lo = smpl::body_height(m, beta.data(), m.B), w_lo = smpl::body_weight(m, beta.data(), m.B);
    beta[0] = 2;
    const double h_hi = smpl::body_height(m, beta.data(), m.B), w_hi = smpl::body_weight(m, beta.data(), m.B);
    std::printf("  beta_0 = -2 .. +2: height %.3f .. %.3f m, weight %.1f .. %.1f kg\n", h_lo, h_hi, w_lo, w_hi);
  }
  return 0;
}

// Front and side views of the mean shape and of beta_0, beta_1 = -2, +2, in a T-pose.
int cmd_render(int argc, char** argv) {
  Cli cli("phd_body render [FILE]", "Render the mean shape and beta_0, beta_1 = -2, +2 in the rest (T) pose.");
  cli.option("out", "out/body_shapes.png", "output PNG").option("size", "360", "height of each view in pixels");
  cli.flag("points", "draw the prior's points: 24 joints (red), 21 keypoint vertices (yellow), 238 surface vertices (blue)");
  if (cli.parse_or_help(argc, argv, 2)) return 0;
  const int H = int(cli.integer("size", 16, 4096)), W = H * 3 / 4;
  const std::string out = cli.output_path("out");
  // The picture is a PNG whatever the name: r.jpg held PNG bytes, which readers going by the
  // name take for a damaged JPEG.
  const size_t dot = out.rfind('.');
  std::string ext = dot == std::string::npos ? "" : out.substr(dot);
  for (char& c : ext) c = char(std::tolower(static_cast<unsigned char>(c)));
  if (ext != ".png") throw UsageError("--out " + out + ": the picture is written as PNG: give a name ending in .png");
  const std::string path = cli.positional().empty() ? nn::resource_path(kDefaultModel) : cli.positional()[0];
  const smpl::BodyModel m = smpl::BodyModel::load(path);
  struct Shape {
    const char* label;
    int index;
    double value;
  };
  const Shape shapes[] = {{"mean", -1, 0}, {"beta0 -2", 0, -2}, {"beta0 +2", 0, 2}, {"beta1 -2", 1, -2}, {"beta1 +2", 1, 2}};
  std::vector<render::Image> tiles;
  for (int view = 0; view < 2; ++view)
    for (const Shape& s : shapes) {
      std::vector<double> beta(size_t(m.B), 0.0);
      if (s.index >= 0 && s.index < m.B) beta[size_t(s.index)] = s.value;
      const std::vector<double> v = m.shaped_vertices(beta.data(), m.B);
      std::vector<float> vf(v.begin(), v.end());
      const render::View cam_view = render::orbit(render::Vec3{0, 0, 0}, 4.0, view == 0 ? 0 : 90, 5);
      // One camera for every tile of a row, fitted to the largest shape, so sizes compare.
      static smpl::Camera cam[2];
      if (s.index < 0 || !cam[view].fx) {
        std::vector<double> big(size_t(m.B), 0.0);
        if (m.B > 0) big[0] = 2.5;
        const std::vector<double> vb = m.shaped_vertices(big.data(), m.B);
        std::vector<float> fb(vb.begin(), vb.end());
        cam[view] = render::fit_camera(W, H, cam_view, fb.data(), m.V, 0.04);
      }
      render::Canvas canvas(W, H, render::Color{245, 245, 240});
      render::Mesh mesh;
      mesh.vertices = vf.data();
      mesh.num_vertices = m.V;
      mesh.faces = m.faces.data();
      mesh.num_faces = m.F;
      canvas.draw_mesh(cam[view], cam_view, mesh, render::MeshStyle{});
      char label[96];
      std::snprintf(label, sizeof label, "%s  %.2f m %.0f kg", s.label, smpl::body_height(m, beta.data(), m.B),
                    smpl::body_weight(m, beta.data(), m.B));
      if (cli.on("points")) {
        const std::vector<double> J = m.shaped_joints(beta.data(), m.B);
        auto dot = [&](const double* p, render::Color c, double r) {
          render::fill_circle(canvas.image(), render::project(cam[view], cam_view, render::Vec3{p[0], p[1], p[2]}), r, c);
        };
        for (int id : m.surface_vertex_ids) dot(&v[size_t(id) * 3], render::Color{40, 90, 230}, 1.5);
        for (int id : m.extra_vertex_ids) dot(&v[size_t(id) * 3], render::Color{240, 200, 0}, 2.5);
        for (int j = 0; j < smpl::kJoints; ++j) dot(&J[size_t(j) * 3], render::Color{220, 30, 30}, 2.5);
      }
      render::draw_text(canvas.image(), 6, 6, label, render::Color{20, 20, 20}, 1);
      tiles.push_back(canvas.image());
    }
  const render::Image sheet = render::contact_sheet(tiles, 5, render::Color{255, 255, 255}, 4);
  nn::make_parent_dirs(out);
  sheet.save_png(out);
  std::printf("wrote %s (%dx%d)\n", out.c_str(), sheet.width, sheet.height);
  return 0;
}

}  // namespace

int body_main(int argc, char** argv) {
  return run_commands("phd_body", {{"make", cmd_make}, {"info", cmd_info}, {"render", cmd_render}, {"export", export_command}}, argc, argv);
}

}  // namespace app
