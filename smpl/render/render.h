// smpl/render/render.h — the project's software renderer: fitted body meshes over video
// frames, contact sheets of poses, turntable renders of body shapes.
//
// Conventions
//   Image    RGB8, row-major, no padding. Pixel (x, y) is column x, row y; y grows down.
//   Pixels   the centre of pixel (x, y) is the continuous point (x, y) (OpenCV's
//            convention): the pixel covers [x - 0.5, x + 0.5) x [y - 0.5, y + 0.5) and
//            an image spans [-0.5, width - 0.5] x [-0.5, height - 0.5]. project(),
//            the rasteriser and the 2D drawing all use this.
//   Camera   OpenCV pinhole: camera coordinates x right, y down, z forward, in metres;
//            u = fx x / z + cx,  v = fy y / z + cy.
//   World    the body model's frame: Y up, metres, the body facing +Z. A View is the
//            rigid world -> camera transform.
//   Meshes   a pixel is covered when its centre is inside a triangle (vertices snapped
//            to 1/256 pixel, top-left rule: triangles that share an edge leave no gap
//            and never both cover a pixel). Triangles crossing the near plane
//            (MeshStyle::near_clip) are clipped there, not dropped. The depth buffer holds
//            camera z in metres (1/z is interpolated, so depth is perspective
//            correct); +inf where nothing was drawn. Shading is Lambert, two-sided
//            (|n.l|), from a directional headlight along the optical axis, plus an
//            ambient term.
// Every drawing function clips to the image: no input (NaN, infinities, huge
// coordinates) writes outside it.
//
// Threads: Canvas::draw_mesh splits the image into bands of rows, each drawn by one
// thread in triangle order, so the result is bit-identical for any thread count.
#pragma once

#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "smpl/camera.h"

namespace render {

struct Color {
  uint8_t r, g, b;
};
inline bool operator==(Color a, Color b) { return a.r == b.r && a.g == b.g && a.b == b.b; }
inline bool operator!=(Color a, Color b) { return !(a == b); }

struct Vec2 {
  double x, y;
};
struct Vec3 {
  double x, y, z;
};

struct Image {
  int width = 0, height = 0;
  std::vector<uint8_t> pixels;  // width * height * 3 bytes: r, g, b

  Image() = default;
  Image(int width, int height, Color fill);  // throws std::invalid_argument on a negative or huge size
  static Image blank(int width, int height, Color fill) { return Image(width, height, fill); }

  // PNG or JPEG (read by stb_image), converted to RGB. Throws nn::IoError naming the
  // file when it cannot be read or decoded, is another format, is larger than 64
  // megapixels, or is too short for the size its header declares (a PNG chunk running
  // past the end, an empty first IDAT chunk, or fewer pixel-data bytes than the pixels
  // need) or has a malformed JPEG
  // structure stb_image 2.27 does not survive (a Huffman table of more than 256 codes, a
  // scan using a table no DHT / DQT defined, a bad frame header); such files are
  // rejected before stb_image allocates or decodes anything. A JPEG's EXIF orientation
  // (a phone's portrait picture stored landscape, tagged "rotate 90") is applied, as
  // OpenCV's imread and image viewers do: the picture as shown.
  static Image load(const std::string& path);
  // The size a PNG or JPEG file declares, after the same checks as load, without decoding
  // its pixels (so that a video's frames can be checked before any is decoded): the size
  // as shown (width and height swapped for an EXIF orientation of 5 to 8). `orientation`,
  // when given: the EXIF orientation (1 to 8; 1 for none, and for every PNG).
  static void info(const std::string& path, int* width, int* height, int* orientation = nullptr);
  // The same from bytes in memory; `name` is used in the messages.
  static Image decode(const std::string& bytes, const std::string& name);
  std::string encode_png() const;  // throws std::runtime_error for an empty image
  // Atomically (nn::write_file_atomic): a reader never sees a half-written file.
  // Throws nn::IoError naming the path.
  void save_png(const std::string& path) const;

  bool empty() const { return width == 0 || height == 0; }
  bool contains(int x, int y) const { return x >= 0 && y >= 0 && x < width && y < height; }
  Color at(int x, int y) const;     // throws std::out_of_range outside the image
  void set(int x, int y, Color c);  // does nothing outside the image
  // Draws c with opacity alpha (clamped to [0, 1]) over the pixel; nothing outside.
  void blend(int x, int y, Color c, float alpha);

