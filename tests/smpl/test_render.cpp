// The software renderer: coverage and fill rule, depth, clipping, shading, blending,
// projection and views, PNG round trip, 2D drawing that never leaves the image, text,
// contact sheets, and thread-count independence.
#include <catch2/catch.hpp>

#include <climits>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <limits>

#include <stb_image_write.h>

#ifdef _OPENMP
#include <omp.h>
#endif

#include "nn/io/io.h"
#include "nn/rng.h"
#include "smpl/render/render.h"

using namespace render;

namespace {

struct TestMesh {
  std::vector<float> vertices;
  std::vector<int> faces;
  int add_vertex(double x, double y, double z) {
    vertices.insert(vertices.end(), {float(x), float(y), float(z)});
    return int(vertices.size() / 3) - 1;
  }
  void add_face(int a, int b, int c) { faces.insert(faces.end(), {a, b, c}); }
  Mesh mesh() const { return {vertices.data(), int(vertices.size() / 3), faces.data(), int(faces.size() / 3)}; }
};

// A camera-space point that projects to pixel coordinates (u, v) at depth z.
Vec3 unproject(const Camera& c, double u, double v, double z) { return {(u - c.cx) * z / c.fx, (v - c.cy) * z / c.fy, z}; }

// The quad with screen corners (u0, v0) - (u1, v1) at depth z, as two triangles.
TestMesh screen_quad(const Camera& c, double u0, double v0, double u1, double v1, double z) {
  TestMesh m;
  const Vec3 p[4] = {unproject(c, u0, v0, z), unproject(c, u1, v0, z), unproject(c, u1, v1, z), unproject(c, u0, v1, z)};
  for (const Vec3& q : p) m.add_vertex(q.x, q.y, q.z);
  m.add_face(0, 1, 2);
  m.add_face(0, 2, 3);
  return m;
}

TestMesh sphere(double cx, double cy, double cz, double r, int rings, int segments) {
  TestMesh m;
  const double pi = 3.14159265358979323846;
  for (int i = 0; i <= rings; ++i)
    for (int j = 0; j < segments; ++j) {
      const double th = pi * i / rings, ph = 2 * pi * j / segments;
      m.add_vertex(cx + r * std::sin(th) * std::cos(ph), cy + r * std::cos(th), cz + r * std::sin(th) * std::sin(ph));
    }
  for (int i = 0; i < rings; ++i)
    for (int j = 0; j < segments; ++j) {
      const int a = i * segments + j, b = i * segments + (j + 1) % segments, c = a + segments, d = b + segments;
      if (i > 0) m.add_face(a, b, c);
      if (i < rings - 1) m.add_face(b, d, c);
    }
  return m;
}

int count_not(const Image& im, Color c) {
  int n = 0;
  for (int y = 0; y < im.height; ++y)
    for (int x = 0; x < im.width; ++x) n += im.at(x, y) != c;
  return n;
}

using Pairs = std::vector<std::pair<double, double>>;

const Color kBlack{0, 0, 0};
const Camera kCam{500, 500, 99.7, 80.3, 200, 160};

}  // namespace

TEST_CASE("a square facing the camera covers the expected pixels at full intensity", "[render]") {
  // Side 0.3 m at 2 m with f = 500: 75 pixels, from u = cx - 37.5 = 62.2 to 137.2, so
  // the pixel centres 63 .. 137 (and rows 43 .. 117).
  TestMesh m;
  const double h = 0.15;
  for (const auto& [x, y] : Pairs{{-h, -h}, {h, -h}, {h, h}, {-h, h}}) m.add_vertex(x, y, 2.0);
  m.add_face(0, 1, 2);
  m.add_face(0, 2, 3);
  TestMesh reversed = m;
  reversed.faces = {0, 2, 1, 0, 3, 2};  // two-sided: the back face is lit the same
  for (const TestMesh* mesh : {&m, &reversed})
    for (bool smooth : {true, false}) {
      Canvas cv(200, 160, kBlack);
      MeshStyle st;
      st.color = {200, 120, 40};
      st.smooth = smooth;
      const DrawStats s = cv.draw_mesh(kCam, mesh->mesh(), st);
      CHECK(s.triangles == 2);
      CHECK(s.fragments == 75 * 75);
      CHECK(std::abs(count_not(cv.image(), kBlack) - 75 * 75) <= 2 * 75);  // the analytic area, whatever the fill rule
      CHECK(count_not(cv.image(), kBlack) == 75 * 75);
      for (int y = 43; y <= 117; ++y)
        for (int x = 63; x <= 137; x += 37) REQUIRE(cv.image().at(x, y) == st.color);  // faces the light: full colour
      CHECK(cv.image().at(62, 80) == kBlack);
      CHECK(cv.image().at(138, 80) == kBlack);
      CHECK(cv.depth(100, 80) == Approx(2.0).epsilon(1e-6));
      CHECK(std::isinf(cv.depth(10, 10)));
    }
  // Edges exactly through pixel centres: the top-left rule keeps the left and top
  // ones, so [10, 20) x [30, 40) is exactly 100 pixels.
  Canvas cv(200, 160, kBlack);
  const DrawStats s = cv.draw_mesh(kCam, screen_quad(kCam, 10, 30, 20, 40, 1.5).mesh());
  CHECK(s.fragments == 100);
  CHECK(count_not(cv.image(), kBlack) == 100);
  CHECK(cv.image().at(10, 30) != kBlack);
  CHECK(cv.image().at(19, 39) != kBlack);
  CHECK(cv.image().at(20, 35) == kBlack);
  CHECK(cv.image().at(15, 40) == kBlack);
}

