#include "smpl/mocap/readers.h"

#include <algorithm>
#include <cctype>
#include <charconv>
#include <cmath>
#include <cstring>
#include <stdexcept>
#include <string_view>
#include <unordered_map>
#include <unordered_set>

#include <Eigen/Geometry>

#include "nn/io/io.h"
#include "smpl/rotation.h"

namespace mocap {

namespace {

constexpr double kDeg = M_PI / 180;
// Frames x joints above this is refused (1.4 GB of rotations): a corrupt or hostile
// file must not exhaust memory. Real clips are far below (10 min at 120 fps with 60
// joints is 4.3e6).
constexpr double kMaxJointFrames = 2e7;
// The longest BVH frame time read (seconds).
constexpr double kMaxFrameTime = 60;

// A token for an error message: non-printable bytes escaped, long text cut.
std::string printable(std::string_view s) {
  std::string r;
  for (size_t i = 0; i < s.size() && i < 40; ++i) {
    const unsigned char c = static_cast<unsigned char>(s[i]);
    if (c >= 32 && c < 127) {
      r += char(c);
    } else {
      static const char* hex = "0123456789abcdef";
      r += "\\x";
      r += hex[c >> 4];
      r += hex[c & 15];
    }
  }
  if (s.size() > 40) r += "...";
  return r;
}

bool iequals(std::string_view a, std::string_view b) {
  if (a.size() != b.size()) return false;
  for (size_t i = 0; i < a.size(); ++i)
    if (std::tolower(static_cast<unsigned char>(a[i])) != std::tolower(static_cast<unsigned char>(b[i]))) return false;
  return true;
}

// Blank within a line: every whitespace byte but the newline.
inline bool blank(char c) { return c == ' ' || c == '\t' || c == '\r' || c == '\v' || c == '\f'; }
inline bool space(char c) { return blank(c) || c == '\n'; }
// Where a file's text starts: after a UTF-8 byte-order mark (as Windows editors and some
// exporters save), which is no token ("expected HIERARCHY, found '\xef\xbb\xbfHIERARCHY'").
inline const char* text_start(const std::string& text) { return text.data() + (text.compare(0, 3, "\xEF\xBB\xBF") == 0 ? 3 : 0); }

[[noreturn]] void fail_at(const std::string& source, int line, const std::string& what) {
  throw nn::IoError(source + ":" + std::to_string(line) + ": " + what);
}

// A finite decimal number at p (before end): the end of its text, or nullptr (inf, nan
// and out-of-range values are not numbers here). Locale-independent.
const char* scan_number(const char* p, const char* end, double* out) {
  if (p < end && *p == '+') ++p;  // from_chars takes no '+'
  if (p >= end || !(std::isdigit(static_cast<unsigned char>(*p)) || *p == '-' || *p == '.')) return nullptr;
  const std::from_chars_result r = std::from_chars(p, end, *out);
  if (r.ec != std::errc() || !std::isfinite(*out)) return nullptr;
  return r.ptr;
}

// A number filling the whole token.
bool to_number(std::string_view tok, double* out) {
  const char* e = tok.data() + tok.size();
  return scan_number(tok.data(), e, out) == e && !tok.empty();
}

bool to_count(std::string_view tok, long long limit, long long* out) {
  if (tok.empty() || tok.size() > 12) return false;
  long long v = 0;
  for (char c : tok) {
    if (c < '0' || c > '9') return false;
    v = v * 10 + (c - '0');
  }
  if (v > limit) return false;
  *out = v;
  return true;
}

// Parses blank-separated numbers from [p, e) (a line, comment stripped) into out.
// Returns false at the first token that is not a finite number (*bad set to it).
bool line_numbers(const char* p, const char* e, std::vector<double>* out, std::string_view* bad) {
  while (true) {
    while (p < e && blank(*p)) ++p;
    if (p >= e) return true;
    const char* t = p;
    while (t < e && !blank(*t)) ++t;
    double v;
    if (scan_number(p, t, &v) != t) {
      *bad = std::string_view(p, size_t(t - p));
      return false;
    }
    out->push_back(v);
    p = t;
  }
}

char upper_axis(char c) { return char(std::toupper(static_cast<unsigned char>(c))); }

// The Acclaim order: "XYZ" with angles (ax, ay, az) about x, y, z is Rz(az) Ry(ay) Rx(ax).
Mat3 acclaim_rotation(const Vec3& angles, const char order[3]) {
  const char o[3] = {order[2], order[1], order[0]};
  const double a[3] = {angles(order[2] - 'X'), angles(order[1] - 'X'), angles(order[0] - 'X')};
  return smpl::euler_to_matrix(a, o);
}

std::string unique_name(const std::string& base, std::unordered_set<std::string>* used) {
  std::string name = base;
  for (int k = 2; used->count(name); ++k) name = base + std::to_string(k);
  used->insert(name);
  return name;
}

void check_size(const std::string& source, int line, double frames, double joints) {
  if (frames * std::max(1.0, joints) > kMaxJointFrames)
    fail_at(source, line,
            "too large: " + std::to_string((long long)frames) + " frames of " + std::to_string((long long)joints) + " joints (more than " +
                std::to_string((long long)kMaxJointFrames) + " joint-frames)");
}

// ---------------------------------------------------------------------------
// BVH

// Whitespace-separated tokens with line numbers; '#' and "//" start comments. The
// MOTION data is read straight from p_ / end_ / line_.
struct Tokens {
  Tokens(const std::string& text, const std::string& source) : p_(text_start(text)), end_(text.data() + text.size()), source_(source) {}

  [[noreturn]] void fail(const std::string& what) const { fail_at(source_, line_, what); }
  int line() const { return line_; }

