#include "smpl/render/render.h"

#include <algorithm>
#include <climits>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <stdexcept>

#include <stb_easy_font.h>
#include <stb_image.h>
#include <stb_image_write.h>

#include "nn/io/io.h"
#include "nn/parallel.h"

namespace render {

namespace {

constexpr size_t kMaxPixels = size_t(1) << 30;
// The largest image Image::decode reads: 64 megapixels (an 8K UHD video frame is 33).
constexpr uint64_t kMaxDecodedPixels = 64000000;
constexpr double kPi = 3.14159265358979323846;

std::string size_str(int w, int h) { return std::to_string(w) + "x" + std::to_string(h); }

size_t checked_pixel_count(int w, int h, const char* who) {
  if (w < 0 || h < 0) throw std::invalid_argument(std::string(who) + ": negative image size " + size_str(w, h));
  if (w > 0 && size_t(h) > kMaxPixels / size_t(w))
    throw std::invalid_argument(std::string(who) + ": image size " + size_str(w, h) + " is too large (at most " +
                                std::to_string(kMaxPixels) + " pixels)");
  return size_t(w) * size_t(h);
}

bool finite(double x) { return std::isfinite(x); }

float clamp01(float a) { return a > 0 ? (a < 1 ? a : 1.0f) : 0.0f; }  // NaN -> 0

uint8_t mix(uint8_t dst, uint8_t src, float a) { return uint8_t(float(dst) + (float(src) - float(dst)) * a + 0.5f); }

// Blends colour over pixels [x0, x1] of row y; the caller has clipped the range.
void blend_span(Image& im, int y, int x0, int x1, Color c, float a) {
  uint8_t* p = im.pixels.data() + (size_t(y) * size_t(im.width) + size_t(x0)) * 3;
  if (a >= 1) {
    for (int x = x0; x <= x1; ++x, p += 3) p[0] = c.r, p[1] = c.g, p[2] = c.b;
  } else {
    for (int x = x0; x <= x1; ++x, p += 3) p[0] = mix(p[0], c.r, a), p[1] = mix(p[1], c.g, a), p[2] = mix(p[2], c.b, a);
  }
}

// The rectangle [x0, x1) x [y0, y1), in 64 bits so that no sum overflows.
void fill_rect64(Image& im, int64_t x0, int64_t y0, int64_t x1, int64_t y1, Color c, float a) {
  x0 = std::max<int64_t>(x0, 0);
  y0 = std::max<int64_t>(y0, 0);
  x1 = std::min<int64_t>(x1, im.width);
  y1 = std::min<int64_t>(y1, im.height);
  for (int64_t y = y0; y < y1; ++y)
    if (x0 < x1) blend_span(im, int(y), int(x0), int(x1 - 1), c, a);
}

// Pixels [ceil(lo), floor(hi)] of row y, clipped to the image.
void blend_interval(Image& im, int y, double lo, double hi, Color c, float a) {
  if (!(lo <= hi)) return;
  const double x0 = std::max(0.0, std::ceil(lo)), x1 = std::min(double(im.width - 1), std::floor(hi));
  if (x0 <= x1) blend_span(im, y, int(x0), int(x1), c, a);
}

// Output rows (or columns) of an area-weighted box filter from n_src to n_dst samples:
// for each output sample, the first source sample and the weights (summing to 1).
struct BoxTaps {
  int first;
  std::vector<float> weights;
};

std::vector<BoxTaps> box_taps(int n_src, int n_dst) {
  std::vector<BoxTaps> taps(static_cast<size_t>(n_dst));
  const double scale = double(n_src) / n_dst;
  for (int i = 0; i < n_dst; ++i) {
    const double a = i * scale, b = std::min(double(n_src), (i + 1) * scale);
    const int j0 = std::min(n_src - 1, int(std::floor(a)));
    const int j1 = std::max(j0, std::min(n_src - 1, int(std::ceil(b)) - 1));
    taps[size_t(i)].first = j0;
    for (int j = j0; j <= j1; ++j) {
      const double overlap = std::min(b, j + 1.0) - std::max(a, double(j));
      taps[size_t(i)].weights.push_back(float(std::max(0.0, overlap) / (b - a)));
    }
  }
  return taps;
}

void append_bytes(void* context, void* data, int size) {
  static_cast<std::string*>(context)->append(static_cast<const char*>(data), size_t(size));
}

Vec3 sub(Vec3 a, Vec3 b) { return {a.x - b.x, a.y - b.y, a.z - b.z}; }
Vec3 cross(Vec3 a, Vec3 b) { return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x}; }
double norm(Vec3 a) { return std::sqrt(a.x * a.x + a.y * a.y + a.z * a.z); }
Vec3 scaled(Vec3 a, double s) { return {a.x * s, a.y * s, a.z * s}; }

}  // namespace

// ---- Image ------------------------------------------------------------------------

Image::Image(int w, int h, Color fill) : width(w), height(h) {
  const size_t n = checked_pixel_count(w, h, "render::Image");
  pixels.resize(n * 3);
  for (size_t i = 0; i < n; ++i) pixels[3 * i] = fill.r, pixels[3 * i + 1] = fill.g, pixels[3 * i + 2] = fill.b;
}

Image Image::load(const std::string& path) { return decode(nn::read_file(path), path); }

namespace {

uint32_t be32(const std::string& s, size_t at) {
  const auto b = [&](size_t i) { return uint32_t(uint8_t(s[at + i])); };
  return b(0) << 24 | b(1) << 16 | b(2) << 8 | b(3);
}

std::string chunk_name(const std::string& s, size_t at) {
  std::string t = s.substr(at, 4);
  for (char& c : t)
    if (c < 33 || c > 126) c = '?';
  return t;
}

bool is_png(const std::string& s) { return s.size() >= 8 && s.compare(0, 8, "\x89PNG\r\n\x1a\n") == 0; }

// SOI (FF D8), after any FF fill bytes, as stb_image reads it.
bool is_jpeg(const std::string& s) {
  size_t i = 0;
  if (s.empty() || uint8_t(s[0]) != 0xFF) return false;
  while (i < s.size() && uint8_t(s[i]) == 0xFF) ++i;
  return i < s.size() && uint8_t(s[i]) == 0xD8;
}

// stb_image (v2.27) trusts a PNG's chunk lengths: an IDAT chunk declaring ~1.6 GB makes
// it allocate that much before it finds the data missing, and a header declaring a
// large image with a few bytes of pixel data makes it allocate the whole inflated size
// up front. Both are rejected here, before stb sees the file: every chunk up to IEND
// must lie within the file, and the IDAT data must be able to inflate to the declared
// pixels (deflate expands at most 1032:1). So is a file that ends before IEND (cut short:
// stb fails on it, with no message).
void check_png_chunks(const std::string& s, const std::string& name) {
  uint64_t idat = 0;
  double raw_bytes = 0;  // at least this many bytes of scanlines (from IHDR)
  size_t at = 8;
  for (; at + 8 <= s.size();) {
    const uint64_t length = be32(s, at);
    const std::string type = chunk_name(s, at + 4);
    const uint64_t left = s.size() - at - 8;
    if (length > left)
      throw nn::IoError(name + ": corrupt PNG: chunk " + type + " at byte " + std::to_string(at) + " declares " + std::to_string(length) +
                        " bytes, but only " + std::to_string(left) + " follow");
    if (type == "IHDR" && length >= 13) {
      static const int kChannels[7] = {1, 0, 3, 1, 2, 0, 4};  // by colour type
      const uint8_t depth = uint8_t(s[at + 16]), colour = uint8_t(s[at + 17]);
      const int channels = colour < 7 ? kChannels[colour] : 0;
      raw_bytes = double(be32(s, at + 8)) * double(be32(s, at + 12)) * depth * channels / 8;
    }
    // stb copies an IDAT chunk into its buffer with memcpy, which for an empty first chunk
    // is still a null pointer (harmless, but undefined behaviour: UBSan stops there).
    if (type == "IDAT" && length == 0 && idat == 0)
      throw nn::IoError(name + ": corrupt PNG: empty IDAT chunk at byte " + std::to_string(at) + " before any pixel data");
    if (type == "IDAT") idat += length;
    if (type == "IEND") break;
    at += 12 + size_t(length);
  }
  if (idat > 0 && raw_bytes > 1032.0 * double(idat) + 1032) {
    char declared[32];  // up to 2^74: more than 64 bits
    std::snprintf(declared, sizeof declared, "%.0f", raw_bytes);
    throw nn::IoError(name + ": corrupt PNG: " + std::to_string(idat) + " bytes of compressed pixel data cannot hold the " + declared +
                      " bytes of pixels the header declares");
  }
  if (at + 8 > s.size())
    throw nn::IoError(name + ": corrupt PNG: the file ends at byte " + std::to_string(s.size()) + " without an IEND chunk (truncated?)");
}

// stb_image (v2.27) is not safe on every malformed JPEG, so its input is checked first
// (docs/robustness.md). It writes past its 257-entry code-size table when a Huffman table
// (DHT) declares more than 256 codes (a 9-byte file does it; fixed upstream in 2.28), and
// it decodes a scan with whatever Huffman or quantisation table its uninitialised state
// holds when no DHT / DQT defined the one the scan names (an index of -124 into that
// table). JpegCheck walks the markers as stb does, up to EOI or wherever stb would stop
// with an error of its own, and rejects: more than 256 codes or more codes of a length
// than fit (stb's "bad code lengths"), a frame (SOF) of zero size, an unsupported
// component count or a bad sampling factor, and a scan (SOS) naming a component the frame
// lacks or a table not defined before it. Entropy-coded data is skipped to the next
// marker stb can act on: 0xFF followed by anything but 0x00 (a stuffed byte) or a
// restart marker.
class JpegCheck {
 public:
  JpegCheck(const std::string& s, const std::string& name) : s_(s), name_(name) {}