TEST_CASE("the nearer triangle wins whatever the draw order", "[render]") {
  const TestMesh near = screen_quad(kCam, 40, 40, 120, 100, 2.0), far = screen_quad(kCam, 80, 60, 180, 150, 3.0);
  const Color red{220, 0, 0}, green{0, 220, 0};
  for (int order = 0; order < 2; ++order) {
    Canvas cv(200, 160, kBlack);
    MeshStyle a, b;
    a.color = red, b.color = green;
    if (order == 0) {
      cv.draw_mesh(kCam, near.mesh(), a);
      cv.draw_mesh(kCam, far.mesh(), b);
    } else {
      cv.draw_mesh(kCam, far.mesh(), b);
      cv.draw_mesh(kCam, near.mesh(), a);
    }
    INFO("order " << order);
    CHECK(cv.image().at(100, 80) == red);  // in both
    CHECK(cv.image().at(150, 120) == green);
    CHECK(cv.image().at(50, 50) == red);
    CHECK(cv.depth(100, 80) == Approx(2.0).epsilon(1e-6));
    CHECK(cv.depth(150, 120) == Approx(3.0).epsilon(1e-6));
  }
  // Depth is perspective-correct: on the slanted plane z = 2 + x, the ray through
  // pixel u (x = a z with a = (u - cx) / fx) meets it at z = 2 / (1 - a).
  TestMesh slope;
  for (const auto& [x, y] : Pairs{{-0.6, -0.5}, {0.6, -0.5}, {0.6, 0.5}, {-0.6, 0.5}}) slope.add_vertex(x, y, 2 + x);
  slope.add_face(0, 1, 2);
  slope.add_face(0, 2, 3);
  Canvas cv(200, 160, kBlack);
  cv.draw_mesh(kCam, slope.mesh());
  for (int u : {20, 60, 100, 140, 180}) {
    const double a = (u - kCam.cx) / kCam.fx;
    CHECK(cv.depth(u, 80) == Approx(2 / (1 - a)).epsilon(1e-5));
  }
}

TEST_CASE("triangles sharing edges leave no gap and cover no pixel twice", "[render]") {
  // A 12 x 9 grid of cells over [20.3, 180.3) x [15.6, 140.6), cut along alternating
  // diagonals, inner vertices jittered; then the same with every vertex on a pixel
  // centre (every edge through pixel centres, vertices shared by 6 triangles).
  nn::Rng rng(7);
  for (bool on_centres : {false, true}) {
    const double u0 = on_centres ? 20 : 20.3, v0 = on_centres ? 15 : 15.6;
    const int nx = 12, ny = 9;
    const double cw = on_centres ? 13 : 13.3, chh = on_centres ? 14 : 13.9;
    TestMesh m;
    for (int j = 0; j <= ny; ++j)
      for (int i = 0; i <= nx; ++i) {
        double u = u0 + i * cw, v = v0 + j * chh;
        if (!on_centres && i > 0 && i < nx && j > 0 && j < ny)
          u += rng.uniform(-3, 3), v += rng.uniform(-3, 3);  // never folds a triangle over
        const Vec3 p = unproject(kCam, u, v, 2.5);
        m.add_vertex(p.x, p.y, p.z);
      }
    for (int j = 0; j < ny; ++j)
      for (int i = 0; i < nx; ++i) {
        const int a = j * (nx + 1) + i, b = a + 1, c = a + nx + 1, d = c + 1;
        if ((i + j) % 2) {
          m.add_face(a, b, d);
          m.add_face(a, d, c);
        } else {
          m.add_face(a, b, c);
          m.add_face(b, d, c);
        }
      }
    const Color bg{40, 80, 120};
    Canvas cv(200, 160, bg);
    MeshStyle st;
    st.color = {250, 250, 250};
    st.opacity = 0.5f;
    st.smooth = false;
    const DrawStats s = cv.draw_mesh(kCam, m.mesh(), st);
    // Pixel centres in [u0, u0 + nx cw) x [v0, v0 + ny ch).
    const int cols = int(std::ceil(u0 + nx * cw) - std::ceil(u0)), rows = int(std::ceil(v0 + ny * chh) - std::ceil(v0));
    INFO("on pixel centres: " << on_centres);
    CHECK(s.fragments == int64_t(cols) * rows);
    int covered = 0, odd = 0;
    const Color once{145, 165, 185};  // bg + (250 - bg) / 2, rounded
    for (int y = 0; y < 160; ++y)
      for (int x = 0; x < 200; ++x) {
        const Color c = cv.image().at(x, y);
        covered += c != bg;
        odd += c != bg && c != once;
      }
    CHECK(covered == cols * rows);
    CHECK(odd == 0);
  }
}

