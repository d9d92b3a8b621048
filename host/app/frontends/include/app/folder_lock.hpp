// An exclusive lock on an output folder for the life of the object, so that two runs of one
// command (collect, train) never write the same folder at once.
#pragma once

#include <filesystem>
#include <string>

namespace avaloha::app {

class FolderLock {
 public:
  // Locks `dir`/`name` (flock: the kernel drops it when the process ends, however it ends, so a
  // killed run never leaves the folder locked). Throws ConfigError "DIR is being <busy_with>
  // (pid N); wait for it to finish, or give this one another --out" when another holds it.
  FolderLock(const std::filesystem::path& dir, const std::string& name,
             const std::string& busy_with);
  ~FolderLock();
  FolderLock(const FolderLock&) = delete;
  FolderLock& operator=(const FolderLock&) = delete;

 private:
  int fd_ = -1;
};

}  // namespace avaloha::app