  void skip() {
    while (p_ < end_) {
      if (*p_ == '\n') {
        ++line_;
        ++p_;
      } else if (blank(*p_)) {
        ++p_;
      } else if (*p_ == '#' || (*p_ == '/' && p_ + 1 < end_ && p_[1] == '/')) {
        while (p_ < end_ && *p_ != '\n') ++p_;
      } else {
        break;
      }
    }
  }
  // The next token, empty at the end of the text.
  std::string_view next() {
    skip();
    const char* b = p_;
    while (p_ < end_ && !space(*p_)) ++p_;
    return std::string_view(b, size_t(p_ - b));
  }
  std::string_view expect(const char* what) {
    const std::string_view t = next();
    if (t.empty()) fail(std::string("unexpected end of file, expected ") + what);
    return t;
  }
  double number(const char* what) {
    const std::string_view t = next();
    if (t.empty()) fail(std::string("unexpected end of file, expected ") + what);
    double v;
    if (!to_number(t, &v)) fail(std::string("expected ") + what + ", found '" + printable(t) + "'");
    return v;
  }
  // Moves to the start of the next line; anything but blanks or a comment before it is an error.
  void end_line(const char* after) {
    while (p_ < end_ && blank(*p_)) ++p_;
    if (p_ < end_ && *p_ == '#')
      while (p_ < end_ && *p_ != '\n') ++p_;
    if (p_ < end_ && *p_ != '\n') {
      const char* b = p_;
      while (p_ < end_ && !space(*p_)) ++p_;
      fail(std::string("unexpected '") + printable(std::string_view(b, size_t(p_ - b))) + "' after " + after);
    }
    if (p_ < end_) {
      ++p_;
      ++line_;
    }
  }

  const char* p_;
  const char* end_;
  const std::string& source_;
  int line_ = 1;
};

// Channel codes: 0..2 position x, y, z; 3..5 rotation x, y, z.
int channel_code(std::string_view t) {
  static const char* names[6] = {"Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation"};
  for (int k = 0; k < 6; ++k)
    if (iequals(t, names[k])) return k;
  return -1;
}

struct BvhJoint {
  std::string name;
  int parent = -1;
  Vec3 offset = Vec3::Zero();
  std::vector<int> channels;
  int first_channel = 0;  // index of its first value in a frame
  bool has_offset = false, has_channels = false, end_site = false;
  int line = 0;
};

// The BVH reader: the hierarchy's joints as they are read, then the clip they fill.
struct BvhReader {
  BvhReader(const std::string& text, const std::string& source, double scale) : tk(text, source), source(source), scale(scale) {}

  Tokens tk;
  const std::string& source;
  const double scale;
  std::vector<BvhJoint> js;
  int C = 0;               // channels, all joints
  std::vector<int> stack;  // open blocks
  std::unordered_set<std::string> names;
  Clip clip;
  bool joint_translations = false;

  // A joint (or End Site) whose '{' comes next.
  void open(const std::string& name, bool end_site) {
    BvhJoint j;
    j.name = name;
    j.parent = stack.empty() ? -1 : stack.back();
    j.end_site = end_site;
    j.line = tk.line();
    const std::string_view b = tk.next();
    if (b != "{")
      tk.fail("expected '{' after " + (end_site ? std::string("End Site") : "joint '" + printable(name) + "'") + ", found '" +
              printable(b) + "'");
    stack.push_back(int(js.size()));
    js.push_back(std::move(j));
  }

  // The count and names after CHANNELS.
  void channels(BvhJoint& cur) {
    if (cur.end_site) tk.fail("an End Site has no CHANNELS");
    if (cur.has_channels) tk.fail("second CHANNELS in '" + printable(cur.name) + "'");
    long long n;
    const std::string_view c = tk.expect("the channel count");
    if (!to_count(c, 1000, &n)) tk.fail("bad channel count '" + printable(c) + "'");
    for (long long k = 0; k < n; ++k) {
      const std::string_view ch = tk.expect("a channel name");
      const int code = channel_code(ch);
      if (code < 0)
        tk.fail("unknown channel '" + printable(ch) + "' (expected " + std::to_string(n) +
                " of Xposition Yposition Zposition Xrotation Yrotation Zrotation)");
      cur.channels.push_back(code);
    }
    cur.has_channels = true;
    cur.first_channel = C;  // frame values follow the order of the CHANNELS lines
    C += int(n);
  }

  // One keyword inside the block of the innermost open joint.
  void block_entry(std::string_view t) {
    BvhJoint& cur = js[size_t(stack.back())];
    if (t.empty()) {
      tk.fail("unexpected end of file inside '" + printable(cur.name) + "' (opened on line " + std::to_string(cur.line) + "): missing '}'");
    } else if (iequals(t, "OFFSET")) {
      if (cur.has_offset) tk.fail("second OFFSET in '" + printable(cur.name) + "'");
      for (int k = 0; k < 3; ++k) cur.offset(k) = tk.number("an OFFSET value");
      cur.has_offset = true;
    } else if (iequals(t, "CHANNELS")) {
      channels(cur);
    } else if (iequals(t, "JOINT")) {
      if (cur.end_site) tk.fail("a JOINT inside an End Site");
      const std::string_view n = tk.expect("a joint name");
      if (n == "{" || n == "}") tk.fail("JOINT without a name");
      if (!names.insert(std::string(n)).second) tk.fail("duplicate joint name '" + printable(n) + "'");
      open(std::string(n), false);
    } else if (iequals(t, "End")) {
      if (cur.end_site) tk.fail("an End Site inside an End Site");
      const std::string_view s = tk.next();
      if (!iequals(s, "Site")) tk.fail("expected 'Site' after 'End', found '" + printable(s) + "'");
      open(std::string(), true);
    } else if (t == "}") {
      if (!cur.has_offset)
        tk.fail("'" + printable(cur.end_site ? "End Site" : cur.name) + "' (line " + std::to_string(cur.line) + ") has no OFFSET");
      stack.pop_back();
    } else if (t == "{") {
      tk.fail("unexpected '{' (a JOINT or End Site keyword missing?)");
    } else if (iequals(t, "ROOT")) {
      tk.fail("ROOT inside a joint (missing '}'?)");
    } else if (iequals(t, "MOTION")) {
      tk.fail("MOTION inside the hierarchy: missing '}' for '" + printable(cur.name) + "' (line " + std::to_string(cur.line) + ")");
    } else {
      tk.fail("unexpected '" + printable(t) + "' in the hierarchy");
    }
  }