TEST_CASE("meshes behind the camera draw nothing; meshes crossing it are clipped", "[render]") {
  TestMesh behind = screen_quad(kCam, 10, 10, 190, 150, 1.0);
  for (size_t i = 2; i < behind.vertices.size(); i += 3) behind.vertices[i] = -2;
  Canvas cv(200, 160, kBlack);
  const DrawStats s = cv.draw_mesh(kCam, behind.mesh());
  CHECK(s.fragments == 0);
  CHECK(count_not(cv.image(), kBlack) == 0);
  // A floor 1 m below the camera from 5 m behind it to 20 m ahead: every triangle has a
  // vertex behind the camera, yet the floor shows from its far edge's image row
  // (v = cy + fy / 20 = 105.3) down, and nothing above it.
  // As one quad, then as a 10 x 10 grid whose shared edges cross the near plane and
  // the guard band: the clipped pieces still meet without gaps or overlaps.
  for (int n : {1, 10}) {
    TestMesh floor;
    for (int j = 0; j <= n; ++j)
      for (int i = 0; i <= n; ++i) floor.add_vertex(-30 + 60.0 * i / n, 1, -5 + 25.0 * j / n);
    for (int j = 0; j < n; ++j)
      for (int i = 0; i < n; ++i) {
        const int a = j * (n + 1) + i, b = a + 1, c = a + n + 1, d = c + 1;
        floor.add_face(a, b, d);
        floor.add_face(a, d, c);
      }
    Canvas fc(200, 160, kBlack);
    const DrawStats fs = fc.draw_mesh(kCam, floor.mesh());
    int above = 0, below = 0;
    for (int y = 0; y < 160; ++y)
      for (int x = 0; x < 200; ++x) (y <= 105 ? above : below) += fc.image().at(x, y) != kBlack;
    INFO("grid " << n << " x " << n);
    CHECK(above == 0);
    CHECK(below == 200 * (160 - 106));
    CHECK(fs.fragments == below);
    // y = 1 = z (v - cy) / fy; vertices snapped to 1/256 pixel shift depth by ~2e-5 here.
    CHECK(fc.depth(100, 159) == Approx(kCam.fy / (159 - kCam.cy)).epsilon(1e-4));
  }
}

TEST_CASE("projection lands on the expected pixel", "[render]") {
  const Camera cam{800, 700, 320, 240, 640, 480};
  const Vec2 p = project(cam, {0.25, -0.5, 2});
  CHECK(p.x == Approx(420));
  CHECK(p.y == Approx(65));
  CHECK(std::isnan(project(cam, {0.25, -0.5, 0}).x));
  CHECK(std::isnan(project(cam, {0.25, -0.5, -1}).y));
  // A tiny triangle around that point covers exactly its pixel (centres at integers).
  TestMesh m;
  for (const auto& [du, dv] : Pairs{{-0.4, -0.4}, {0.45, -0.4}, {-0.4, 0.45}}) {
    const Vec3 q = unproject(cam, p.x + du, p.y + dv, 2);
    m.add_vertex(q.x, q.y, q.z);
  }
  m.add_face(0, 1, 2);
  Canvas cv(640, 480, kBlack);
  CHECK(cv.draw_mesh(cam, m.mesh()).fragments == 1);
  CHECK(cv.image().at(420, 65) != kBlack);
}