  // Copies src with its top-left corner at (x, y); the parts outside are cut off.
  void paste(const Image& src, int x, int y);
  // Mean of factor x factor blocks; a partial block at the right or bottom edge is
  // dropped (width / factor columns). factor >= 1.
  Image downscaled(int factor) const;
  // Area-weighted box filter to new_width columns (up or down); the height keeps the
  // aspect ratio (rounded, at least 1).
  Image resized(int new_width) const;
};

// ---- cameras and views ----------------------------------------------------------

using smpl::Camera;  // smpl/camera.h

// Pixel coordinates of a camera-space point; (NaN, NaN) when z <= 0.
Vec2 project(const Camera& camera, const Vec3& p);

// World -> camera: p_camera = R p_world + t. R is row-major; its rows are the camera's
// x (right), y (down) and z (forward) axes in world coordinates.
struct View {
  double R[9];
  double t[3];
};

Vec3 to_camera(const View& view, const Vec3& world);
inline Vec2 project(const Camera& camera, const View& view, const Vec3& world) { return project(camera, to_camera(view, world)); }

// A camera at `eye` looking at `target`, with `up` appearing up in the image. Throws
// std::invalid_argument when eye == target or up is parallel to the viewing direction.
View look_at(const Vec3& eye, const Vec3& target, const Vec3& up);

// Turntable view of a Y-up world: the camera on a sphere of radius `distance` around
// target, looking at it. Azimuth 0 puts the camera on the +Z side (the front of the
// body), 90 on the +X side; positive elevation is above, looking down. World +Y is up
// in the image; straight above or below (+-90 degrees) the image's up is the horizontal
// direction away from the camera's azimuth (-Z for azimuth 0), so it never degenerates.
View orbit(const Vec3& target, double distance, double azimuth_deg, double elevation_deg);

// A camera of the given size (fx == fy) in which the world points (count x 3 floats,
// seen through `view`) fill the image, keeping a margin of `margin` times the width
// and height on each side. The principal point is shifted to centre the points.
// Non-finite points are ignored. Throws std::invalid_argument when a point is at or
// behind the camera (z <= 1e-6) or no point is finite.
Camera fit_camera(int width, int height, const View& view, const float* points, int count, double margin = 0.05);

// ---- meshes -----------------------------------------------------------------------

// A view of caller-owned arrays.
struct Mesh {
  const float* vertices = nullptr;  // num_vertices x 3, metres
  int num_vertices = 0;
  const int* faces = nullptr;  // num_faces x 3 vertex indices
  int num_faces = 0;
};

struct MeshStyle {
  Color color{200, 200, 200};
  float opacity = 1;        // the mesh's nearest surface is blended once over the image
  float ambient = 0.25f;    // intensity = ambient + (1 - ambient) |n.l|
  bool smooth = true;       // area-weighted vertex normals (Gouraud); false: one normal per face
  double near_clip = 0.01;  // metres; triangles are clipped at z = near_clip (at least 1e-6)
};

struct DrawStats {
  int64_t triangles = 0;  // after near-plane clipping, on screen, with area
  int64_t fragments = 0;  // (pixel, triangle) pairs covered, before the depth test
};

class Canvas {
 public:
  explicit Canvas(Image background);
  Canvas(int width, int height, Color background) : Canvas(Image(width, height, background)) {}

  int width() const { return image_.width; }
  int height() const { return image_.height; }
  Image& image() { return image_; }
  const Image& image() const { return image_; }
  // Camera z in metres of what is drawn at the pixel; +inf where nothing was drawn.
  // Throws std::out_of_range outside the image.
  float depth(int x, int y) const;
  void clear_depth();
  // (Replacing image() by one of another size resets the depth buffer.)

  // Vertices in camera coordinates. The camera's size must be the canvas's. The depth
  // buffer is written whatever the opacity (opacity 0 draws an invisible occluder).
  // Throws std::invalid_argument for a bad camera, a face index out of range or a
  // null array with a non-zero count.
  DrawStats draw_mesh(const Camera& camera, const Mesh& mesh, const MeshStyle& style = {});
  // Vertices in world coordinates, seen through `view`.
  DrawStats draw_mesh(const Camera& camera, const View& view, const Mesh& world_mesh, const MeshStyle& style = {});

 private:
  DrawStats draw(const Camera& camera, const View* view, const Mesh& mesh, const MeshStyle& style);

  Image image_;
  std::vector<float> depth_;
  // For opacity < 1: this draw's shaded colour per pixel, valid where stamp_ == draw_id_.
  std::vector<Color> fragment_;
  std::vector<uint32_t> stamp_;
  uint32_t draw_id_ = 0;
};

// ---- 2D drawing -------------------------------------------------------------------

// Pixels whose centres are within `radius` of centre.
void fill_circle(Image& image, Vec2 centre, double radius, Color color, float opacity = 1);
// Pixels whose centres are within thickness / 2 of the segment (round caps);
// thickness below 1 is drawn as 1.
void draw_line(Image& image, Vec2 a, Vec2 b, double thickness, Color color, float opacity = 1);
// The rectangle [x, x + w) x [y, y + h) in pixels.
void fill_rect(Image& image, int x, int y, int w, int h, Color color, float opacity = 1);

struct KeypointStyle {
  Color color{255, 64, 64};
  double radius = 4;      // of the dots, pixels
  double thickness = 2;   // of the skeleton lines, pixels
  float min_conf = 0.3f;  // points below are not drawn, nor are their edges
};

// Skeleton lines, then dots on top. points: count x 2 floats (pixel coordinates);
// confidence: count values, or null for all confident. A point is skipped when its
// confidence is below min_conf (or NaN) or a coordinate is not finite. Throws
// std::invalid_argument for an edge index out of range.
void draw_keypoints(Image& image, const float* points, const float* confidence, int count, const std::vector<std::pair<int, int>>& edges,
                    const KeypointStyle& style = {});

// stb_easy_font text with its top-left corner at (x, y), each font pixel drawn as a
// scale x scale block (scale < 1 is drawn as 1). Lines break at '\n'; characters
// outside printable ASCII are drawn as '?'.
void draw_text(Image& image, int x, int y, const std::string& text, Color color, int scale = 1);
struct TextSize {
  int width, height;  // pixels: the box draw_text draws into
};
TextSize text_size(const std::string& text, int scale = 1);

// Tiles in row-major order on a grid of cells as large as the largest tile, each tile
// centred in its cell, with `gap` pixels between cells and around the border. An empty
// list gives an empty image. Throws std::invalid_argument when columns < 1 or gap < 0.
Image contact_sheet(const std::vector<Image>& tiles, int columns, Color background, int gap = 0);

}  // namespace render