  // HIERARCHY up to the root's closing '}'; then the clip's joints.
  void hierarchy() {
    std::string_view t = tk.next();
    if (!iequals(t, "HIERARCHY")) tk.fail("expected HIERARCHY, found '" + printable(t) + "' (not a BVH file?)");
    t = tk.next();
    if (!iequals(t, "ROOT")) tk.fail("expected ROOT, found '" + printable(t) + "'");
    {
      const std::string_view n = tk.expect("the root's name");
      if (n == "{") tk.fail("ROOT without a name");
      names.insert(std::string(n));
      open(std::string(n), false);
    }
    while (!stack.empty()) block_entry(tk.next());

    // Names of the End Sites: "<parent>_end", numbered when taken.
    for (BvhJoint& j : js)
      if (j.end_site) j.name = unique_name(js[size_t(j.parent)].name + "_end", &names);

    clip.source = source;
    for (const BvhJoint& j : js) clip.joints.push_back(Joint{j.name, j.parent, j.offset * scale});
    for (size_t j = 1; j < js.size(); ++j)
      for (int c : js[j].channels) joint_translations |= c < 3;
  }

  // Each frame is converted as soon as it is read: G_j = G_parent Rl_j.
  void emit(const double* v) {
    const int J = int(js.size());
    const size_t base = clip.rotations.size();
    clip.rotations.resize(base + size_t(J));
    if (joint_translations) clip.translations.resize(base + size_t(J), Vec3::Zero());
    Mat3* G = clip.rotations.data() + base;
    for (int j = 0; j < J; ++j) {
      const BvhJoint& bj = js[size_t(j)];
      Mat3 R = Mat3::Identity();
      Vec3 tr = Vec3::Zero();
      for (size_t k = 0; k < bj.channels.size(); ++k) {
        const int c = bj.channels[k];
        const double x = v[bj.first_channel + int(k)];
        if (c < 3)
          tr(c) += x;
        else if (x != 0)
          R = R * smpl::axis_rotation(char('X' + c - 3), x * kDeg);
      }
      if (bj.parent < 0) {
        G[j] = R;
        clip.root_position.push_back((bj.offset + tr) * scale);
      } else {
        G[j] = G[bj.parent] * R;
        if (joint_translations) clip.translations[base + size_t(j)] = tr * scale;
      }
    }
  }

  // MOTION up to the frame time (t: its first token); returns the frame count.
  long long motion_header(std::string_view t, double* frame_time) {
    if (iequals(t, "ROOT")) tk.fail("a second ROOT is not supported");
    if (!iequals(t, "MOTION")) tk.fail("expected MOTION after the hierarchy, found '" + printable(t) + "'");
    t = tk.next();
    if (!iequals(t, "Frames:")) tk.fail("expected 'Frames:', found '" + printable(t) + "'");
    long long frames;
    const std::string_view n = tk.expect("the frame count");
    if (!to_count(n, 1000000000, &frames)) tk.fail("bad frame count '" + printable(n) + "'");
    t = tk.next();
    const std::string_view t2 = tk.next();
    if (!iequals(t, "Frame") || !iequals(t2, "Time:")) tk.fail("expected 'Frame Time:', found '" + printable(t) + "'");
    *frame_time = tk.number("the frame time (seconds)");
    if (!(*frame_time > 0)) tk.fail("the frame time must be positive");
    // A clip is sampled at least once a minute; longer frame times are corrupt numbers, and
    // resampling them would ask for absurd frame counts.
    if (*frame_time > kMaxFrameTime)
      tk.fail("the frame time " + nn::number_text(*frame_time) + " s is above " + nn::number_text(kMaxFrameTime) + " s");
    tk.end_line("the frame time");
    check_size(source, tk.line(), double(frames), double(js.size()));
    return frames;
  }

  // Frame f (from 0) of `frames` into row: its line, past blank and comment lines.
  void read_frame(long long f, long long frames, std::vector<double>* row) {
    const char*& p = tk.p_;
    const char* const end = tk.end_;
    int& line = tk.line_;
    // Skip blank and comment lines.
    while (true) {
      while (p < end && blank(*p)) ++p;
      if (p >= end)
        fail_at(source, line,
                "truncated: 'Frames: " + std::to_string(frames) + "' but the data ends after " + std::to_string(f) + " frames");
      if (*p == '#') {
        while (p < end && *p != '\n') ++p;
      }
      if (p < end && *p == '\n') {
        ++p;
        ++line;
        continue;
      }
      break;
    }
    int k = 0;
    while (true) {
      while (p < end && blank(*p)) ++p;
      if (p >= end || *p == '\n' || *p == '#') break;
      if (k == C)
        fail_at(source, line, "frame " + std::to_string(f + 1) + " has more than " + std::to_string(C) + " values (the channel count)");
      double v;
      const char* q = scan_number(p, end, &v);
      if (!q || (q < end && !space(*q) && *q != '#')) {
        const char* b = p;
        while (p < end && !space(*p)) ++p;
        fail_at(source, line,
                "frame " + std::to_string(f + 1) + ": value " + std::to_string(k + 1) + " is not a number: '" +
                    printable(std::string_view(b, size_t(p - b))) + "'");
      }
      (*row)[size_t(k)] = v;
      ++k;
      p = q;
    }
    if (k < C)
      fail_at(source, line,
              "frame " + std::to_string(f + 1) + " has " + std::to_string(k) + " values, expected " + std::to_string(C) +
                  " (the channel count)");
    while (p < end && *p != '\n') ++p;
    if (p < end) {
      ++p;
      ++line;
    }
  }