  void run() {
    size_t i = 0;
    while (byte(i) == 0xFF) ++i;
    ++i;  // SOI
    while (i < s_.size()) {
      if (byte(i) != 0xFF) {
        if (frame_) return;  // stb: "expected marker"
        ++i;                 // before SOF stb skips padding between segments
        continue;
      }
      while (byte(i) == 0xFF) ++i;
      const unsigned m = byte(i++);
      const size_t length = be16(i);
      if (m == 0xC4) {
        if (!huffman(i, length)) return;
        i += length;
      } else if (m == 0xDB) {
        if (length < 2 || !quantisation(i, length)) return;
        i += length;
      } else if (!frame_ && (m == 0xC0 || m == 0xC1 || m == 0xC2)) {  // SOF: baseline, extended, progressive
        if (!sof(i, length, m == 0xC2)) return;
        i += length;
      } else if (frame_ && m == 0xDA) {  // SOS, then entropy-coded data
        if (!sos(i, length)) return;
        i = skip_entropy_coded(i + length);
      } else if (m == 0xDD || (m >= 0xE0 && m <= 0xEF) || m == 0xFE || (frame_ && m == 0xDC)) {
        if (length < 2) return;  // DRI, APPn, COM, DNL: stb skips or reads `length` bytes
        i += length;
      } else {
        return;  // EOI, or a marker stb rejects
      }
    }
  }

 private:
  const std::string& s_;
  const std::string& name_;
  bool frame_ = false, progressive_ = false;
  bool huff_[2][4] = {}, quant_[4] = {};  // defined so far: Huffman DC/AC, quantisation
  int components_ = 0, comp_id_[4] = {}, comp_tq_[4] = {};

  unsigned byte(size_t k) const { return k < s_.size() ? uint8_t(s_[k]) : 0u; }  // stb reads 0 past the end
  size_t be16(size_t k) const { return byte(k) << 8 | byte(k + 1); }
  [[noreturn]] void corrupt(const std::string& what) const { throw nn::IoError(name_ + ": corrupt JPEG: " + what); }

  // DHT: tables of (class/id, 16 code counts, the symbols). False where stb stops itself.
  bool huffman(size_t i, size_t length) {
    size_t at = i + 2;
    for (int64_t left = int64_t(length) - 2; left > 0;) {
      const unsigned tc = byte(at) >> 4, th = byte(at) & 15;
      if (tc > 1 || th > 3) return false;  // stb: "bad DHT header"
      size_t codes = 0;
      for (int k = 1; k <= 16; ++k) codes += byte(at + size_t(k));
      if (codes > 256)
        corrupt("Huffman table at byte " + std::to_string(at) + " declares " + std::to_string(codes) + " codes (at most 256)");
      for (size_t k = 1, code = 0; k <= 16; ++k, code <<= 1)  // canonical codes: k bits hold at most 2^k of them
        if ((code += byte(at + k)) > (size_t(1) << k))
          corrupt("Huffman table at byte " + std::to_string(at) + " has more codes of " + std::to_string(k) + " bits than fit");
      huff_[tc][th] = true;
      at += 17 + codes;
      left -= int64_t(17 + codes);
      if (left < 0) return false;  // stb: the segment's length does not match its tables
    }
    return true;
  }

  // DQT: tables of (precision/id, 64 entries of 8 or 16 bits).
  bool quantisation(size_t i, size_t length) {
    size_t at = i + 2;
    for (int64_t left = int64_t(length) - 2; left > 0;) {
      const unsigned pq = byte(at) >> 4, tq = byte(at) & 15;
      if (pq > 1 || tq > 3) return false;  // stb: "bad DQT type" / "bad DQT table"
      quant_[tq] = true;
      at += 1 + 64 * (pq + 1);
      left -= int64_t(1 + 64 * (pq + 1));
      if (left < 0) return false;
    }
    return true;
  }

  bool sof(size_t i, size_t length, bool progressive) {
    const size_t height = be16(i + 3), width = be16(i + 5);
    const int n = int(byte(i + 7));
    if (width == 0 || height == 0) corrupt("frame of " + std::to_string(width) + "x" + std::to_string(height) + " pixels");
    if (n != 1 && n != 3 && n != 4) corrupt(std::to_string(n) + " components (1, 3 or 4 are read)");
    if (length != size_t(8 + 3 * n))
      corrupt("frame header of " + std::to_string(length) + " bytes for " + std::to_string(n) + " components");
    for (int c = 0; c < n; ++c) {
      const unsigned hv = byte(i + 9 + size_t(3 * c)), tq = byte(i + 10 + size_t(3 * c));
      if ((hv >> 4) < 1 || (hv >> 4) > 4 || (hv & 15) < 1 || (hv & 15) > 4)
        corrupt("bad sampling factor of component " + std::to_string(c + 1));
      if (tq > 3) corrupt("component " + std::to_string(c + 1) + " names quantisation table " + std::to_string(tq) + " (0 to 3)");
      comp_id_[c] = int(byte(i + 8 + size_t(3 * c)));
      comp_tq_[c] = int(tq);
    }
    components_ = n;
    frame_ = true;
    progressive_ = progressive;
    return true;
  }

  // Every table the scan decodes with must be defined: a baseline scan uses its
  // components' DC and AC tables; a progressive first DC scan (Ss = 0, Ah = 0) the DC
  // table, a DC refinement none, an AC scan (Ss > 0) the AC table.
  bool sos(size_t i, size_t length) {
    const int n = int(byte(i + 2));
    if (n < 1 || n > components_ || length != size_t(6 + 2 * n)) return false;  // stb: "bad SOS component count" / "bad SOS len"
    const size_t tail = i + 3 + size_t(2 * n);
    const unsigned ss = byte(tail), ah = byte(tail + 2) >> 4;
    const bool dc = !progressive_ || (ss == 0 && ah == 0), ac = !progressive_ || ss > 0;
    for (int k = 0; k < n; ++k) {
      const int id = int(byte(i + 3 + size_t(2 * k)));
      const unsigned td = byte(i + 4 + size_t(2 * k)) >> 4, ta = byte(i + 4 + size_t(2 * k)) & 15;
      int c = 0;
      while (c < components_ && comp_id_[c] != id) ++c;
      if (c == components_)
        corrupt("scan at byte " + std::to_string(i) + " names component " + std::to_string(id) + ", which the frame lacks");
      if (td > 3 || ta > 3) return false;  // stb: "bad SOS"
      const std::string at = "scan at byte " + std::to_string(i) + " uses ";
      if (dc && !huff_[0][td]) corrupt(at + "DC Huffman table " + std::to_string(td) + ", which no DHT before it defines");
      if (ac && !huff_[1][ta]) corrupt(at + "AC Huffman table " + std::to_string(ta) + ", which no DHT before it defines");
      if (!quant_[comp_tq_[c]]) corrupt(at + "quantisation table " + std::to_string(comp_tq_[c]) + ", which no DQT before it defines");
    }
    return true;
  }

