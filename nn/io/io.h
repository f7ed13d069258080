// nn/io/io.h — whole-file reads and atomic writes, with messages that name the file.
#pragma once

#include <cstddef>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

namespace nn {

// An input or output problem; what() starts with the file's path.
struct IoError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

// The file's bytes; throws IoError ("PATH: cannot open: No such file or directory").
std::string read_file(const std::string& path);

// Writes to PATH.tmp.<pid> and renames it over PATH, so a reader never sees a half
// written file and an interrupted run leaves no partial output. Throws IoError.
void write_file_atomic(const std::string& path, const std::string& bytes);
// Several files (path, bytes) written together: each to its temporary sibling first, and
// renamed into place only when every one is written, so a failure (an unwritable folder, a
// full disk, a path that is a folder) leaves none of them new. Throws IoError naming the file.
void write_files_atomic(const std::vector<std::pair<std::string, std::string>>& files);
// Throws IoError naming path when an atomic write would not replace it: a folder, or no
// regular file (a device, pipe or socket, or a link to one); nothing for a regular file or
// a path that does not exist. The writes above check it; a program checks its output files
// with it before its work, so that such a target fails at once, not after the work.
void check_write_target(const std::string& path);

bool file_exists(const std::string& path);
bool is_dir(const std::string& path);
// The names of a folder's entries ("." and ".." left out), sorted; throws IoError
// ("DIR: cannot open folder: ...") when it cannot be read.
std::vector<std::string> list_dir(const std::string& dir);
// A shipped file or folder named relative to the repository root ("weights/...",
// "examples/demo"), so that the programs run from any working directory: rel itself when it
// exists from the working directory (or is absolute), else the first existing rel under the
// running executable's folder and its parents up to the repository root (the first with a
// .git entry), else rel unchanged, so that the error message names it.
std::string resource_path(const std::string& rel);
// Creates a folder and its parents (like mkdir -p); throws IoError naming it.
void make_dirs(const std::string& path);
// The folder that holds path: "a/b/c.json" -> "a/b", "c.json" -> ".", "/c" -> "/".
std::string parent_dir(const std::string& path);
// make_dirs of the folder that holds file ("a/b/c.json" -> "a/b"); nothing for a bare name.
void make_parent_dirs(const std::string& file);

// The decompressed content of a gzip member (RFC 1952); source names the data in
// messages. Throws IoError on a bad header, corrupt data or a CRC mismatch.
std::string gunzip(const std::string& bytes, const std::string& source);
// CRC-32 (IEEE 802.3, as zip and gzip use it).
uint32_t crc32(const void* data, size_t n, uint32_t crc = 0);

// A number as text: the shortest of %g's forms ("1.5", "0.001").
std::string number_text(double v);

}  // namespace nn