  // MOTION, if the text goes on: the header and the frames.
  void motion() {
    std::vector<double> row(static_cast<size_t>(C));
    long long frames = 0;
    double frame_time = 0;
    std::string_view t = tk.next();
    if (!t.empty()) {
      frames = motion_header(t, &frame_time);
      const size_t J = js.size();
      // A frame takes at least 2 bytes a value: no more room than the text can fill.
      const double room = C > 0 ? std::min<double>(double(frames), double(tk.end_ - tk.p_) / (2.0 * C) + 1) : double(frames);
      clip.rotations.reserve(size_t(room) * J);
      clip.root_position.reserve(size_t(room));
      if (joint_translations) clip.translations.reserve(size_t(room) * J);
      if (C == 0)
        for (long long f = 0; f < frames; ++f) emit(nullptr);
      for (long long f = 0; f < frames && C > 0; ++f) {
        read_frame(f, frames, &row);
        emit(row.data());
      }
      t = tk.next();
      if (!t.empty()) tk.fail("more data after the " + std::to_string(frames) + " frames that 'Frames:' announces: '" + printable(t) + "'");
    }

    clip.frames = int(frames);
    if (frame_time > 0) {
      clip.fps = 1 / frame_time;
      const double r = std::round(clip.fps);
      if (r >= 1 && std::fabs(clip.fps - r) <= 1e-4 * clip.fps) clip.fps = r;  // 0.00833333 s is 120 Hz
    }
  }
};

}  // namespace

Clip parse_bvh(const std::string& text, const std::string& source, double scale) {
  BvhReader r(text, source, scale);
  r.hierarchy();
  r.motion();
  return std::move(r.clip);
}

Clip read_bvh(const std::string& path, double scale) { return parse_bvh(nn::read_file(path), path, scale); }

// ---------------------------------------------------------------------------
// Clip

void Clip::pose(int frame, std::vector<Mat3>* global_rotations, std::vector<Vec3>* positions) const {
  if (frame < 0 || frame >= frames)
    throw std::out_of_range(source + ": frame " + std::to_string(frame) + " outside [0, " + std::to_string(frames) + ")");
  const size_t J = joints.size();
  const Mat3* G = rotations.data() + size_t(frame) * J;
  if (global_rotations) global_rotations->assign(G, G + J);
  if (!positions) return;
  positions->resize(J);
  const Vec3* t = translations.empty() ? nullptr : translations.data() + size_t(frame) * J;
  for (size_t j = 0; j < J; ++j) {
    const int q = joints[j].parent;
    if (q < 0) {
      (*positions)[j] = root_position[size_t(frame)];
    } else {
      const Vec3 o = t ? Vec3(joints[j].offset + t[j]) : joints[j].offset;
      (*positions)[j] = (*positions)[size_t(q)] + G[q] * o;
    }
  }
}

std::vector<Vec3> Clip::positions(int frame) const {
  std::vector<Vec3> p;
  pose(frame, nullptr, &p);
  return p;
}

std::vector<Vec3> Clip::rest_positions() const {
  std::vector<Vec3> p(joints.size());
  for (size_t j = 0; j < joints.size(); ++j) {
    const int q = joints[j].parent;
    p[j] = q < 0 ? joints[j].offset : Vec3(p[size_t(q)] + joints[j].offset);
  }
  return p;
}

int Clip::find(const std::string& name) const {
  for (size_t j = 0; j < joints.size(); ++j)
    if (joints[j].name == name) return int(j);
  return -1;
}

Clip Clip::resampled(double new_fps) const {
  if (!(new_fps > 0) || !std::isfinite(new_fps))
    throw std::invalid_argument(source + ": resampled: bad frame rate " + nn::number_text(new_fps) + " (must be positive)");
  if (!(fps > 0)) throw std::invalid_argument(source + ": resampled: the clip has no frame rate");
  Clip out;
  out.source = source;
  out.fps = new_fps;
  out.joints = joints;
  if (frames == 0) return out;
  const double n = std::floor(double(frames - 1) * new_fps / fps + 1e-9) + 1;
  if (n * std::max<double>(1, joints.size()) > kMaxJointFrames)
    throw std::invalid_argument(source + ": resampled at " + nn::number_text(new_fps) + " fps: " + nn::number_text(n) +
                                " frames would be too many");
  out.frames = int(n);
  const size_t J = joints.size();
  out.root_position.resize(size_t(out.frames));
  out.rotations.resize(size_t(out.frames) * J);
  if (!translations.empty()) out.translations.resize(size_t(out.frames) * J);
  for (int i = 0; i < out.frames; ++i) {
    const double s = double(i) * fps / new_fps;
    const double r = std::round(s);
    const size_t oi = size_t(i);
    if (std::fabs(s - r) <= 1e-9 * std::max(1.0, s) && r < frames) {
      const size_t k = size_t(r);
      out.root_position[oi] = root_position[k];
      std::copy_n(rotations.begin() + std::ptrdiff_t(k * J), J, out.rotations.begin() + std::ptrdiff_t(oi * J));
      if (!translations.empty())
        std::copy_n(translations.begin() + std::ptrdiff_t(k * J), J, out.translations.begin() + std::ptrdiff_t(oi * J));
      continue;
    }
    const size_t a = std::min(size_t(std::floor(s)), size_t(frames - 1));
    const size_t b = std::min(a + 1, size_t(frames - 1));
    const double w = std::min(1.0, std::max(0.0, s - double(a)));
    out.root_position[oi] = (1 - w) * root_position[a] + w * root_position[b];
    for (size_t j = 0; j < J; ++j) {
      const Eigen::Quaterniond qa(rotations[a * J + j]), qb(rotations[b * J + j]);
      out.rotations[oi * J + j] = qa.slerp(w, qb).toRotationMatrix();
      if (!translations.empty()) out.translations[oi * J + j] = (1 - w) * translations[a * J + j] + w * translations[b * J + j];
    }
  }
  return out;
}

// ---------------------------------------------------------------------------
// ASF / AMC

int Asf::find(const std::string& name) const {
  for (size_t b = 0; b < bones.size(); ++b)
    if (bones[b].name == name) return int(b);
  return -1;
}

namespace {

// Lines with their numbers, '#' comments stripped, split on blanks.
class Lines {
 public:
  explicit Lines(const std::string& text) : p_(text_start(text)), end_(text.data() + text.size()) {}
  // The next line's tokens; false at the end of the text.
  bool next(std::vector<std::string_view>* tokens) {
    if (p_ >= end_) return false;
    ++line_;
    const char* e = static_cast<const char*>(std::memchr(p_, '\n', size_t(end_ - p_)));
    if (!e) e = end_;
    const char* h = static_cast<const char*>(std::memchr(p_, '#', size_t(e - p_)));
    begin_ = p_;
    stop_ = h ? h : e;
    p_ = e < end_ ? e + 1 : end_;
    tokens->clear();
    for (const char* q = begin_; q < stop_;) {
      while (q < stop_ && blank(*q)) ++q;
      const char* b = q;
      while (q < stop_ && !blank(*q)) ++q;
      if (q > b) tokens->emplace_back(b, size_t(q - b));
    }
    return true;
  }
  int line() const { return line_; }