  size_t skip_entropy_coded(size_t i) const {
    for (; i < s_.size(); ++i) {
      if (byte(i) != 0xFF) continue;
      size_t k = i + 1;
      while (byte(k) == 0xFF && k < s_.size()) ++k;
      if (byte(k) != 0 && (byte(k) < 0xD0 || byte(k) > 0xD7) && k < s_.size()) break;  // a marker
      i = k;
    }
    return i;
  }
};

// The EXIF orientation of a JPEG (1 to 8; 1 when it has none, or an unreadable one): the
// Orientation tag (0x0112) of the first APP1 "Exif" segment's IFD0, before the first scan.
// Phones store a portrait picture as landscape with 6 ("rotate 90 degrees clockwise to
// show"); OpenCV's imread, which most keypoint detectors read frames with, applies it,
// stb_image does not.
int jpeg_orientation(const std::string& s) {
  auto byte = [&](size_t k) { return k < s.size() ? unsigned(uint8_t(s[k])) : 0u; };
  size_t i = 0;
  while (byte(i) == 0xFF) ++i;
  ++i;  // SOI
  while (i + 4 <= s.size() && byte(i) == 0xFF) {
    while (byte(i) == 0xFF && i < s.size()) ++i;
    const unsigned m = byte(i++);
    if (m == 0xDA || m == 0xD9 || i + 2 > s.size()) return 1;  // the first scan, or the end: none
    const size_t length = byte(i) << 8 | byte(i + 1);
    if (length < 2 || i + length > s.size()) return 1;
    if (m == 0xE1 && length >= 8 + 8 && s.compare(i + 2, 6, std::string("Exif\0\0", 6)) == 0) {
      const size_t base = i + 8, end = i + length;  // the TIFF header, and the segment's end
      const bool le = byte(base) == 'I' && byte(base + 1) == 'I';
      if (!le && !(byte(base) == 'M' && byte(base + 1) == 'M')) return 1;
      auto u16 = [&](size_t k) { return k + 2 > end ? 0u : le ? byte(k) | byte(k + 1) << 8 : byte(k) << 8 | byte(k + 1); };
      auto u32 = [&](size_t k) { return k + 4 > end ? 0u : le ? u16(k) | u16(k + 2) << 16 : u16(k) << 16 | u16(k + 2); };
      if (u16(base + 2) != 42) return 1;
      const size_t ifd = base + u32(base + 4);
      const unsigned entries = u16(ifd);
      for (unsigned e = 0; e < entries && ifd + 2 + 12 * (e + 1) <= end; ++e) {
        const size_t at = ifd + 2 + 12 * e;
        if (u16(at) != 0x0112) continue;
        const unsigned v = u16(at + 2) == 3 ? u16(at + 8) : 0;  // SHORT
        return v >= 1 && v <= 8 ? int(v) : 1;
      }
      return 1;
    }
    i += length;
  }
  return 1;
}

// The picture as shown: `data` (w x h, RGB) turned and mirrored by EXIF orientation o.
void orient(const uint8_t* data, int w, int h, int o, Image& out) {
  const bool swap = o >= 5;
  out = Image(swap ? h : w, swap ? w : h, Color{0, 0, 0});
  for (int y = 0; y < out.height; ++y)
    for (int x = 0; x < out.width; ++x) {
      // The stored pixel (sx, sy) shown at (x, y).
      int sx = x, sy = y;
      switch (o) {
        case 2: sx = w - 1 - x; break;
        case 3: sx = w - 1 - x, sy = h - 1 - y; break;
        case 4: sy = h - 1 - y; break;
        case 5: sx = y, sy = x; break;
        case 6: sx = y, sy = h - 1 - x; break;
        case 7: sx = w - 1 - y, sy = h - 1 - x; break;
        case 8: sx = w - 1 - y, sy = x; break;
        default: break;
      }
      std::memcpy(&out.pixels[(size_t(y) * size_t(out.width) + size_t(x)) * 3], data + (size_t(sy) * size_t(w) + size_t(sx)) * 3, 3);
    }
}

// A Huffman-coded JPEG (all stb_image reads) spends at least one bit on every 8 x 8
// block of every component (the DC code), so a valid file holds at most 512 pixels per
// byte. stb_image decodes a truncated JPEG in full from zero bits, so without this a
// 600-byte file declaring 9000 x 7000 pixels takes seconds and 190 MB.
constexpr uint64_t kMaxJpegPixelsPerByte = 512;

}  // namespace

namespace {

// stb's reason for a failure, as text: it can be empty (a PNG chunk type of zero bytes
// read past the end) or hold the file's raw bytes (an unknown chunk's type).
std::string stb_reason() {
  const char* r = stbi_failure_reason();
  std::string t = r ? r : "";
  for (char& c : t)
    if (uint8_t(c) < 32 || uint8_t(c) > 126) c = '?';
  return t.empty() ? "corrupt data" : t;
}

// Every check Image::decode makes before stb decodes pixels; the declared size into w, h.
void probe(const std::string& bytes, const std::string& name, int* w, int* h) {
  if (bytes.size() > size_t(INT_MAX)) throw nn::IoError(name + ": image file too large");
  const bool png = is_png(bytes), jpeg = !png && is_jpeg(bytes);
  if (bytes.empty()) throw nn::IoError(name + ": cannot decode image: the file is empty (0 bytes)");
  if (!png && !jpeg) throw nn::IoError(name + ": cannot decode image: not a PNG or JPEG file");
  if (png) check_png_chunks(bytes, name);
  if (jpeg) JpegCheck(bytes, name).run();
  const auto* buffer = reinterpret_cast<const stbi_uc*>(bytes.data());
  int channels = 0;
  // The size first: stb allocates (and, for JPEG, decodes) whatever size the header
  // declares, even when the data for it is missing.
  if (!stbi_info_from_memory(buffer, int(bytes.size()), w, h, &channels))
    throw nn::IoError(name + ": cannot decode image: " + stb_reason());
  const uint64_t pixels = uint64_t(std::max(*w, 0)) * uint64_t(std::max(*h, 0));
  if (pixels > kMaxDecodedPixels)
    throw nn::IoError(name + ": image too large (" + size_str(*w, *h) + "; at most " + std::to_string(kMaxDecodedPixels / 1000000) +
                      " megapixels are read)");
  if (jpeg && pixels > kMaxJpegPixelsPerByte * bytes.size())
    throw nn::IoError(name + ": corrupt JPEG: " + std::to_string(bytes.size()) + " bytes cannot hold a " + size_str(*w, *h) +
                      " image (truncated?)");
}

}  // namespace

void Image::info(const std::string& path, int* width, int* height, int* orientation) {
  const std::string bytes = nn::read_file(path);
  probe(bytes, path, width, height);
  const int o = is_jpeg(bytes) ? jpeg_orientation(bytes) : 1;
  if (o >= 5) std::swap(*width, *height);
  if (orientation) *orientation = o;
}

Image Image::decode(const std::string& bytes, const std::string& name) {
  int w = 0, h = 0, channels = 0;
  probe(bytes, name, &w, &h);
  const auto* buffer = reinterpret_cast<const stbi_uc*>(bytes.data());
  uint8_t* data = stbi_load_from_memory(buffer, int(bytes.size()), &w, &h, &channels, 3);
  if (!data) throw nn::IoError(name + ": cannot decode image: " + stb_reason());
  const int o = is_jpeg(bytes) ? jpeg_orientation(bytes) : 1;
  Image im;
  try {
    if (o == 1) {
      im = Image(w, h, Color{0, 0, 0});
      std::memcpy(im.pixels.data(), data, im.pixels.size());
    } else {
      orient(data, w, h, o, im);  // as shown, as OpenCV reads it
    }
  } catch (const std::invalid_argument&) {
    stbi_image_free(data);
    throw nn::IoError(name + ": image too large (" + size_str(w, h) + ")");
  }
  stbi_image_free(data);
  return im;
}

std::string Image::encode_png() const {
  if (empty()) throw std::runtime_error("render::Image::encode_png: empty image (" + size_str(width, height) + ")");
  if (width > INT_MAX / 3) throw std::runtime_error("render::Image::encode_png: image too wide");
  std::string out;
  if (!stbi_write_png_to_func(append_bytes, &out, width, height, 3, pixels.data(), width * 3))
    throw std::runtime_error("render::Image::encode_png: PNG encoding failed");
  return out;
}

void Image::save_png(const std::string& path) const {
  if (empty()) throw nn::IoError(path + ": cannot save an empty image (" + size_str(width, height) + ")");
  std::string bytes;
  try {
    bytes = encode_png();
  } catch (const std::runtime_error& e) {
    throw nn::IoError(path + ": " + e.what());
  }
  nn::write_file_atomic(path, bytes);
}

