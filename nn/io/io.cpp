#include "nn/io/io.h"

#include "nn/io/inflate.h"

#include <algorithm>
#include <cerrno>
#include <cstdio>
#include <cstring>

#include <dirent.h>
#include <sys/stat.h>
#include <unistd.h>

namespace nn {

std::string read_file(const std::string& path) {
  FILE* f = std::fopen(path.c_str(), "rb");
  if (!f) throw IoError(path + ": cannot open: " + std::strerror(errno));
  struct stat st;
  if (fstat(fileno(f), &st) == 0 && S_ISDIR(st.st_mode)) {
    std::fclose(f);
    throw IoError(path + ": is a directory, expected a file");
  }
  std::string out;
  char buf[1 << 16];
  size_t n;
  while ((n = std::fread(buf, 1, sizeof buf, f)) > 0) out.append(buf, n);
  const bool bad = std::ferror(f) != 0;
  std::fclose(f);
  if (bad) throw IoError(path + ": read error");
  return out;
}

namespace {

std::string temporary_sibling(const std::string& path) { return path + ".tmp." + std::to_string(long(getpid())); }

// Writes bytes to path's temporary sibling, which it returns; nothing left on failure. A
// path that is no regular file is refused first (check_write_target).
std::string write_temporary(const std::string& path, const std::string& bytes) {
  check_write_target(path);
  const std::string tmp = temporary_sibling(path);
  FILE* f = std::fopen(tmp.c_str(), "wb");
  if (!f) throw IoError(path + ": cannot write: " + std::strerror(errno));
  const bool ok = std::fwrite(bytes.data(), 1, bytes.size(), f) == bytes.size();
  const bool closed = std::fclose(f) == 0;
  if (!ok || !closed) {
    std::remove(tmp.c_str());
    throw IoError(path + ": write failed (disk full?)");
  }
  return tmp;
}

}  // namespace

void check_write_target(const std::string& path) {
  struct stat st;
  if (stat(path.c_str(), &st) != 0) return;
  if (S_ISDIR(st.st_mode)) throw IoError(path + ": is a folder, not a file to write");
  // A device such as /dev/null or /dev/full, a pipe, a socket, or a link to one (/dev/stdout):
  // the rename would replace that node with a file (as root, /dev/null itself).
  if (!S_ISREG(st.st_mode))
    throw IoError(path + ": not a regular file (a device, pipe or socket), which is not replaced: give the path of a file");
}

void write_files_atomic(const std::vector<std::pair<std::string, std::string>>& files) {
  std::vector<std::string> written;  // the temporary siblings so far
  try {
    for (const auto& f : files) written.push_back(write_temporary(f.first, f.second));
  } catch (const IoError&) {
    for (const std::string& tmp : written) std::remove(tmp.c_str());
    throw;
  }
  for (size_t i = 0; i < files.size(); ++i)
    if (std::rename(written[i].c_str(), files[i].first.c_str()) != 0) {
      const int e = errno;
      for (size_t k = i; k < files.size(); ++k) std::remove(written[k].c_str());
      throw IoError(files[i].first + ": cannot replace: " + std::strerror(e));
    }
}

void write_file_atomic(const std::string& path, const std::string& bytes) {
  const std::string tmp = write_temporary(path, bytes);
  if (std::rename(tmp.c_str(), path.c_str()) != 0) {
    const int e = errno;
    std::remove(tmp.c_str());
    throw IoError(path + ": cannot replace: " + std::strerror(e));
  }
}

void make_dirs(const std::string& path) {
  if (path.empty()) return;
  for (size_t at = 1; at <= path.size(); ++at) {
    if (at != path.size() && path[at] != '/') continue;
    const std::string part = path.substr(0, at);
    struct stat st;
    if (stat(part.c_str(), &st) == 0) {
      if (!S_ISDIR(st.st_mode)) throw IoError(part + ": exists and is not a folder");
      continue;
    }
    if (mkdir(part.c_str(), 0777) != 0 && errno != EEXIST) throw IoError(part + ": cannot create folder: " + std::strerror(errno));
  }
}

std::string parent_dir(const std::string& path) {
  const size_t slash = path.rfind('/');
  return slash == std::string::npos ? "." : slash == 0 ? "/" : path.substr(0, slash);
}

void make_parent_dirs(const std::string& file) {
  if (file.find('/') != std::string::npos) make_dirs(parent_dir(file));
}

bool file_exists(const std::string& path) {
  struct stat st;
  return stat(path.c_str(), &st) == 0;
}

bool is_dir(const std::string& path) {
  struct stat st;
  return stat(path.c_str(), &st) == 0 && S_ISDIR(st.st_mode);
}

std::vector<std::string> list_dir(const std::string& dir) {
  DIR* d = opendir(dir.c_str());
  if (!d) throw IoError(dir + ": cannot open folder: " + std::strerror(errno));
  std::vector<std::string> names;
  while (const dirent* e = readdir(d)) {
    const std::string n = e->d_name;
    if (n != "." && n != "..") names.push_back(n);
  }
  closedir(d);
  std::sort(names.begin(), names.end());
  return names;
}

std::string resource_path(const std::string& rel) {
  if (rel.empty() || rel[0] == '/' || file_exists(rel)) return rel;
  char exe[4096];
  const ssize_t n = readlink("/proc/self/exe", exe, sizeof exe - 1);
  if (n <= 0) return rel;
  std::string dir(exe, size_t(n));
  for (size_t slash; (slash = dir.rfind('/')) != std::string::npos;) {
    dir.erase(slash);  // the executable's folder, then each parent ("" is the root)
    const std::string p = dir + "/" + rel;
    if (file_exists(p)) return p;
    if (dir.empty() || file_exists(dir + "/.git")) break;
  }
  return rel;
}

std::string number_text(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%g", v);
  return buf;
}

uint32_t crc32(const void* data, size_t n, uint32_t crc) {
  static uint32_t table[256];
  static const bool ready = [] {
    for (uint32_t i = 0; i < 256; ++i) {
      uint32_t c = i;
      for (int k = 0; k < 8; ++k) c = (c & 1) ? 0xEDB88320u ^ (c >> 1) : c >> 1;
      table[i] = c;
    }
    return true;
  }();
  (void)ready;
  const unsigned char* p = static_cast<const unsigned char*>(data);
  crc = ~crc;
  for (size_t i = 0; i < n; ++i) crc = table[(crc ^ p[i]) & 0xFF] ^ (crc >> 8);
  return ~crc;
}

std::string gunzip(const std::string& bytes, const std::string& source) {
  auto bad = [&](const char* what) { return IoError(source + ": not valid gzip data: " + what); };
  const unsigned char* p = reinterpret_cast<const unsigned char*>(bytes.data());
  const size_t n = bytes.size();
  if (n < 18 || p[0] != 0x1f || p[1] != 0x8b) throw bad("bad magic");
  if (p[2] != 8) throw bad("unknown compression method");
  const unsigned flags = p[3];
  size_t pos = 10;
  if (flags & 4) {  // FEXTRA
    if (pos + 2 > n) throw bad("truncated header");
    pos += 2 + size_t(p[pos] | (p[pos + 1] << 8));
  }
  for (unsigned bit : {8u, 16u}) {  // FNAME, FCOMMENT: zero-terminated
    if (flags & bit) {
      while (pos < n && p[pos] != 0) ++pos;
      ++pos;
    }
  }
  if (flags & 2) pos += 2;  // FHCRC
  if (pos + 8 > n) throw bad("truncated");
  const uint32_t want_crc = uint32_t(p[n - 8]) | uint32_t(p[n - 7]) << 8 | uint32_t(p[n - 6]) << 16 | uint32_t(p[n - 5]) << 24;
  const uint32_t want_len = uint32_t(p[n - 4]) | uint32_t(p[n - 3]) << 8 | uint32_t(p[n - 2]) << 16 | uint32_t(p[n - 1]) << 24;
  const std::string result = inflate_raw(p + pos, n - 8 - pos, want_len, source, nullptr, size_t(want_len) + (size_t(1) << 32));
  if (uint32_t(result.size()) != want_len || crc32(result.data(), result.size()) != want_crc) throw bad("CRC or length mismatch");
  return result;
}

}  // namespace nn