 private:
  const char* p_;
  const char* end_;
  const char* begin_ = nullptr;
  const char* stop_ = nullptr;
  int line_ = 0;
};

bool parse_dof(std::string_view t, Dof* d) {
  static const char* names[7] = {"rx", "ry", "rz", "tx", "ty", "tz", "l"};
  for (int k = 0; k < 7; ++k)
    if (iequals(t, names[k])) {
      *d = Dof(k);
      return true;
    }
  return false;
}

bool parse_order(std::string_view t, char out[3]) {
  if (t.size() != 3) return false;
  for (int k = 0; k < 3; ++k) {
    out[k] = upper_axis(t[size_t(k)]);
    if (out[k] < 'X' || out[k] > 'Z') return false;
  }
  return out[0] != out[1] && out[1] != out[2] && out[0] != out[2];
}

bool is_rotation(Dof d) { return d == Dof::RX || d == Dof::RY || d == Dof::RZ; }

// M from dof values in the Acclaim order: the first listed rotation is applied first.
Mat3 dof_rotation(const std::vector<Dof>& dofs, const double* v, double angle_unit) {
  Mat3 M = Mat3::Identity();
  for (size_t k = 0; k < dofs.size(); ++k)
    if (is_rotation(dofs[k])) M = smpl::axis_rotation(char('X' + int(dofs[k])), v[k] * angle_unit) * M;
  return M;
}

// How each joint of an ASF clip gets its rotation and extra translation.
struct AsfLayout {
  std::vector<int> rot_bone;   // per joint: the bone whose R is its G (-1: the root's)
  std::vector<int> end_joint;  // per bone: its joint
  std::vector<Mat3> C;         // per bone: the axis rotation
  Mat3 C_root = Mat3::Identity();
  Clip skeleton;
};

AsfLayout layout(const Asf& asf) {
  AsfLayout L;
  const int B = int(asf.bones.size());
  std::vector<std::vector<int>> children(size_t(B) + 1);  // [0]: the root's, [b + 1]: bone b's
  for (int b = 0; b < B; ++b) children[size_t(asf.bones[size_t(b)].parent + 1)].push_back(b);
  auto rotates = [&](int b) {
    for (Dof d : asf.bones[size_t(b)].dofs)
      if (is_rotation(d)) return true;
    return false;
  };
  const double m = asf.metres_per_unit;
  Clip& s = L.skeleton;
  s.source = asf.source;
  std::unordered_set<std::string> used;
  used.insert("root");
  for (const AsfBone& b : asf.bones) used.insert(b.name);
  s.joints.push_back(Joint{"root", -1, asf.root_position * m});
  L.rot_bone.push_back(children[0].size() == 1 ? children[0][0] : -1);
  L.end_joint.assign(size_t(B), -1);
  L.C.resize(size_t(B));
  L.C_root = acclaim_rotation(asf.root_orientation, asf.root_axis);
  for (int b = 0; b < B; ++b) {
    const AsfBone& bone = asf.bones[size_t(b)];
    L.C[size_t(b)] = acclaim_rotation(bone.axis, bone.axis_order);
    const int p = bone.parent;
    int start = p < 0 ? 0 : L.end_joint[size_t(p)];
    if (children[size_t(p + 1)].size() > 1 && rotates(b)) {
      s.joints.push_back(Joint{unique_name(bone.name + "_start", &used), start, Vec3::Zero()});
      L.rot_bone.push_back(b);
      start = int(s.joints.size()) - 1;
    }
    L.end_joint[size_t(b)] = int(s.joints.size());
    s.joints.push_back(Joint{bone.name, start, bone.direction * (bone.length * m)});
    const std::vector<int>& ch = children[size_t(b + 1)];
    L.rot_bone.push_back(ch.size() == 1 ? ch[0] : b);
  }
  return L;
}

// The ASF reader: line by line, section by section; the bones as they are listed, then
// ordered depth-first from the root by :hierarchy.
class AsfReader {
 public:
  AsfReader(const std::string& text, const std::string& source) : source_(source), lines_(text) {
    asf_.source = source;
    asf_.root_order = {Dof::TX, Dof::TY, Dof::TZ, Dof::RX, Dof::RY, Dof::RZ};
  }