Color Image::at(int x, int y) const {
  if (!contains(x, y))
    throw std::out_of_range("render::Image::at: (" + std::to_string(x) + ", " + std::to_string(y) + ") is outside a " +
                            size_str(width, height) + " image");
  const uint8_t* p = pixels.data() + (size_t(y) * size_t(width) + size_t(x)) * 3;
  return {p[0], p[1], p[2]};
}

void Image::set(int x, int y, Color c) {
  if (!contains(x, y)) return;
  uint8_t* p = pixels.data() + (size_t(y) * size_t(width) + size_t(x)) * 3;
  p[0] = c.r, p[1] = c.g, p[2] = c.b;
}

void Image::blend(int x, int y, Color c, float alpha) {
  if (contains(x, y)) blend_span(*this, y, x, x, c, clamp01(alpha));
}

void Image::paste(const Image& src, int x, int y) {
  const int64_t x0 = std::max<int64_t>(0, x), x1 = std::min<int64_t>(width, int64_t(x) + src.width);
  const int64_t y0 = std::max<int64_t>(0, y), y1 = std::min<int64_t>(height, int64_t(y) + src.height);
  if (x0 >= x1) return;
  for (int64_t r = y0; r < y1; ++r) {
    const uint8_t* s = src.pixels.data() + (size_t(r - y) * size_t(src.width) + size_t(x0 - x)) * 3;
    std::memcpy(pixels.data() + (size_t(r) * size_t(width) + size_t(x0)) * 3, s, size_t(x1 - x0) * 3);
  }
}

Image Image::downscaled(int factor) const {
  if (factor < 1) throw std::invalid_argument("render::Image::downscaled: factor " + std::to_string(factor) + " < 1");
  Image out(width / factor, height / factor, Color{0, 0, 0});
  const uint32_t n = uint32_t(factor) * uint32_t(factor);
  for (int oy = 0; oy < out.height; ++oy)
    for (int ox = 0; ox < out.width; ++ox) {
      uint64_t sum[3] = {0, 0, 0};
      for (int dy = 0; dy < factor; ++dy) {
        const uint8_t* p = pixels.data() + (size_t(oy * factor + dy) * size_t(width) + size_t(ox) * factor) * 3;
        for (int dx = 0; dx < factor; ++dx, p += 3) sum[0] += p[0], sum[1] += p[1], sum[2] += p[2];
      }
      uint8_t* q = out.pixels.data() + (size_t(oy) * size_t(out.width) + size_t(ox)) * 3;
      for (int c = 0; c < 3; ++c) q[c] = uint8_t((sum[c] + n / 2) / n);
    }
  return out;
}

Image Image::resized(int new_width) const {
  if (new_width < 1) throw std::invalid_argument("render::Image::resized: width " + std::to_string(new_width) + " < 1");
  if (empty()) throw std::invalid_argument("render::Image::resized: empty image");
  const int new_height = int(std::max(1.0, std::round(double(height) * new_width / width)));
  const std::vector<BoxTaps> tx = box_taps(width, new_width), ty = box_taps(height, new_height);
  // Columns first, into floats, then rows.
  std::vector<float> mid(size_t(new_width) * size_t(height) * 3);
  for (int y = 0; y < height; ++y)
    for (int x = 0; x < new_width; ++x) {
      const BoxTaps& t = tx[size_t(x)];
      float acc[3] = {0, 0, 0};
      for (size_t k = 0; k < t.weights.size(); ++k) {
        const uint8_t* p = pixels.data() + (size_t(y) * size_t(width) + size_t(t.first) + k) * 3;
        for (int c = 0; c < 3; ++c) acc[c] += t.weights[k] * p[c];
      }
      for (int c = 0; c < 3; ++c) mid[(size_t(y) * size_t(new_width) + size_t(x)) * 3 + size_t(c)] = acc[c];
    }
  Image out(new_width, new_height, Color{0, 0, 0});
  for (int y = 0; y < new_height; ++y) {
    const BoxTaps& t = ty[size_t(y)];
    for (int x = 0; x < new_width; ++x) {
      float acc[3] = {0, 0, 0};
      for (size_t k = 0; k < t.weights.size(); ++k) {
        const float* p = mid.data() + ((size_t(t.first) + k) * size_t(new_width) + size_t(x)) * 3;
        for (int c = 0; c < 3; ++c) acc[c] += t.weights[k] * p[c];
      }
      uint8_t* q = out.pixels.data() + (size_t(y) * size_t(new_width) + size_t(x)) * 3;
      for (int c = 0; c < 3; ++c) q[c] = uint8_t(std::min(255.0f, std::max(0.0f, acc[c])) + 0.5f);
    }
  }
  return out;
}

// ---- cameras and views ----------------------------------------------------------

Vec2 project(const Camera& camera, const Vec3& p) {
  if (!(p.z > 0)) return {std::nan(""), std::nan("")};
  return {camera.fx * p.x / p.z + camera.cx, camera.fy * p.y / p.z + camera.cy};
}

Vec3 to_camera(const View& v, const Vec3& p) {
  const double* R = v.R;
  return {R[0] * p.x + R[1] * p.y + R[2] * p.z + v.t[0], R[3] * p.x + R[4] * p.y + R[5] * p.z + v.t[1],
          R[6] * p.x + R[7] * p.y + R[8] * p.z + v.t[2]};
}

View look_at(const Vec3& eye, const Vec3& target, const Vec3& up) {
  const Vec3 f = sub(target, eye);
  const double nf = norm(f);
  if (!(nf > 0) || !finite(nf)) throw std::invalid_argument("render::look_at: eye and target coincide or are not finite");
  const Vec3 z = scaled(f, 1 / nf);
  // Camera y points down in the image, so x = z cross up (right) and y = z cross x.
  const Vec3 xr = cross(z, up);
  const double nx = norm(xr), nu = norm(up);
  if (!(nx > 1e-9 * nu) || !finite(nx)) throw std::invalid_argument("render::look_at: up is parallel to the viewing direction");
  const Vec3 x = scaled(xr, 1 / nx);
  const Vec3 y = cross(z, x);
  View v;
  const Vec3 rows[3] = {x, y, z};
  for (int r = 0; r < 3; ++r) {
    v.R[3 * r] = rows[r].x, v.R[3 * r + 1] = rows[r].y, v.R[3 * r + 2] = rows[r].z;
    v.t[r] = -(rows[r].x * eye.x + rows[r].y * eye.y + rows[r].z * eye.z);
  }
  return v;
}

View orbit(const Vec3& target, double distance, double azimuth_deg, double elevation_deg) {
  if (!(distance > 0) || !finite(distance)) throw std::invalid_argument("render::orbit: distance must be positive");
  const double az = azimuth_deg * kPi / 180, el = elevation_deg * kPi / 180;
  const Vec3 dir = {std::sin(az) * std::cos(el), std::sin(el), std::cos(az) * std::cos(el)};
  // The tangent of the meridian through the camera: perpendicular to dir, never zero.
  const Vec3 up = {-std::sin(az) * std::sin(el), std::cos(el), -std::cos(az) * std::sin(el)};
  const Vec3 eye = {target.x + distance * dir.x, target.y + distance * dir.y, target.z + distance * dir.z};
  return look_at(eye, target, up);
}

Camera fit_camera(int width, int height, const View& view, const float* points, int count, double margin) {
  if (width < 1 || height < 1) throw std::invalid_argument("render::fit_camera: bad image size " + size_str(width, height));
  if (!(margin >= 0 && margin < 0.5)) throw std::invalid_argument("render::fit_camera: margin must be in [0, 0.5)");
  if (count > 0 && !points) throw std::invalid_argument("render::fit_camera: null points");
  double amin = INFINITY, amax = -INFINITY, bmin = INFINITY, bmax = -INFINITY;
  for (int i = 0; i < count; ++i) {
    const Vec3 p = to_camera(view, {points[3 * i], points[3 * i + 1], points[3 * i + 2]});
    if (!finite(p.x) || !finite(p.y) || !finite(p.z)) continue;
    if (p.z <= 1e-6) throw std::invalid_argument("render::fit_camera: point " + std::to_string(i) + " is behind the camera");
    const double a = p.x / p.z, b = p.y / p.z;
    amin = std::min(amin, a), amax = std::max(amax, a), bmin = std::min(bmin, b), bmax = std::max(bmax, b);
  }
  if (!(amin <= amax)) throw std::invalid_argument("render::fit_camera: no finite point");
  double f = INFINITY;
  if (amax > amin) f = width * (1 - 2 * margin) / (amax - amin);
  if (bmax > bmin) f = std::min(f, height * (1 - 2 * margin) / (bmax - bmin));
  if (!finite(f)) f = std::max(width, height);  // a single point: any focal length fits
  Camera c;
  c.fx = c.fy = f;
  c.cx = (width - 1) / 2.0 - f * (amin + amax) / 2;
  c.cy = (height - 1) / 2.0 - f * (bmin + bmax) / 2;
  c.width = width;
  c.height = height;
  return c;
}