TEST_CASE("a closed mesh blends its nearest surface once", "[render]") {
  // A cube in front of the camera: with opacity 0.5 its front face shows bg/2 + colour/2,
  // not a second blend of the back face.
  TestMesh cube;
  for (int i = 0; i < 8; ++i) cube.add_vertex(i & 1 ? 0.2 : -0.2, i & 2 ? 0.2 : -0.2, i & 4 ? 2.4 : 2.0);
  const int q[6][4] = {{0, 1, 3, 2}, {4, 6, 7, 5}, {0, 4, 5, 1}, {2, 3, 7, 6}, {0, 2, 6, 4}, {1, 5, 7, 3}};
  for (const auto& f : q) cube.add_face(f[0], f[1], f[2]), cube.add_face(f[0], f[2], f[3]);
  const Color bg{100, 100, 100};
  Canvas cv(200, 160, bg);
  MeshStyle st;
  st.color = {200, 0, 50};
  st.opacity = 0.5f;
  st.smooth = false;
  cv.draw_mesh(kCam, cube.mesh(), st);
  CHECK(cv.image().at(100, 80) == Color{150, 50, 75});
  CHECK(cv.depth(100, 80) == Approx(2.0).epsilon(1e-6));
  // Opacity 0 only writes depth: an invisible occluder.
  Canvas oc(200, 160, bg);
  st.opacity = 0;
  oc.draw_mesh(kCam, cube.mesh(), st);
  CHECK(count_not(oc.image(), bg) == 0);
  CHECK(oc.depth(100, 80) == Approx(2.0).epsilon(1e-6));
  // Smooth shading of a sphere: full colour at the centre, darker at the silhouette.
  Canvas sc(200, 160, kBlack);
  MeshStyle ss;
  ss.color = {0, 200, 0};
  const Camera centred{500, 500, 99.5, 79.5, 200, 160};
  sc.draw_mesh(centred, sphere(0, 0, 3, 0.5, 24, 32).mesh(), ss);
  CHECK(sc.image().at(99, 79).g >= 198);
  // 80 pixels right of the centre the ray meets the sphere where the normal is 62.4
  // degrees from the optical axis: 200 (0.25 + 0.75 cos 62.4) = 119.5.
  CHECK(std::abs(sc.image().at(99 + 80, 79).g - 119.5) < 6);
}

TEST_CASE("world meshes through a view, look_at and orbit", "[render]") {
  const Camera cam{600, 600, 159.5, 119.5, 320, 240};
  const Vec3 target{0.1, 0.9, -0.2};
  for (double az : {0.0, 37.0, 90.0, 180.0, 300.0})
    for (double el : {-30.0, 0.0, 25.0, 90.0}) {
      INFO("azimuth " << az << " elevation " << el);
      const View v = orbit(target, 3.0, az, el);
      const Vec2 c = project(cam, v, target);
      CHECK(c.x == Approx(159.5));
      CHECK(c.y == Approx(119.5));
      CHECK(to_camera(v, target).z == Approx(3.0));
      // R is a rotation.
      for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j) {
          double d = 0;
          for (int k = 0; k < 3; ++k) d += v.R[3 * i + k] * v.R[3 * j + k];
          CHECK(d == Approx(i == j ? 1.0 : 0.0).margin(1e-12));
        }
      if (el < 90) {
        const Vec2 up = project(cam, v, {target.x, target.y + 0.1, target.z});
        CHECK(up.y < c.y - 10);
        CHECK(up.x == Approx(c.x).margin(1e-9));
      }
    }
  // Azimuth 0 looks at the front (+Z) with +X on the image's right; 90 looks from +X
  // with +Z on the left.
  const Vec2 c = project(cam, orbit(target, 3, 0, 0), target);
  CHECK(project(cam, orbit(target, 3, 0, 0), {target.x + 0.1, target.y, target.z}).x > c.x + 10);
  CHECK(to_camera(orbit(target, 3, 0, 0), {target.x, target.y, target.z + 1}).z == Approx(2.0));
  CHECK(project(cam, orbit(target, 3, 90, 0), {target.x, target.y, target.z + 0.1}).x < c.x - 10);
  CHECK(to_camera(orbit(target, 3, 90, 0), {target.x + 1, target.y, target.z}).z == Approx(2.0));
  const View la = look_at({1, 2, 3}, {1, 2, 0}, {0, 1, 0});
  CHECK(project(cam, la, {1, 2.5, 0}).y < 119.5);
  CHECK_THROWS_AS(look_at({0, 0, 0}, {0, 1, 0}, {0, 1, 0}), std::invalid_argument);
  CHECK_THROWS_AS(look_at({0, 0, 0}, {0, 0, 0}, {0, 1, 0}), std::invalid_argument);

  // fit_camera: the points fill the image up to the margin, centred.
  const std::vector<float> box = {-0.3f, 0.0f, -0.1f, 0.3f, 1.8f, 0.1f, 0.0f, 0.9f, 0.0f, 0.2f, 0.2f, 0.05f};
  const View front = orbit({0, 0.9, 0}, 4, 0, 0);
  const Camera fit = fit_camera(300, 400, front, box.data(), 4, 0.1);
  double umin = 1e9, umax = -1e9, vmin = 1e9, vmax = -1e9;
  for (int i = 0; i < 4; ++i) {
    const Vec2 p = project(fit, front, {box[3 * i], box[3 * i + 1], box[3 * i + 2]});
    umin = std::min(umin, p.x), umax = std::max(umax, p.x), vmin = std::min(vmin, p.y), vmax = std::max(vmax, p.y);
  }
  CHECK(umin >= 30 - 0.5 - 1e-6);
  CHECK(umax <= 270 - 0.5 + 1e-6);
  CHECK(vmin == Approx(40 - 0.5));  // the tall axis touches the margin
  CHECK(vmax == Approx(360 - 0.5));
  CHECK((umin + umax) / 2 == Approx(149.5));
  const float behind[] = {0, 0.9f, 5};
  CHECK_THROWS_AS(fit_camera(300, 400, front, behind, 1), std::invalid_argument);

  // The world variant draws what the camera-space variant draws.
  const TestMesh ball = sphere(0, 0.9, 0, 0.4, 10, 14);
  Canvas a(320, 240, kBlack), b(320, 240, kBlack);
  a.draw_mesh(cam, front, ball.mesh());
  TestMesh moved = ball;
  for (size_t i = 0; i < moved.vertices.size(); i += 3) {
    const Vec3 p = to_camera(front, {ball.vertices[i], ball.vertices[i + 1], ball.vertices[i + 2]});
    moved.vertices[i] = float(p.x), moved.vertices[i + 1] = float(p.y), moved.vertices[i + 2] = float(p.z);
  }
  b.draw_mesh(cam, moved.mesh());
  int differ = 0;
  for (size_t i = 0; i < a.image().pixels.size(); ++i) differ += a.image().pixels[i] != b.image().pixels[i];
  CHECK(count_not(a.image(), kBlack) > 1000);
  CHECK(differ < 40);  // only float rounding of the moved copy
}