  Asf read() {
    while (lines_.next(&tk_)) {
      if (tk_.empty()) continue;
      if (tk_[0][0] == ':' && !section_line()) continue;
      const std::string_view k = tk_[0];
      if (section_ == ":units") {
        units_line(k);
      } else if (section_ == ":root") {
        root_line(k);
      } else if (section_ == ":bonedata") {
        bone_line(k);
      } else if (section_ == ":hierarchy") {
        hierarchy_line(k);
      }
    }
    if (in_bone_) fail("end of file inside the bone begun on line " + std::to_string(raw_.back().line) + " (missing 'end')");
    if (in_hierarchy_) fail("end of file inside :hierarchy (missing 'end')");
    if (!bonedata_ && raw_.empty() && links_.empty() && section_.empty()) fail("no ASF sections (not an ASF file?)");
    order_bones();
    return std::move(asf_);
  }

 private:
  struct Raw {
    AsfBone bone;
    Vec3 axis_deg = Vec3::Zero();  // in the file's angle unit
    int line = 0;
    bool has_name = false;
  };

  [[noreturn]] void fail(const std::string& what) const { fail_at(source_, std::max(1, lines_.line()), what); }
  double num(size_t i, const char* what) const {
    if (i >= tk_.size()) fail(std::string("missing ") + what);
    double v;
    if (!to_number(tk_[i], &v)) fail(std::string("expected ") + what + ", found '" + printable(tk_[i]) + "'");
    return v;
  }
  Vec3 vec3(size_t i, const char* what) const { return Vec3(num(i, what), num(i + 1, what), num(i + 2, what)); }

  // A line that starts with ':' opens a section; false when nothing else is on it.
  bool section_line() {
    if (in_bone_)
      fail("'" + printable(tk_[0]) + "' inside a bone (missing 'end' for the bone begun on line " + std::to_string(raw_.back().line) + ")");
    if (in_hierarchy_) fail("'" + printable(tk_[0]) + "' inside :hierarchy (missing 'end')");
    section_ = std::string(tk_[0]);
    for (char& c : section_) c = char(std::tolower(static_cast<unsigned char>(c)));
    if (section_ == ":bonedata") bonedata_ = true;
    if (section_ == ":units" && tk_.size() >= 3) {  // ":units length 0.45" on one line
      tk_.erase(tk_.begin());
      return true;
    }
    return false;
  }

  void units_line(std::string_view k) {
    if (iequals(k, "length")) {
      const double u = num(1, "the length unit");
      if (!(u > 0)) fail("the length unit must be positive");
      asf_.metres_per_unit = 0.0254 / u;
    } else if (iequals(k, "angle")) {
      if (tk_.size() < 2) fail("missing the angle unit");
      if (iequals(tk_[1], "deg") || iequals(tk_[1], "degrees")) {
        asf_.degrees = true;
      } else if (iequals(tk_[1], "rad") || iequals(tk_[1], "radians")) {
        asf_.degrees = false;
      } else {
        fail("unknown angle unit '" + printable(tk_[1]) + "' (deg or rad)");
      }
    }
  }

  void root_line(std::string_view k) {
    if (iequals(k, "order")) {
      asf_.root_order.clear();
      for (size_t i = 1; i < tk_.size(); ++i) {
        Dof d;
        if (!parse_dof(tk_[i], &d) || d == Dof::L) fail("unknown root order entry '" + printable(tk_[i]) + "' (TX TY TZ RX RY RZ)");
        asf_.root_order.push_back(d);
      }
    } else if (iequals(k, "axis")) {
      if (tk_.size() < 2 || !parse_order(tk_[1], asf_.root_axis)) fail("expected a root axis order such as XYZ");
    } else if (iequals(k, "position")) {
      asf_.root_position = vec3(1, "a root position value");
    } else if (iequals(k, "orientation")) {
      root_orientation_ = vec3(1, "a root orientation value");
    }
  }

  void bone_line(std::string_view k) {
    if (!in_bone_) {
      if (!iequals(k, "begin")) fail("expected 'begin' of a bone, found '" + printable(k) + "'");
      in_bone_ = true;
      raw_.emplace_back();
      raw_.back().line = lines_.line();
      return;
    }
    Raw& r = raw_.back();
    if (iequals(k, "end")) {
      if (!r.has_name) fail("the bone begun on line " + std::to_string(r.line) + " has no name");
      in_bone_ = false;
    } else if (iequals(k, "begin")) {
      fail("'begin' inside a bone (missing 'end' for the bone begun on line " + std::to_string(r.line) + ")");
    } else if (iequals(k, "name")) {
      if (tk_.size() < 2) fail("missing the bone name");
      r.bone.name = std::string(tk_[1]);
      if (iequals(r.bone.name, "root")) fail("a bone may not be called 'root'");
      if (!index_.emplace(r.bone.name, int(raw_.size()) - 1).second) fail("duplicate bone '" + printable(r.bone.name) + "'");
      r.has_name = true;
    } else if (iequals(k, "direction")) {
      r.bone.direction = vec3(1, "a direction value");
      const double n = r.bone.direction.norm();
      if (n > 0) r.bone.direction /= n;
    } else if (iequals(k, "length")) {
      r.bone.length = num(1, "the bone length");
      if (r.bone.length < 0) fail("negative bone length");
    } else if (iequals(k, "axis")) {
      r.axis_deg = vec3(1, "an axis angle");
      if (tk_.size() >= 5 && !parse_order(tk_[4], r.bone.axis_order)) fail("bad axis order '" + printable(tk_[4]) + "' (such as XYZ)");
    } else if (iequals(k, "dof")) {
      r.bone.dofs.clear();
      for (size_t i = 1; i < tk_.size(); ++i) {
        Dof d;
        if (!parse_dof(tk_[i], &d)) fail("unknown dof '" + printable(tk_[i]) + "' (rx ry rz tx ty tz l)");
        r.bone.dofs.push_back(d);
      }
    }  // id, limits and their continuation lines, bodymass, cofmass: not needed
  }