// ---- mesh rasterisation ---------------------------------------------------------

namespace {

constexpr int64_t kSub = 256;            // fixed-point steps per pixel
constexpr double kGuard = 8192;          // pixels beyond the image that clipped triangles may reach
constexpr int kMaxCanvasSide = 1 << 16;  // keeps every edge function far inside int64
constexpr int kBandRows = 32;

int64_t floor_div(int64_t a, int64_t b) { return a / b - ((a % b != 0) && ((a < 0) != (b < 0))); }
int64_t ceil_div(int64_t a, int64_t b) { return -floor_div(-a, b); }

// A point in camera space with its shade; `source` is the mesh vertex it is, or -1 for
// a point made by clipping.
struct ClipPoint {
  double x, y, z, shade;
  int source;
};

// Inside when d(p) = a x + b y + c z + d >= 0.
struct Plane {
  double a, b, c, d;
  double at(const ClipPoint& p) const { return a * p.x + b * p.y + c * p.z + d; }
};

// The near plane and the guard band's four sides.
struct Frustum {
  Plane planes[5];
  Frustum(const Camera& cam, double near, int w, int h) {
    planes[0] = {0, 0, 1, -near};
    planes[1] = {cam.fx, 0, cam.cx + 0.5 + kGuard, 0};       // u >= -0.5 - guard
    planes[2] = {-cam.fx, 0, w - 0.5 + kGuard - cam.cx, 0};  // u <= w - 0.5 + guard
    planes[3] = {0, cam.fy, cam.cy + 0.5 + kGuard, 0};
    planes[4] = {0, -cam.fy, h - 0.5 + kGuard - cam.cy, 0};
  }
  unsigned outcode(const ClipPoint& p) const {
    unsigned code = 0;
    for (int k = 0; k < 5; ++k) code |= unsigned(!(planes[k].at(p) >= 0)) << k;
    return code;
  }
};

bool lex_less(const ClipPoint& p, const ClipPoint& q) {
  if (p.x != q.x) return p.x < q.x;
  if (p.y != q.y) return p.y < q.y;
  return p.z < q.z;
}

// Where segment pq crosses the plane. Computed from the endpoints in a fixed order,
// so the two triangles sharing an edge get the same point.
ClipPoint intersect(ClipPoint p, ClipPoint q, const Plane& pl) {
  if (lex_less(q, p)) std::swap(p, q);
  const double dp = pl.at(p), dq = pl.at(q);
  const double t = dp / (dp - dq);
  return {p.x + t * (q.x - p.x), p.y + t * (q.y - p.y), p.z + t * (q.z - p.z), p.shade + t * (q.shade - p.shade), -1};
}

// Fixed-point pixel coordinates, 1/z and shade.
struct ScreenPoint {
  int64_t x, y;
  double w, shade;
};

struct Projector {
  double fx, fy, cx, cy;
  double xlo, xhi, ylo, yhi;  // the guard band in pixels, a little beyond the clip planes
  Projector(const Camera& cam, int w, int h)
      : fx(cam.fx), fy(cam.fy), cx(cam.cx), cy(cam.cy), xlo(-1 - kGuard), xhi(w + kGuard), ylo(-1 - kGuard), yhi(h + kGuard) {}
  // Only for points in front of the near plane and inside the guard band (up to rounding).
  ScreenPoint operator()(const ClipPoint& p) const {
    const double u = std::min(xhi, std::max(xlo, fx * p.x / p.z + cx));
    const double v = std::min(yhi, std::max(ylo, fy * p.y / p.z + cy));
    return {std::llround(u * kSub), std::llround(v * kSub), 1 / p.z, p.shade};
  }
};

// One triangle ready to raster: inside where all three edge functions
// e = ex x + ey y + ec (at the centre of pixel (x, y)) are >= 0.
struct Triangle {
  int64_t ex[3], ey[3], ec[3];
  double neg_inv_ex[3];  // -1 / ex (0 when ex is 0), to estimate where an edge crosses a row
  double u0, v0;         // the first vertex, pixels
  double w0, wx, wy;     // 1/z = w0 + wx (x - u0) + wy (y - v0)
  double wmin, wmax;     // the range of 1/z over the vertices
  double q0, qx, qy;     // shade / z, the same way (smooth shading)
  Color flat;            // the colour when shading is flat
  int x0, x1, y0, y1;    // pixel bounds inside the image, inclusive
};

// A plane f = f0 + fu (u - u0) + fv (v - v0) through three (u, v, f).
void fit_plane(const double u[3], const double v[3], const double f[3], double* fu, double* fv) {
  const double du1 = u[1] - u[0], dv1 = v[1] - v[0], du2 = u[2] - u[0], dv2 = v[2] - v[0];
  const double det = du1 * dv2 - dv1 * du2;
  *fu = ((f[1] - f[0]) * dv2 - (f[2] - f[0]) * dv1) / det;
  *fv = ((f[2] - f[0]) * du1 - (f[1] - f[0]) * du2) / det;
}

Color shade_color(Color base, float s) {
  return {uint8_t(float(base.r) * s + 0.5f), uint8_t(float(base.g) * s + 0.5f), uint8_t(float(base.b) * s + 0.5f)};
}

// Collects the screen triangles of a mesh in face order.
struct Setup {
  int width, height;
  Color base;
  std::vector<Triangle> triangles;

