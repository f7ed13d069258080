// nn/io/staged.cpp — output folders written to a temporary sibling and renamed into place.
#include "nn/io/staged.h"

#include <cerrno>
#include <csignal>
#include <cstdio>
#include <cstring>
#include <set>
#include <vector>

#include <ftw.h>
#include <sys/stat.h>
#include <unistd.h>

#include "nn/io/io.h"

namespace nn {

namespace {

// The folder's entries; none when it cannot be read (nothing to clean up there).
std::vector<std::string> entries(const std::string& dir) {
  try {
    return list_dir(dir);
  } catch (const IoError&) {
    return {};
  }
}

int remove_entry(const char* path, const struct stat*, int, struct FTW*) { return std::remove(path) == 0 ? 0 : -1; }

// The staging siblings of OUT ("out.tmp-123", "out.old-123") whose process is gone.
void remove_stale(const std::string& parent, const std::string& base) {
  for (const std::string& n : entries(parent)) {
    for (const char* tag : {".tmp-", ".old-"}) {
      const std::string prefix = base + tag;
      if (n.compare(0, prefix.size(), prefix) != 0 || n.size() == prefix.size()) continue;
      const std::string pid = n.substr(prefix.size());
      if (pid.find_first_not_of("0123456789") != std::string::npos || pid.size() > 9) continue;
      if (kill(pid_t(std::stol(pid)), 0) == 0 || errno != ESRCH) continue;  // alive (or not ours to judge)
      remove_tree(parent + "/" + n);
    }
  }
}

}  // namespace

void remove_tree(const std::string& path) {
  struct stat st;
  if (lstat(path.c_str(), &st) != 0) return;
  if (nftw(path.c_str(), remove_entry, 16, FTW_DEPTH | FTW_PHYS) != 0) throw IoError(path + ": cannot remove: " + std::strerror(errno));
}

StagedFolder::StagedFolder(const std::string& out) : target_(out) {
  while (target_.size() > 1 && target_.back() == '/') target_.pop_back();
  const size_t slash = target_.rfind('/');
  const std::string base = slash == std::string::npos ? target_ : target_.substr(slash + 1);
  const std::string parent = parent_dir(target_);
  if (target_.empty()) throw IoError("output folder: empty path");
  if (base.empty() || base == "." || base == "..") throw IoError(out + ": not a usable output folder name");
  struct stat st;
  if (stat(target_.c_str(), &st) == 0 && !S_ISDIR(st.st_mode)) throw IoError(target_ + ": exists and is not a folder");
  make_dirs(parent);
  remove_stale(parent, base);
  tmp_ = target_ + ".tmp-" + std::to_string(long(getpid()));
  remove_tree(tmp_);  // an earlier StagedFolder of this process that could not clean up
  if (mkdir(tmp_.c_str(), 0777) != 0)
    throw IoError(target_ + ": cannot write the output folder (its temporary sibling " + tmp_ + ": " + std::strerror(errno) + ")");
}

StagedFolder::~StagedFolder() {
  if (committed_) return;
  try {
    remove_tree(tmp_);
  } catch (const IoError&) {  // a destructor must not throw; the next run removes it as stale
  }
}

void StagedFolder::commit() {
  if (committed_) throw IoError(target_ + ": already committed");
  write_file_atomic(tmp_ + "/" + kMarker, "written completely\n");
  struct stat st;
  const bool replace = stat(target_.c_str(), &st) == 0;
  if (replace && !file_exists(target_ + "/" + kMarker)) {
    const std::vector<std::string> fresh = entries(tmp_);
    const std::set<std::string> ours(fresh.begin(), fresh.end());
    for (const std::string& n : entries(target_))
      if (!ours.count(n))
        throw IoError(target_ + ": holds \"" + n +
                      "\", which this program does not write: not replacing the folder (remove it or give another)");
  }
  const std::string old = target_ + ".old-" + std::to_string(long(getpid()));
  if (replace && std::rename(target_.c_str(), old.c_str()) != 0) throw IoError(target_ + ": cannot move aside: " + std::strerror(errno));
  if (std::rename(tmp_.c_str(), target_.c_str()) != 0) {
    const int e = errno;
    if (replace) std::rename(old.c_str(), target_.c_str());
    throw IoError(target_ + ": cannot rename into place: " + std::strerror(e));
  }
  committed_ = true;
  if (replace) remove_tree(old);
}

}  // namespace nn