  void hierarchy_line(std::string_view k) {
    if (!in_hierarchy_) {
      if (!iequals(k, "begin")) fail("expected 'begin' of the hierarchy, found '" + printable(k) + "'");
      if (hierarchy_done_) fail("a second hierarchy");
      in_hierarchy_ = true;
      return;
    }
    if (iequals(k, "end")) {
      in_hierarchy_ = false;
      hierarchy_done_ = true;
      return;
    }
    std::vector<std::string> kids;
    for (size_t i = 1; i < tk_.size(); ++i) kids.emplace_back(tk_[i]);
    links_.emplace_back(std::string(k), std::move(kids));
    link_lines_.push_back(lines_.line());
  }

  // The hierarchy: parents, then a depth-first order from the root.
  void order_bones() {
    const double au = asf_.degrees ? kDeg : 1.0;
    asf_.root_orientation = root_orientation_ * au;
    const int R = int(raw_.size());
    std::vector<int> parent(size_t(R), -2);  // -2: none yet, -1: the root
    std::vector<std::vector<int>> kids(size_t(R) + 1);
    for (size_t l = 0; l < links_.size(); ++l) {
      const std::string& pn = links_[l].first;
      int p = -1;
      if (!iequals(pn, "root")) {
        const auto it = index_.find(pn);
        if (it == index_.end()) fail_at(source_, link_lines_[l], "the hierarchy names an unknown bone '" + printable(pn) + "'");
        p = it->second;
      }
      for (const std::string& cn : links_[l].second) {
        const auto it = index_.find(cn);
        if (it == index_.end()) fail_at(source_, link_lines_[l], "the hierarchy names an unknown bone '" + printable(cn) + "'");
        const int c = it->second;
        if (parent[size_t(c)] != -2) fail_at(source_, link_lines_[l], "bone '" + printable(cn) + "' has a second parent in the hierarchy");
        parent[size_t(c)] = p;
        kids[size_t(p + 1)].push_back(c);
      }
    }
    std::vector<int> order, stack(kids[0].rbegin(), kids[0].rend());
    std::vector<int> new_index(size_t(R), -1);
    while (!stack.empty()) {
      const int b = stack.back();
      stack.pop_back();
      new_index[size_t(b)] = int(order.size());
      order.push_back(b);
      for (auto it = kids[size_t(b + 1)].rbegin(); it != kids[size_t(b + 1)].rend(); ++it) stack.push_back(*it);
    }
    for (int b = 0; b < R; ++b)
      if (new_index[size_t(b)] < 0)
        fail_at(source_, raw_[size_t(b)].line,
                "bone '" + printable(raw_[size_t(b)].bone.name) + "' is not connected to the root in :hierarchy");
    for (int b : order) {
      AsfBone bone = raw_[size_t(b)].bone;
      bone.axis = raw_[size_t(b)].axis_deg * au;
      bone.parent = parent[size_t(b)] < 0 ? -1 : new_index[size_t(parent[size_t(b)])];
      asf_.bones.push_back(std::move(bone));
    }
  }