  void add(ScreenPoint a, ScreenPoint b, ScreenPoint c, float flat_shade) {
    const int64_t xmin = std::min({a.x, b.x, c.x}), xmax = std::max({a.x, b.x, c.x});
    const int64_t ymin = std::min({a.y, b.y, c.y}), ymax = std::max({a.y, b.y, c.y});
    const int64_t x0 = std::max<int64_t>(0, ceil_div(xmin, kSub)), x1 = std::min<int64_t>(width - 1, floor_div(xmax, kSub));
    const int64_t y0 = std::max<int64_t>(0, ceil_div(ymin, kSub)), y1 = std::min<int64_t>(height - 1, floor_div(ymax, kSub));
    if (x0 > x1 || y0 > y1) return;
    const int64_t area2 = (b.x - a.x) * (c.y - a.y) - (b.y - a.y) * (c.x - a.x);
    if (area2 == 0) return;
    if (area2 < 0) std::swap(b, c);
    Triangle t;
    const ScreenPoint* v[3] = {&a, &b, &c};
    for (int i = 0; i < 3; ++i) {
      const ScreenPoint& p = *v[i];
      const ScreenPoint& q = *v[(i + 1) % 3];
      const int64_t dx = q.x - p.x, dy = q.y - p.y;
      // The interior is on the side the gradient (-dy, dx) points to. Pixels exactly on
      // an edge belong to the triangle whose interior is right of or below it (the
      // top-left rule): of two triangles sharing the edge, exactly one.
      const bool top_left = dy < 0 || (dy == 0 && dx > 0);
      t.ex[i] = -dy * kSub;
      t.ey[i] = dx * kSub;
      t.ec[i] = dy * p.x - dx * p.y - (top_left ? 0 : 1);
      t.neg_inv_ex[i] = t.ex[i] != 0 ? -1.0 / double(t.ex[i]) : 0.0;
    }
    const double u[3] = {double(a.x) / kSub, double(b.x) / kSub, double(c.x) / kSub};
    const double vv[3] = {double(a.y) / kSub, double(b.y) / kSub, double(c.y) / kSub};
    const double w[3] = {a.w, b.w, c.w};
    const double q[3] = {a.shade * a.w, b.shade * b.w, c.shade * c.w};
    t.u0 = u[0], t.v0 = vv[0];
    t.w0 = w[0], t.q0 = q[0];
    fit_plane(u, vv, w, &t.wx, &t.wy);
    fit_plane(u, vv, q, &t.qx, &t.qy);
    t.wmin = std::min({w[0], w[1], w[2]});
    t.wmax = std::max({w[0], w[1], w[2]});
    t.flat = shade_color(base, flat_shade);
    t.x0 = int(x0), t.x1 = int(x1), t.y0 = int(y0), t.y1 = int(y1);
    triangles.push_back(t);
  }
};

// Where a band's fragments go.
struct Target {
  int width;
  float* depth;
  uint8_t* rgb;     // the image: drawn into when the mesh is opaque, blended into otherwise
  Color* fragment;  // otherwise the shaded colours, marked in stamp
  uint32_t* stamp;
  uint32_t id;
};

// The covered pixels [*xs, *xe] of row y; false when there are none. The crossing of
// each edge is estimated in double and then made exact with the integer edge function.
bool row_span(const Triangle& t, int y, int* xs, int* xe) {
  int64_t lo = t.x0, hi = t.x1;
  for (int i = 0; i < 3; ++i) {
    const int64_t ex = t.ex[i], e = t.ey[i] * y + t.ec[i];  // e(x) = ex x + e
    auto inside = [&](int64_t x) { return ex * x + e >= 0; };
    if (ex == 0) {
      if (e < 0) return false;
      continue;
    }
    const double xb = double(e) * t.neg_inv_ex[i];
    if (ex > 0) {  // inside from the crossing on
      int64_t k = xb <= double(lo) ? lo : xb > double(hi) ? hi + 1 : int64_t(xb) + (double(int64_t(xb)) < xb);
      while (k > lo && inside(k - 1)) --k;
      while (k <= hi && !inside(k)) ++k;
      lo = k;
    } else {  // inside up to the crossing
      int64_t k = xb >= double(hi) ? hi : xb < double(lo) ? lo - 1 : int64_t(xb) - (double(int64_t(xb)) > xb);
      while (k < hi && inside(k + 1)) ++k;
      while (k >= lo && !inside(k)) --k;
      hi = k;
    }
    if (lo > hi) return false;
  }
  *xs = int(lo), *xe = int(hi);
  return true;
}

// Draws rows [ya, yb] of the listed triangles, in list order; returns the fragment count.
template <bool kOpaque, bool kSmooth>
int64_t raster_band(const std::vector<Triangle>& tris, const int* list, const int* list_end, int ya, int yb, Color base,
                    const Target& out) {
  int64_t fragments = 0;
  for (; list != list_end; ++list) {
    const Triangle& t = tris[size_t(*list)];
    const int r0 = std::max(t.y0, ya), r1 = std::min(t.y1, yb);
    for (int y = r0; y <= r1; ++y) {
      int xs, xe;
      if (!row_span(t, y, &xs, &xe)) continue;
      fragments += xe - xs + 1;
      const double w_row = t.w0 + t.wy * (y - t.v0);
      const double q_row = t.q0 + t.qy * (y - t.v0);
      const size_t row = size_t(y) * size_t(out.width);
      for (int x = xs; x <= xe; ++x) {
        const double w = std::min(t.wmax, std::max(t.wmin, w_row + t.wx * (x - t.u0)));
        const float z = 1 / float(w);
        const size_t p = row + size_t(x);
        if (!(z < out.depth[p])) continue;
        out.depth[p] = z;
        Color c = t.flat;
        if (kSmooth) c = shade_color(base, clamp01(float(q_row + t.qx * (x - t.u0)) * z));
        if (kOpaque) {
          uint8_t* px = out.rgb + 3 * p;
          px[0] = c.r, px[1] = c.g, px[2] = c.b;
        } else {
          out.fragment[p] = c;
          out.stamp[p] = out.id;
        }
      }
    }
  }
  return fragments;
}

float lambert(double nz, double n_len, float ambient) {
  const double cos = n_len > 0 ? std::fabs(nz) / n_len : 1.0;
  return clamp01(float(ambient + (1 - ambient) * cos));
}

// The checks of draw_mesh's arguments (W x H: the canvas's size).
void check_draw(const Camera& camera, int W, int H, const Mesh& mesh) {
  if (!(camera.fx > 0 && camera.fy > 0 && finite(camera.fx) && finite(camera.fy) && finite(camera.cx) && finite(camera.cy)))
    throw std::invalid_argument("render::Canvas::draw_mesh: the camera needs finite fx, fy > 0 and a finite centre");
  if (camera.width != W || camera.height != H)
    throw std::invalid_argument("render::Canvas::draw_mesh: camera is " + size_str(camera.width, camera.height) + ", canvas is " +
                                size_str(W, H));
  if (W > kMaxCanvasSide || H > kMaxCanvasSide)
    throw std::invalid_argument("render::Canvas::draw_mesh: canvas " + size_str(W, H) + " is too large");
  if (mesh.num_vertices < 0 || mesh.num_faces < 0 || (mesh.num_vertices > 0 && !mesh.vertices) || (mesh.num_faces > 0 && !mesh.faces))
    throw std::invalid_argument("render::Canvas::draw_mesh: bad mesh arrays");
  const int NV = mesh.num_vertices, NF = mesh.num_faces;
  for (int f = 0; f < NF; ++f)
    for (int k = 0; k < 3; ++k) {
      const int i = mesh.faces[3 * f + k];
      if (i < 0 || i >= NV)
        throw std::invalid_argument("render::Canvas::draw_mesh: face " + std::to_string(f) + " has vertex index " + std::to_string(i) +
                                    ", the mesh has " + std::to_string(NV) + " vertices");
    }
}

// A mesh's vertices in camera space, whether each is finite and (for smooth shading)
// their shades.
struct CameraMesh {
  const Mesh& mesh;
  std::vector<ClipPoint> pts;
  std::vector<char> ok;

  CameraMesh(const View* view, const Mesh& m, bool smooth, float ambient)
      : mesh(m), pts(static_cast<size_t>(m.num_vertices)), ok(static_cast<size_t>(m.num_vertices)) {
    const int NV = mesh.num_vertices, NF = mesh.num_faces;
    for (int i = 0; i < NV; ++i) {
      const float* s = mesh.vertices + 3 * size_t(i);
      const Vec3 p = view ? to_camera(*view, {s[0], s[1], s[2]}) : Vec3{s[0], s[1], s[2]};
      pts[size_t(i)] = {p.x, p.y, p.z, 1.0, i};
      ok[size_t(i)] = finite(p.x) && finite(p.y) && finite(p.z);
    }
    if (!smooth) return;
    std::vector<Vec3> normals(size_t(NV), Vec3{0, 0, 0});
    for (int f = 0; f < NF; ++f) {
      if (!face_ok(f)) continue;
      const Vec3 n = face_normal(f);  // length = twice the area: area-weighted sum
      for (int k = 0; k < 3; ++k) {
        Vec3& s = normals[size_t(mesh.faces[3 * f + k])];
        s.x += n.x, s.y += n.y, s.z += n.z;
      }
    }
    for (int i = 0; i < NV; ++i) pts[size_t(i)].shade = lambert(normals[size_t(i)].z, norm(normals[size_t(i)]), ambient);
  }
  Vec3 face_normal(int f) const {
    const int* v = mesh.faces + 3 * size_t(f);
    const ClipPoint &a = pts[size_t(v[0])], &b = pts[size_t(v[1])], &c = pts[size_t(v[2])];
    return cross({b.x - a.x, b.y - a.y, b.z - a.z}, {c.x - a.x, c.y - a.y, c.z - a.z});
  }
  bool face_ok(int f) const {
    const int* v = mesh.faces + 3 * size_t(f);
    return ok[size_t(v[0])] && ok[size_t(v[1])] && ok[size_t(v[2])];
  }
};

// The screen triangles of a face outside some frustum planes (`outside`: their bits):
// Sutherland–Hodgman against each of them, at most 3 + 5 points, then a fan.
void add_clipped(const CameraMesh& cm, const int* v, unsigned outside, const Frustum& frustum, const Projector& project_point,
                 const std::vector<ScreenPoint>& screen, float flat, Setup* setup) {
  ClipPoint poly[8], next[8];
  int n_poly = 3;
  for (int k = 0; k < 3; ++k) poly[k] = cm.pts[size_t(v[k])];
  for (int k = 0; k < 5 && n_poly > 0; ++k) {
    if (!((outside >> k) & 1)) continue;
    const Plane& pl = frustum.planes[k];
    int n_next = 0;
    for (int i = 0; i < n_poly; ++i) {
      const ClipPoint& p = poly[i];
      const ClipPoint& q = poly[(i + 1) % n_poly];
      const bool p_in = pl.at(p) >= 0, q_in = pl.at(q) >= 0;
      if (p_in) next[n_next++] = p;
      if (p_in != q_in) next[n_next++] = intersect(p, q, pl);
    }
    std::copy(next, next + n_next, poly);
    n_poly = n_next;
  }
  if (n_poly < 3) return;
  ScreenPoint sp[8];
  for (int i = 0; i < n_poly; ++i) sp[i] = poly[i].source >= 0 ? screen[size_t(poly[i].source)] : project_point(poly[i]);
  for (int i = 1; i + 1 < n_poly; ++i) setup->add(sp[0], sp[i], sp[i + 1], flat);
}

// The mesh's triangles on a W x H screen, clipped, in face order.
Setup screen_triangles(const CameraMesh& cm, const Camera& camera, const MeshStyle& style, double near, float ambient, int W, int H) {
  const Mesh& mesh = cm.mesh;
  const int NV = mesh.num_vertices, NF = mesh.num_faces;
  const Frustum frustum(camera, near, W, H);
  const Projector project_point(camera, W, H);
  std::vector<unsigned> code(static_cast<size_t>(NV));
  std::vector<ScreenPoint> screen(static_cast<size_t>(NV));
  for (int i = 0; i < NV; ++i) {
    if (!cm.ok[size_t(i)]) continue;
    code[size_t(i)] = frustum.outcode(cm.pts[size_t(i)]);
    if (code[size_t(i)] == 0) screen[size_t(i)] = project_point(cm.pts[size_t(i)]);
  }

  Setup setup{W, H, style.color, {}};
  setup.triangles.reserve(size_t(NF));
  for (int f = 0; f < NF; ++f) {
    if (!cm.face_ok(f)) continue;
    const int* v = mesh.faces + 3 * size_t(f);
    const Vec3 n = cm.face_normal(f);
    const float flat = style.smooth ? 1.0f : lambert(n.z, norm(n), ambient);
    const unsigned c0 = code[size_t(v[0])], c1 = code[size_t(v[1])], c2 = code[size_t(v[2])];
    if ((c0 | c1 | c2) == 0) {
      setup.add(screen[size_t(v[0])], screen[size_t(v[1])], screen[size_t(v[2])], flat);
      continue;
    }
    if (c0 & c1 & c2) continue;  // wholly outside one plane
    add_clipped(cm, v, c0 | c1 | c2, frustum, project_point, screen, flat, &setup);
  }
  return setup;
}

// Each band's triangles, in triangle order (bins in one array: band b's run is
// [start[b], start[b + 1])).
struct Bands {
  int count;
  std::vector<int> start, binned;