TEST_CASE("bad mesh input is an error, not a crash", "[render]") {
  Canvas cv(200, 160, kBlack);
  TestMesh m = screen_quad(kCam, 10, 10, 50, 50, 2);
  m.faces[4] = 7;
  CHECK_THROWS_WITH(cv.draw_mesh(kCam, m.mesh()), Catch::Contains("face 1 has vertex index 7, the mesh has 4 vertices"));
  Camera wrong = kCam;
  wrong.width = 100;
  CHECK_THROWS_WITH(cv.draw_mesh(wrong, screen_quad(kCam, 10, 10, 50, 50, 2).mesh()), Catch::Contains("camera is 100x160"));
  // Non-finite and huge vertices are skipped or clipped, never written outside.
  TestMesh wild;
  const double inf = std::numeric_limits<double>::infinity();
  for (const Vec3& p : std::vector<Vec3>{{0, 0, 2},
                                         {1e30, 0, 2},
                                         {0, 1e30, 1e-30},
                                         {std::nan(""), 0, 2},
                                         {-1e30, -1e30, 3},
                                         {inf, 0, 1},
                                         {0.1, 0.1, 1e30},
                                         {-3e38, 3e38, -3e38}})
    wild.add_vertex(p.x, p.y, p.z);
  for (int a = 0; a < 8; ++a)
    for (int b = 0; b < 8; ++b)
      for (int c = 0; c < 8; ++c)
        if (a != b && b != c && a != c) wild.add_face(a, b, c);
  const DrawStats s = cv.draw_mesh(kCam, wild.mesh());
  CHECK(s.fragments <= int64_t(200) * 160 * s.triangles);
  CHECK(cv.draw_mesh(kCam, Mesh{}).triangles == 0);
  CHECK_THROWS_AS(cv.depth(200, 0), std::out_of_range);
  CHECK_THROWS_AS(cv.depth(0, -1), std::out_of_range);
}

TEST_CASE("PNG save and load round-trip; errors name the file", "[render][io]") {
  Image im(37, 23, kBlack);
  nn::Rng rng(3);
  for (uint8_t& b : im.pixels) b = uint8_t(rng.below(256));
  const std::string path = "build/test_render_roundtrip.png";
  im.save_png(path);
  const Image back = Image::load(path);
  CHECK(back.width == 37);
  CHECK(back.height == 23);
  CHECK(back.pixels == im.pixels);
  std::remove(path.c_str());
  CHECK(Image::decode(im.encode_png(), "mem").pixels == im.pixels);
  const std::string missing_dir = "build/no-such-folder-for-render/x.png";
  CHECK_THROWS_AS(im.save_png(missing_dir), nn::IoError);
  CHECK_THROWS_WITH(im.save_png(missing_dir), Catch::Contains(missing_dir));
  CHECK_THROWS_WITH(Image::load("build/no-such-image.png"), Catch::Contains("build/no-such-image.png"));
  CHECK_THROWS_WITH(Image::decode("not an image", "junk.png"), Catch::StartsWith("junk.png: cannot decode image"));
  CHECK_THROWS_AS(Image().save_png("build/empty.png"), nn::IoError);
}