  const std::string& source_;
  Asf asf_;
  Lines lines_;
  std::vector<std::string_view> tk_;
  std::string section_;
  std::vector<Raw> raw_;
  bool in_bone_ = false, in_hierarchy_ = false, hierarchy_done_ = false, bonedata_ = false;
  std::unordered_map<std::string, int> index_;  // bone name -> raw index
  Vec3 root_orientation_ = Vec3::Zero();
  std::vector<std::pair<std::string, std::vector<std::string>>> links_;
  std::vector<int> link_lines_;
};

}  // namespace

Asf parse_asf(const std::string& text, const std::string& source) { return AsfReader(text, source).read(); }

Asf read_asf(const std::string& path) { return parse_asf(nn::read_file(path), path); }

Clip asf_skeleton(const Asf& asf) { return layout(asf).skeleton; }

namespace {

// An AMC file's values: per frame, the root's in asf.root_order, then each bone's in its
// dof order (slot 0: the root, b + 1: bone b; first[slot]: where its values start).
struct AmcValues {
  std::vector<int> first;
  int V = 0;                   // values a frame
  std::vector<double> values;  // [frames, V]
  long long frames = 0;
  bool degrees = false;
};

// Reads the frames of an AMC text (joints: the clip's joint count, for the size limit).
AmcValues read_amc_values(const Asf& asf, const std::string& text, const std::string& source, size_t joints) {
  AmcValues a;
  const int B = int(asf.bones.size());
  a.first.resize(size_t(B) + 1);
  a.V = int(asf.root_order.size());
  a.first[0] = 0;
  for (int b = 0; b < B; ++b) {
    a.first[size_t(b) + 1] = a.V;
    a.V += int(asf.bones[size_t(b)].dofs.size());
  }
  const int V = a.V;
  std::unordered_map<std::string_view, int> index;  // name -> slot (0: root, b + 1: bone b)
  index.emplace("root", 0);
  for (int b = 0; b < B; ++b) index.emplace(asf.bones[size_t(b)].name, b + 1);

  a.degrees = asf.degrees;
  std::vector<char> seen(size_t(B) + 1);
  long long& frames = a.frames;
  long long last_number = 0;
  std::vector<double> nums;
  const char* p = text_start(text);
  const char* const end = text.data() + text.size();
  int line = 0;
  while (p < end) {
    ++line;
    const char* e = static_cast<const char*>(std::memchr(p, '\n', size_t(end - p)));
    if (!e) e = end;
    const char* next = e < end ? e + 1 : end;
    const char* h = static_cast<const char*>(std::memchr(p, '#', size_t(e - p)));
    if (h) e = h;
    while (p < e && blank(*p)) ++p;
    if (p >= e) {
      p = next;
      continue;
    }
    const char* t = p;
    while (t < e && !blank(*t)) ++t;
    const std::string_view name(p, size_t(t - p));
    if (name[0] == ':') {
      if (frames > 0) fail_at(source, line, "'" + printable(name) + "' after the first frame");
      if (iequals(name, ":DEGREES")) a.degrees = true;
      if (iequals(name, ":RADIANS")) a.degrees = false;
      p = next;
      continue;
    }
    long long number;
    if (std::isdigit(static_cast<unsigned char>(name[0]))) {
      if (!to_count(name, 2000000000, &number)) fail_at(source, line, "bad frame number '" + printable(name) + "'");
      const char* r = t;
      while (r < e && blank(*r)) ++r;
      if (r < e) fail_at(source, line, "unexpected text after the frame number");
      if (frames > 0 && number != last_number + 1)
        fail_at(source, line,
                "frame number " + std::to_string(number) + " follows " + std::to_string(last_number) + " (expected consecutive frames)");
      last_number = number;
      ++frames;
      check_size(source, line, double(frames), double(joints));
      a.values.resize(a.values.size() + size_t(V), 0.0);
      std::fill(seen.begin(), seen.end(), 0);
      p = next;
      continue;
    }
    if (frames == 0) fail_at(source, line, "bone data before the first frame number");
    const auto it = index.find(name);
    if (it == index.end()) fail_at(source, line, "bone '" + printable(name) + "' is not in the skeleton " + asf.source);
    const int slot = it->second;
    if (seen[size_t(slot)]) fail_at(source, line, "bone '" + printable(name) + "' given twice in frame " + std::to_string(last_number));
    seen[size_t(slot)] = 1;
    nums.clear();
    std::string_view bad;
    if (!line_numbers(t, e, &nums, &bad)) fail_at(source, line, "bone '" + printable(name) + "': not a number: '" + printable(bad) + "'");
    const size_t want = slot == 0 ? asf.root_order.size() : asf.bones[size_t(slot - 1)].dofs.size();
    if (nums.size() != want)
      fail_at(source, line,
              "bone '" + printable(name) + "' has " + std::to_string(nums.size()) + " values, its dof list has " + std::to_string(want));
    std::copy(nums.begin(), nums.end(), a.values.end() - V + a.first[size_t(slot)]);
    p = next;
  }
  return a;
}

}  // namespace

Clip parse_amc(const Asf& asf, const std::string& text, const std::string& source, double fps) {
  AsfLayout L = layout(asf);
  Clip clip = std::move(L.skeleton);
  clip.source = source;
  clip.fps = fps;
  const int B = int(asf.bones.size());
  const AmcValues a = read_amc_values(asf, text, source, clip.joints.size());
  const std::vector<int>& first = a.first;
  const long long frames = a.frames;

  // Bone rotations and translations per frame.
  const double au = a.degrees ? kDeg : 1.0, m = asf.metres_per_unit;
  const size_t J = clip.joints.size();
  clip.frames = int(frames);
  clip.root_position.resize(size_t(frames));
  clip.rotations.resize(size_t(frames) * J);
  bool moves = false;
  for (const AsfBone& b : asf.bones)
    for (Dof d : b.dofs) moves |= !is_rotation(d);
  if (moves) clip.translations.assign(size_t(frames) * J, Vec3::Zero());
  std::vector<Mat3> R(static_cast<size_t>(B));
  for (long long f = 0; f < frames; ++f) {
    const double* v = a.values.data() + size_t(f) * size_t(a.V);
    Vec3 tr = Vec3::Zero();
    for (size_t k = 0; k < asf.root_order.size(); ++k)
      if (!is_rotation(asf.root_order[k])) tr(int(asf.root_order[k]) - int(Dof::TX)) += v[k];
    clip.root_position[size_t(f)] = (asf.root_position + tr) * m;
    const Mat3 Rroot = L.C_root * dof_rotation(asf.root_order, v, au) * L.C_root.transpose();
    for (int b = 0; b < B; ++b) {
      const AsfBone& bone = asf.bones[size_t(b)];
      const Mat3& C = L.C[size_t(b)];
      const double* bv = v + first[size_t(b) + 1];
      const Mat3 M = dof_rotation(bone.dofs, bv, au);
      R[size_t(b)] = (bone.parent < 0 ? Rroot : R[size_t(bone.parent)]) * C * M * C.transpose();
      if (moves) {
        Vec3 t = Vec3::Zero();
        double l = 0;
        for (size_t k = 0; k < bone.dofs.size(); ++k) {
          const Dof d = bone.dofs[k];
          if (d == Dof::L)
            l += bv[k];
          else if (!is_rotation(d))
            t(int(d) - int(Dof::TX)) += bv[k];
        }
        // The end joint hangs from a joint whose G is R_b: t_b = R_b^-1 (R_parent C t) + l dir.
        clip.translations[size_t(f) * J + size_t(L.end_joint[size_t(b)])] = (C * M.transpose() * t + l * bone.direction) * m;
      }
    }
    Mat3* G = clip.rotations.data() + size_t(f) * J;
    for (size_t j = 0; j < J; ++j) G[j] = L.rot_bone[j] < 0 ? Rroot : R[size_t(L.rot_bone[j])];
  }
  return clip;
}

Clip read_amc(const Asf& asf, const std::string& amc_path, double fps) { return parse_amc(asf, nn::read_file(amc_path), amc_path, fps); }

}  // namespace mocap