  Bands(const std::vector<Triangle>& tris, int H) : count((H + kBandRows - 1) / kBandRows), start(size_t(count) + 1, 0) {
    for (const Triangle& t : tris)
      for (int b = t.y0 / kBandRows; b <= t.y1 / kBandRows; ++b) ++start[size_t(b) + 1];
    for (int b = 0; b < count; ++b) start[size_t(b) + 1] += start[size_t(b)];
    binned.resize(static_cast<size_t>(start[size_t(count)]));
    std::vector<int> fill(start.begin(), start.end() - 1);
    for (size_t i = 0; i < tris.size(); ++i)
      for (int b = tris[i].y0 / kBandRows; b <= tris[i].y1 / kBandRows; ++b) binned[size_t(fill[size_t(b)]++)] = int(i);
  }
};

// Rasters the bands in parallel (one writer per pixel row); for opacity < 1 each band then
// blends the draw's nearest surface once per pixel. Returns the fragment count.
int64_t raster_bands(const std::vector<Triangle>& tris, const Bands& bands, int W, int H, const MeshStyle& style, float opacity,
                     const Target& target) {
  const bool opaque = opacity >= 1;
  std::vector<int64_t> band_fragments(size_t(bands.count), 0);
  const Color base = style.color;
  nn::parallel_for(bands.count, [&](int64_t b) {
    const int ya = int(b) * kBandRows, yb = std::min(H, ya + kBandRows) - 1;
    const int* first = bands.binned.data() + bands.start[size_t(b)];
    const int* last = bands.binned.data() + bands.start[size_t(b) + 1];
    int64_t n;
    if (opaque)
      n = style.smooth ? raster_band<true, true>(tris, first, last, ya, yb, base, target)
                       : raster_band<true, false>(tris, first, last, ya, yb, base, target);
    else
      n = style.smooth ? raster_band<false, true>(tris, first, last, ya, yb, base, target)
                       : raster_band<false, false>(tris, first, last, ya, yb, base, target);
    band_fragments[size_t(b)] = n;
    if (opaque || n == 0) return;
    // Blend this draw's nearest surface once per pixel.
    for (int y = ya; y <= yb; ++y)
      for (int x = 0; x < W; ++x) {
        const size_t p = size_t(y) * size_t(W) + size_t(x);
        if (target.stamp[p] != target.id) continue;
        uint8_t* px = target.rgb + 3 * p;
        const Color c = target.fragment[p];
        px[0] = mix(px[0], c.r, opacity), px[1] = mix(px[1], c.g, opacity), px[2] = mix(px[2], c.b, opacity);
      }
  });
  int64_t fragments = 0;
  for (int64_t n : band_fragments) fragments += n;
  return fragments;
}

}  // namespace

Canvas::Canvas(Image background) : image_(std::move(background)) { depth_.assign(size_t(image_.width) * size_t(image_.height), INFINITY); }

float Canvas::depth(int x, int y) const {
  if (!image_.contains(x, y))
    throw std::out_of_range("render::Canvas::depth: (" + std::to_string(x) + ", " + std::to_string(y) + ") is outside a " +
                            size_str(image_.width, image_.height) + " canvas");
  const size_t p = size_t(y) * size_t(image_.width) + size_t(x);
  return p < depth_.size() ? depth_[p] : INFINITY;
}

void Canvas::clear_depth() { depth_.assign(size_t(image_.width) * size_t(image_.height), INFINITY); }

DrawStats Canvas::draw_mesh(const Camera& camera, const Mesh& mesh, const MeshStyle& style) { return draw(camera, nullptr, mesh, style); }

DrawStats Canvas::draw_mesh(const Camera& camera, const View& view, const Mesh& world_mesh, const MeshStyle& style) {
  return draw(camera, &view, world_mesh, style);
}

DrawStats Canvas::draw(const Camera& camera, const View* view, const Mesh& mesh, const MeshStyle& style) {
  const int W = image_.width, H = image_.height;
  check_draw(camera, W, H, mesh);
  DrawStats stats;
  if (W == 0 || H == 0 || mesh.num_faces == 0) return stats;
  if (depth_.size() != size_t(W) * size_t(H)) clear_depth();
  const double near = std::max(1e-6, finite(style.near_clip) ? style.near_clip : 0.0);
  const float ambient = clamp01(style.ambient);
  const float opacity = clamp01(style.opacity);

  const CameraMesh cm(view, mesh, style.smooth, ambient);
  const Setup setup = screen_triangles(cm, camera, style, near, ambient, W, H);
  stats.triangles = int64_t(setup.triangles.size());
  if (setup.triangles.empty()) return stats;

  const bool opaque = opacity >= 1;
  if (!opaque) {
    const size_t n = size_t(W) * size_t(H);
    if (stamp_.size() != n) {
      stamp_.assign(n, 0);
      fragment_.assign(n, Color{0, 0, 0});
      draw_id_ = 0;
    }
    if (++draw_id_ == 0) {  // wrapped: forget every old stamp
      std::fill(stamp_.begin(), stamp_.end(), 0u);
      draw_id_ = 1;
    }
  }
  const Target target{W,       depth_.data(), image_.pixels.data(), opaque ? nullptr : fragment_.data(), opaque ? nullptr : stamp_.data(),
                      draw_id_};
  stats.fragments += raster_bands(setup.triangles, Bands(setup.triangles, H), W, H, style, opacity, target);
  return stats;
}

// ---- 2D drawing -------------------------------------------------------------------

void fill_circle(Image& im, Vec2 c, double radius, Color color, float opacity) {
  if (!finite(c.x) || !finite(c.y) || !finite(radius) || radius < 0 || im.empty()) return;
  const float a = clamp01(opacity);
  const double y0 = std::max(0.0, std::ceil(c.y - radius)), y1 = std::min(double(im.height - 1), std::floor(c.y + radius));
  for (double y = y0; y <= y1; ++y) {
    const double dy = std::fabs(y - c.y);
    const double rem = (radius - dy) * (radius + dy);  // r^2 - dy^2 without overflow
    if (rem < 0) continue;
    const double hw = std::sqrt(rem);
    blend_interval(im, int(y), c.x - hw, c.x + hw, color, a);
  }
}