// Frames damaged as copies damage them: each a message naming the file and what is wrong,
// in printable text (stb's own was empty for a file cut before IEND, and held the raw
// bytes of a chunk type with a flipped bit, which stb knows no chunk of).
TEST_CASE("a damaged PNG is refused with a message that says how", "[render][io]") {
  Image im(16, 16, kBlack);
  const std::string png = im.encode_png();
  const size_t iend = png.rfind("IEND") - 4;
  std::string flipped = png;
  flipped[40] = char(uint8_t(flipped[40]) ^ 0xFF);  // IDAT -> IDA\xAB
  const std::pair<std::string, const char*> rows[] = {
      {"", "x.png: cannot decode image: the file is empty (0 bytes)"},
      {png.substr(0, 33), "x.png: corrupt PNG: the file ends at byte 33 without an IEND chunk (truncated?)"},
      {png.substr(0, iend), "without an IEND chunk (truncated?)"},
      {flipped, "x.png: cannot decode image: IDA? PNG chunk not known"},
  };
  for (const auto& [bytes, says] : rows) {
    INFO(says);
    CHECK_THROWS_WITH(Image::decode(bytes, "x.png"), Catch::Contains(says));
  }
}

namespace {

// A JPEG of 32 x 16 pixels in four 16 x 8 blocks (red, green above; blue, white below),
// with an EXIF APP1 segment of the given orientation (0: none) and byte order.
std::string jpeg_with_orientation(int orientation, bool little_endian) {
  Image im(32, 16, kBlack);
  const Color c[4] = {{255, 0, 0}, {0, 255, 0}, {0, 0, 255}, {255, 255, 255}};
  for (int y = 0; y < 16; ++y)
    for (int x = 0; x < 32; ++x) std::memcpy(&im.pixels[size_t(3 * (32 * y + x))], &c[(y >= 8) * 2 + (x >= 16)], 3);
  std::string jpeg;
  stbi_write_jpg_to_func(
      [](void* ctx, void* data, int size) { static_cast<std::string*>(ctx)->append(static_cast<char*>(data), size_t(size)); }, &jpeg, 32,
      16, 3, im.pixels.data(), 95);
  if (orientation == 0) return jpeg;
  auto u16 = [&](unsigned v) {
    return little_endian ? std::string{char(v & 255), char(v >> 8)} : std::string{char(v >> 8), char(v & 255)};
  };
  auto u32 = [&](unsigned v) { return little_endian ? u16(v & 0xFFFF) + u16(v >> 16) : u16(v >> 16) + u16(v & 0xFFFF); };
  // TIFF header, IFD0 of two entries (an ImageWidth first, then the Orientation), no next IFD.
  const std::string tiff = std::string(little_endian ? "II" : "MM") + u16(42) + u32(8) + u16(2) + u16(0x0100) + u16(3) + u32(1) + u16(32) +
                           u16(0) + u16(0x0112) + u16(3) + u32(1) + u16(unsigned(orientation)) + u16(0) + u32(0);
  const std::string body = std::string("Exif\0\0", 6) + tiff;
  const size_t length = body.size() + 2;
  const std::string app1 = std::string("\xFF\xE1", 2) + char(length >> 8) + char(length & 255) + body;
  return jpeg.substr(0, 2) + app1 + jpeg.substr(2);
}

}  // namespace

TEST_CASE("a JPEG's EXIF orientation is applied: the picture as shown, as OpenCV reads it", "[render][io]") {
  // The colours at the shown picture's corners (top left, top right, bottom left, bottom
  // right) per orientation: R(ed), G(reen), B(lue), W(hite); stored: R G / B W.
  const char* corners[9] = {"RGBW", "RGBW", "GRWB", "WBGR", "BWRG", "RBGW", "BRWG", "WGBR", "GWRB"};
  auto name = [](const Image& im, int x, int y) {
    const uint8_t* p = &im.pixels[size_t(3 * (im.width * y + x))];
    return p[0] > 128 && p[1] > 128 ? 'W' : p[0] > 128 ? 'R' : p[1] > 128 ? 'G' : 'B';
  };
  for (int o = 0; o <= 8; ++o)
    for (bool le : {true, false}) {
      INFO("orientation " << o << (le ? " II" : " MM"));
      const std::string bytes = jpeg_with_orientation(o, le);
      const Image im = Image::decode(bytes, "mem.jpg");
      const bool turned = o >= 5;
      CHECK(im.width == (turned ? 16 : 32));
      CHECK(im.height == (turned ? 32 : 16));
      const int r = im.width - 3, b = im.height - 3;
      const std::string seen = {name(im, 2, 2), name(im, r, 2), name(im, 2, b), name(im, r, b)};
      CHECK(seen == corners[o]);
      const std::string path = "build/test_render_orientation.jpg";
      nn::write_file_atomic(path, bytes);
      int w = 0, h = 0, orientation = -1;
      Image::info(path, &w, &h, &orientation);
      CHECK(w == im.width);
      CHECK(h == im.height);
      CHECK(orientation == (o == 0 ? 1 : o));
      std::remove(path.c_str());
    }
  // A broken EXIF segment (cut short, an IFD offset past its end, an orientation of 9) is no
  // orientation, never a crash.
  const std::string good = jpeg_with_orientation(6, true);
  std::string past = good;
  past[2 + 4 + 6 + 4] = char(0x7F);  // IFD0 offset 0x7F: past the segment
  std::string nine = good;
  nine[2 + 4 + 6 + 8 + 2 + 12 + 8] = 9;
  for (const std::string& bytes : {past, nine}) {
    const Image im = Image::decode(bytes, "mem.jpg");
    CHECK(im.width == 32);
    CHECK(im.height == 16);
  }
  CHECK_THROWS_AS(Image::decode(good.substr(0, 30), "cut.jpg"), nn::IoError);
}

