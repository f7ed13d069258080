// The video memory benchmark (make bench BENCH_ARGS=video): phd_fit's peak memory on a long
// 1080p video with overlays, to show that it stays flat in the video's length. The video is
// made from the demo: its 48 frames cycled to PHD_BENCH_VIDEO_FRAMES frames (default 2000),
// keypoints and camera scaled 2x to 1920x1080, the images upscaled once and linked by name.
#include <unistd.h>
#include <cstdio>
#include <cstdlib>
#include <string>

#include "bench.h"
#include "nn/io/io.h"
#include "nn/io/staged.h"
#include "phd/data/keypoints_io.h"
#include "smpl/render/render.h"

namespace bench {

namespace {

std::string run(const std::string& cmd) {
  std::string out;
  if (FILE* p = popen(cmd.c_str(), "r")) {
    char buf[4096];
    while (size_t n = fread(buf, 1, sizeof buf, p)) out.append(buf, n);
    pclose(p);
  }
  return out;
}

// Upscales to 1920 wide (nearest pixel: only the size matters here).
render::Image doubled(const render::Image& im) {
  render::Image out(im.width * 2, im.height * 2, render::Color{0, 0, 0});
  for (int y = 0; y < out.height; ++y)
    for (int x = 0; x < out.width; ++x) {
      const uint8_t* s = &im.pixels[(size_t(y / 2) * size_t(im.width) + size_t(x / 2)) * 3];
      uint8_t* d = &out.pixels[(size_t(y) * size_t(out.width) + size_t(x)) * 3];
      d[0] = s[0], d[1] = s[1], d[2] = s[2];
    }
  return out;
}

// The video folder; returns its path.
std::string make_video(int frames) {
  const std::string demo = "examples/demo/subject_00", dir = "build/bench-video";
  nn::make_dirs(dir + "/keypoints");
  nn::make_dirs(dir + "/images");
  nn::make_dirs(dir + "/sources");
  smpl::Camera K = phd::read_camera(demo + "/camera.json");
  K.fx *= 2, K.fy *= 2, K.cx = (K.cx + 0.5) * 2 - 0.5, K.cy = (K.cy + 0.5) * 2 - 0.5, K.width *= 2, K.height *= 2;
  phd::write_camera(dir + "/camera.json", K);
  nn::write_file_atomic(dir + "/zero_shape.json", "[0]\n");
  char name[64];
  for (int s = 0; s < 48; ++s) {
    std::snprintf(name, sizeof name, "/sources/%06d.png", s);
    if (!nn::file_exists(dir + name)) {
      char src[64];
      std::snprintf(src, sizeof src, "/images/%06d.png", s);
      doubled(render::Image::load(demo + src)).save_png(dir + name);
    }
  }
  for (int i = 0; i < frames; ++i) {
    char src[64];
    std::snprintf(src, sizeof src, "/frames/%06d.json", i % 48);
    phd::Keypoints2D k = phd::read_keypoints_file(demo + src);
    for (int j = 0; j < 17; ++j)
      k.coco[3 * j] = (k.coco[3 * j] + 0.5f) * 2 - 0.5f, k.coco[3 * j + 1] = (k.coco[3 * j + 1] + 0.5f) * 2 - 0.5f;
    for (int j = 0; j < 4; ++j) k.bbox[j] *= 2;
    std::snprintf(name, sizeof name, "/keypoints/%06d.json", i);
    phd::write_coco_keypoints(dir + name, k.coco, k.bbox, k.score);
    std::snprintf(name, sizeof name, "/images/%06d.png", i);
    char target[64];
    std::snprintf(target, sizeof target, "../sources/%06d.png", i % 48);
    unlink((dir + name).c_str());
    if (symlink(target, (dir + name).c_str()) != 0) std::fprintf(stderr, "  cannot link %s\n", name);
  }
  return dir;
}

}  // namespace

void run_video() {
  const char* env = std::getenv("PHD_BENCH_VIDEO_FRAMES");
  const int frames = env ? std::atoi(env) : 2000;
  if (!nn::file_exists("/usr/bin/time") || !nn::file_exists("phd_fit") || !nn::file_exists("examples/demo")) {
    std::printf("video memory: skipped (needs /usr/bin/time, ./phd_fit and examples/demo)\n");
    return;
  }
  std::fprintf(stderr, "video memory: making a %d-frame 1920x1080 video from the demo ...\n", frames);
  const std::string dir = make_video(frames);
  nn::remove_tree(dir + "/out");  // an older run's (phd_fit replaces only a folder it wrote)
  std::fprintf(stderr, "video memory: ./phd_fit with overlays (1 iteration per frame: memory, not accuracy) ...\n");
  const std::string out =
      run("OMP_NUM_THREADS=2 /usr/bin/time -v ./phd_fit --keypoints " + dir + "/keypoints --camera " + dir + "/camera.json --shape " + dir +
          "/zero_shape.json --frames " + dir + "/images --iterations 1 --out " + dir + "/out 2>&1");
  const size_t at = out.find("Maximum resident set size (kbytes):");
  const size_t wall = out.find("Elapsed (wall clock) time");
  if (at == std::string::npos || out.find("frames fitted") == std::string::npos) {
    std::printf("video memory: phd_fit failed:\n%s\n", out.substr(out.size() > 2000 ? out.size() - 2000 : 0).c_str());
    return;
  }
  std::printf("\n## make bench video: phd_fit on a %d-frame 1920x1080 video with overlays\n\n", frames);
  std::printf("peak resident memory %.0f MB (/usr/bin/time -v, 2 threads); %s\n", std::atof(out.c_str() + at + 36) / 1024,
              wall == std::string::npos ? "" : out.substr(wall, out.find('\n', wall) - wall).c_str());
}

}  // namespace bench