namespace {

// The x for which lo <= s x + k <= hi, intersected into [*xlo, *xhi].
void clip_linear(double s, double k, double lo, double hi, double* xlo, double* xhi) {
  if (s == 0) {
    if (!(k >= lo && k <= hi)) *xlo = INFINITY, *xhi = -INFINITY;
    return;
  }
  double a = (lo - k) / s, b = (hi - k) / s;
  if (a > b) std::swap(a, b);
  *xlo = std::max(*xlo, a);
  *xhi = std::min(*xhi, b);
}

// Liang–Barsky: cuts segment ab to the box; false when nothing is left.
bool clip_segment(Vec2* a, Vec2* b, double xmin, double ymin, double xmax, double ymax) {
  const double dx = b->x - a->x, dy = b->y - a->y;
  if (!finite(dx) || !finite(dy)) return false;
  double t0 = 0, t1 = 1;
  const double p[4] = {-dx, dx, -dy, dy};
  const double q[4] = {a->x - xmin, xmax - a->x, a->y - ymin, ymax - a->y};
  for (int i = 0; i < 4; ++i) {
    if (p[i] == 0) {
      if (q[i] < 0) return false;
      continue;
    }
    const double t = q[i] / p[i];
    if (p[i] < 0)
      t0 = std::max(t0, t);
    else
      t1 = std::min(t1, t);
    if (t0 > t1) return false;
  }
  const Vec2 a0 = *a;
  *a = {a0.x + t0 * dx, a0.y + t0 * dy};
  *b = {a0.x + t1 * dx, a0.y + t1 * dy};
  return true;
}

}  // namespace

void draw_line(Image& im, Vec2 a, Vec2 b, double thickness, Color color, float opacity) {
  if (!finite(a.x) || !finite(a.y) || !finite(b.x) || !finite(b.y) || !finite(thickness) || im.empty()) return;
  const double r = std::max(1.0, thickness) / 2;
  if (!clip_segment(&a, &b, -r - 1, -r - 1, im.width + r, im.height + r)) return;
  const float alpha = clamp01(opacity);
  const double dx = b.x - a.x, dy = b.y - a.y, len = std::sqrt(dx * dx + dy * dy);
  const double y0 = std::max(0.0, std::ceil(std::min(a.y, b.y) - r));
  const double y1 = std::min(double(im.height - 1), std::floor(std::max(a.y, b.y) + r));
  for (double y = y0; y <= y1; ++y) {
    // The row's cut through the capsule: the hull of the two end discs and the band.
    double lo = INFINITY, hi = -INFINITY;
    for (const Vec2& e : {a, b}) {
      const double d = std::fabs(y - e.y);
      if (d > r) continue;
      const double hw = std::sqrt((r - d) * (r + d));
      lo = std::min(lo, e.x - hw), hi = std::max(hi, e.x + hw);
    }
    if (len > 0) {
      const double ux = dx / len, uy = dy / len;
      double xlo = -INFINITY, xhi = INFINITY;
      // Distance across the line: -uy (x - ax) + ux (y - ay); along it: ux (x - ax) + uy (y - ay).
      clip_linear(-uy, uy * a.x + ux * (y - a.y), -r, r, &xlo, &xhi);
      clip_linear(ux, -ux * a.x + uy * (y - a.y), 0, len, &xlo, &xhi);
      if (xlo <= xhi) lo = std::min(lo, xlo), hi = std::max(hi, xhi);
    }
    blend_interval(im, int(y), lo, hi, color, alpha);
  }
}

void fill_rect(Image& im, int x, int y, int w, int h, Color color, float opacity) {
  fill_rect64(im, x, y, int64_t(x) + std::max(0, w), int64_t(y) + std::max(0, h), color, clamp01(opacity));
}

void draw_keypoints(Image& im, const float* points, const float* confidence, int count, const std::vector<std::pair<int, int>>& edges,
                    const KeypointStyle& style) {
  if (count < 0 || (count > 0 && !points)) throw std::invalid_argument("render::draw_keypoints: bad point array");
  for (size_t e = 0; e < edges.size(); ++e) {
    const auto [i, j] = edges[e];
    if (i < 0 || j < 0 || i >= count || j >= count)
      throw std::invalid_argument("render::draw_keypoints: edge " + std::to_string(e) + " (" + std::to_string(i) + ", " +
                                  std::to_string(j) + ") is out of range for " + std::to_string(count) + " points");
  }
  auto shown = [&](int i) {
    const bool confident = !confidence || confidence[i] >= style.min_conf;  // false for NaN
    return confident && finite(points[2 * i]) && finite(points[2 * i + 1]);
  };
  auto at = [&](int i) { return Vec2{points[2 * i], points[2 * i + 1]}; };
  for (const auto& [i, j] : edges)
    if (shown(i) && shown(j)) draw_line(im, at(i), at(j), style.thickness, style.color);
  for (int i = 0; i < count; ++i)
    if (shown(i)) fill_circle(im, at(i), style.radius, style.color);
}

namespace {

// stb_easy_font reads its tables at c - 32 and c - 31: only printable ASCII is safe.
std::vector<char> printable(const std::string& text) {
  std::vector<char> s;
  s.reserve(text.size() + 1);
  for (char c : text) s.push_back(c == '\n' || (c >= 32 && c < 127) ? c : '?');
  s.push_back('\0');
  return s;
}

}  // namespace

TextSize text_size(const std::string& text, int scale) {
  std::vector<char> s = printable(text);
  const int k = std::max(1, scale);
  return {int(std::min<int64_t>(INT_MAX, int64_t(stb_easy_font_width(s.data())) * k)),
          int(std::min<int64_t>(INT_MAX, int64_t(stb_easy_font_height(s.data())) * k))};
}

void draw_text(Image& im, int x, int y, const std::string& text, Color color, int scale) {
  std::vector<char> s = printable(text);
  const int64_t k = std::max(1, scale);
  // One quad (4 vertices of 16 bytes) per segment; count the segments to size the buffer.
  size_t segments = 0;
  for (const char* c = s.data(); *c; ++c) {
    if (*c == '\n') continue;
    const int i = *c - 32;
    segments += size_t(stb_easy_font_charinfo[i + 1].h_seg - stb_easy_font_charinfo[i].h_seg) +
                size_t(stb_easy_font_charinfo[i + 1].v_seg - stb_easy_font_charinfo[i].v_seg);
  }
  if (segments == 0) return;
  if (segments > size_t(INT_MAX / 64 - 1)) throw std::invalid_argument("render::draw_text: text too long");
  std::vector<char> buffer(segments * 64 + 64);
  const int quads = stb_easy_font_print(0, 0, s.data(), nullptr, buffer.data(), int(buffer.size()));
  for (int q = 0; q < quads; ++q) {
    float v0[2], v2[2];  // the quad's first and third corners: top-left and bottom-right
    std::memcpy(v0, buffer.data() + size_t(q) * 64, sizeof v0);
    std::memcpy(v2, buffer.data() + size_t(q) * 64 + 32, sizeof v2);
    fill_rect64(im, x + k * int64_t(v0[0]), y + k * int64_t(v0[1]), x + k * int64_t(v2[0]), y + k * int64_t(v2[1]), color, 1);
  }
}

Image contact_sheet(const std::vector<Image>& tiles, int columns, Color background, int gap) {
  if (columns < 1) throw std::invalid_argument("render::contact_sheet: columns must be >= 1");
  if (gap < 0) throw std::invalid_argument("render::contact_sheet: gap must be >= 0");
  if (tiles.empty()) return Image();
  const int n = int(tiles.size()), cols = std::min(columns, n), rows = (n + cols - 1) / cols;
  int cw = 0, ch = 0;
  for (const Image& t : tiles) cw = std::max(cw, t.width), ch = std::max(ch, t.height);
  const int64_t W = int64_t(cols) * cw + int64_t(cols + 1) * gap, H = int64_t(rows) * ch + int64_t(rows + 1) * gap;
  if (W > INT_MAX || H > INT_MAX) throw std::invalid_argument("render::contact_sheet: sheet too large");
  Image sheet(int(W), int(H), background);
  for (int i = 0; i < n; ++i) {
    const Image& t = tiles[size_t(i)];
    const int r = i / cols, c = i % cols;
    sheet.paste(t, gap + c * (cw + gap) + (cw - t.width) / 2, gap + r * (ch + gap) + (ch - t.height) / 2);
  }
  return sheet;
}

}  // namespace render