TEST_CASE("image paste, downscale, resize and contact sheet", "[render]") {
  Image a(4, 4, kBlack);
  for (int y = 0; y < 4; ++y)
    for (int x = 0; x < 4; ++x) a.set(x, y, Color{uint8_t(x * 60), uint8_t(y * 60), uint8_t((x + y) % 2 ? 255 : 0)});
  const Image d = a.downscaled(2);
  CHECK(d.width == 2);
  CHECK(d.at(0, 0) == Color{30, 30, 128});  // (0 + 60) / 2, (0 + 255 + 255 + 0) / 4 rounded
  CHECK(d.at(1, 1) == Color{150, 150, 128});
  CHECK(a.resized(2).pixels == d.pixels);
  CHECK(a.downscaled(3).width == 1);
  CHECK_THROWS_AS(a.downscaled(0), std::invalid_argument);
  const Image flat = Image(10, 6, Color{7, 99, 201}).resized(23);
  CHECK(flat.width == 23);
  CHECK(flat.height == 14);
  CHECK(count_not(flat, Color{7, 99, 201}) == 0);

  Image big(6, 5, Color{1, 1, 1});
  big.paste(a, -2, 3);  // only the top-right 2 x 2 of a lands, at (0, 3)
  CHECK(big.at(0, 3) == a.at(2, 0));
  CHECK(big.at(1, 4) == a.at(3, 1));
  CHECK(big.at(2, 3) == Color{1, 1, 1});
  big.paste(a, 100, -100);
  big.paste(a, INT_MIN, INT_MAX);
  CHECK(count_not(big, Color{1, 1, 1}) == 4);

  const Color bg{9, 9, 9};
  const std::vector<Image> tiles = {Image(10, 8, Color{255, 0, 0}), Image(6, 4, Color{0, 255, 0}), Image(10, 8, Color{0, 0, 255})};
  const Image sheet = contact_sheet(tiles, 2, bg, 3);
  CHECK(sheet.width == 2 * 10 + 3 * 3);
  CHECK(sheet.height == 2 * 8 + 3 * 3);
  CHECK(sheet.at(3, 3) == Color{255, 0, 0});
  CHECK(sheet.at(16 + 2 + 2, 3 + 2) == Color{0, 255, 0});  // the small tile is centred in its cell
  CHECK(sheet.at(16, 3) == bg);
  CHECK(sheet.at(3, 14) == Color{0, 0, 255});
  CHECK(sheet.at(13, 14) == bg);
  CHECK(contact_sheet({}, 3, bg).empty());
}

