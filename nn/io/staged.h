// nn/io/staged.h — an output folder that appears complete or not at all: the program writes
// into a temporary sibling (OUT.tmp-PID) and commit() renames it into place, replacing the
// folder an earlier run left there. A run that fails or is killed before commit() leaves
// the old folder as it was (the destructor removes the temporary; a killed run's
// temporary is removed by the next StagedFolder of the same output). docs/robustness.md.
#pragma once

#include <string>

namespace nn {

class StagedFolder {
 public:
  // Creates OUT's parents and the empty temporary OUT.tmp-PID, after removing the
  // temporaries of dead processes. Throws IoError naming OUT when OUT is empty, ends in
  // "." or "..", exists and is not a folder, or cannot be created.
  explicit StagedFolder(const std::string& out);
  ~StagedFolder();  // without commit(): removes the temporary and what was written into it
  StagedFolder(const StagedFolder&) = delete;
  StagedFolder& operator=(const StagedFolder&) = delete;

  const std::string& path() const { return tmp_; }  // where the files go until commit()
  const std::string& target() const { return target_; }
  // Writes the marker kMarker last, then puts the temporary in OUT's place: the old OUT is
  // renamed aside (OUT.old-PID), the new one renamed in, the old one removed. An old OUT
  // that holds no marker (not written by a StagedFolder) is replaced only when it is empty
  // or its entries are all among the new folder's, so that "--out $HOME" cannot delete
  // anything but the program's own files. Throws IoError naming OUT.
  void commit();

  static constexpr const char* kMarker = ".complete";

 private:
  std::string target_, tmp_;
  bool committed_ = false;
};

// Removes a file or a folder with everything in it (like rm -rf; no error when absent).
// Throws IoError naming the first entry that cannot be removed.
void remove_tree(const std::string& path);

}  // namespace nn