TEST_CASE("lines, circles and keypoints stay inside the image", "[render]") {
  // (Out-of-range writes would trip ASan in the DEBUG=1 run.)
  const double inf = std::numeric_limits<double>::infinity(), nan = std::nan("");
  Image im(50, 40, kBlack);
  const Color w{255, 255, 255};
  draw_line(im, {-1e9, 20}, {1e9, 20}, 1, w);  // row 20 only
  int row20 = 0;
  for (int x = 0; x < 50; ++x) row20 += im.at(x, 20) == w;
  CHECK(row20 == 50);
  CHECK(count_not(im, kBlack) == 50);
  const Vec2 wild[] = {{nan, 3},        {3, nan},     {inf, 0}, {-inf, -inf}, {1e300, -1e300},
                       {-1e300, 1e300}, {1e18, 1e18}, {-5, -5}, {25, 20},     {1.7e308, -1.7e308}};
  for (const Vec2& a : wild)
    for (const Vec2& b : wild) {
      draw_line(im, a, b, 3, w, 0.5f);
      draw_line(im, a, b, 1e6, w);
      draw_line(im, a, b, nan, w);
    }
  for (const Vec2& a : wild)
    for (double r : {0.0, 3.0, 1e12, 1e300, inf, nan, -1.0}) fill_circle(im, a, r, w);
  fill_rect(im, INT_MIN, INT_MIN, INT_MAX, INT_MAX, w);
  fill_rect(im, INT_MAX, INT_MAX, INT_MAX, INT_MAX, w);
  fill_rect(im, 40, 30, -5, 100, w);

  // A disc of radius 1e12 whose edge passes x = 5 on row 20.
  Image disc(50, 40, kBlack);
  fill_circle(disc, {-1e12, 20}, 1e12 + 5, w);
  CHECK(disc.at(5, 20) == w);
  CHECK(disc.at(6, 20) == kBlack);
  // A thick diagonal: pixels near the segment drawn, far ones not.
  Image diag(50, 40, kBlack);
  draw_line(diag, {5, 5}, {45, 35}, 4, w);
  CHECK(diag.at(25, 20) == w);
  CHECK(diag.at(26, 19) == w);
  CHECK(diag.at(25, 26) == kBlack);
  CHECK(diag.at(1, 1) == kBlack);

  // Keypoints: low-confidence, NaN-confidence and non-finite points are skipped with
  // their edges.
  const float pts[] = {10, 10, 40, 10, 40, 30, std::nanf(""), 5, 10, 30, -1e30f, 1e30f};
  const float conf[] = {0.9f, 0.9f, 0.1f, 0.9f, std::nanf(""), 1.0f};
  Image kp(50, 40, kBlack);
  KeypointStyle ks;
  ks.color = w;
  ks.radius = 2;
  ks.thickness = 1;
  ks.min_conf = 0.5f;
  draw_keypoints(kp, pts, conf, 6, {{0, 1}, {1, 2}, {2, 4}, {0, 3}, {0, 5}, {4, 0}}, ks);
  CHECK(kp.at(10, 10) == w);
  CHECK(kp.at(25, 10) == w);       // the edge 0-1
  CHECK(kp.at(40, 30) == kBlack);  // point 2: confidence 0.1
  CHECK(kp.at(40, 20) == kBlack);  // its edge
  CHECK(kp.at(10, 30) == kBlack);  // point 4: NaN confidence
  CHECK(kp.at(10, 20) == kBlack);
  CHECK(count_not(kp, kBlack) < 80);
  draw_keypoints(kp, pts, nullptr, 6, {}, ks);  // no confidences: all finite points drawn
  CHECK(kp.at(40, 30) == w);
  CHECK_THROWS_WITH(draw_keypoints(kp, pts, conf, 6, {{0, 6}}, ks), Catch::Contains("edge 0 (0, 6) is out of range"));
}

TEST_CASE("text draws inside its box", "[render]") {
  const Color w{255, 255, 255};
  std::string all;
  for (int c = 32; c < 127; ++c) all.push_back(char(c));
  for (const std::string& text : {std::string("Hello, 123"), all, std::string("two\nlines\xc3\xa9\x01")})
    for (int scale : {1, 3}) {
      INFO(text << " at scale " << scale);
      Image im(900, 120, kBlack);
      draw_text(im, 5, 7, text, w, scale);
      const TextSize box = text_size(text, scale);
      int inside = 0, outside = 0;
      for (int y = 0; y < im.height; ++y)
        for (int x = 0; x < im.width; ++x) {
          if (im.at(x, y) == kBlack) continue;
          (x >= 5 && x < 5 + box.width && y >= 7 && y < 7 + box.height ? inside : outside) += 1;
        }
      CHECK(inside > 10 * scale * scale);
      CHECK(outside == 0);
    }
  CHECK(text_size("ab\nc", 2).height == 2 * 24);
  Image im(50, 20, kBlack);
  draw_text(im, INT_MAX - 3, INT_MIN + 2, "far away", w, 1000);
  draw_text(im, -30, 5, "clipped on the left", w, 2);
  CHECK(count_not(im, kBlack) > 0);
}

TEST_CASE("rendering is bit-identical for 1 and 2 threads", "[render]") {
  const TestMesh a = sphere(0.1, 0.0, 3.0, 0.6, 30, 40), b = sphere(-0.3, 0.2, 2.8, 0.4, 20, 30);
  const Camera cam{400, 400, 159.5, 119.5, 320, 240};
  auto render_both = [&]() {
    Canvas cv(320, 240, Color{30, 30, 30});
    MeshStyle sa, sb;
    sa.color = {200, 150, 100};
    sb.color = {50, 100, 250};
    sb.opacity = 0.6f;
    cv.draw_mesh(cam, a.mesh(), sa);
    cv.draw_mesh(cam, b.mesh(), sb);
    std::vector<float> depth;
    for (int y = 0; y < 240; ++y)
      for (int x = 0; x < 320; ++x) depth.push_back(cv.depth(x, y));
    return std::make_pair(cv.image().pixels, depth);
  };
#ifdef _OPENMP
  const int saved = omp_get_max_threads();
  omp_set_num_threads(1);
#endif
  const auto one = render_both();
#ifdef _OPENMP
  omp_set_num_threads(2);
#endif
  const auto two = render_both();
#ifdef _OPENMP
  omp_set_num_threads(saved);
#endif
  CHECK(one.first == two.first);
  CHECK(std::memcmp(one.second.data(), two.second.data(), one.second.size() * sizeof(float)) == 0);
  Image im;
  im.width = 320, im.height = 240, im.pixels = one.first;
  CHECK(count_not(im, Color{30, 30, 30}) > 20000);
}
