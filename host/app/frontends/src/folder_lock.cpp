// The output folder's lock: flock on a file in it, with the holder's pid for the message.
#include "app/folder_lock.hpp"

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

#include "app/run_config.hpp"

namespace avaloha::app {

FolderLock::FolderLock(const std::filesystem::path& dir, const std::string& name,
                       const std::string& busy_with) {
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  const auto path = dir / name;
  fd_ = ::open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  if (fd_ < 0) throw ConfigError("cannot open " + path.string() + ": " + std::strerror(errno));
  if (::flock(fd_, LOCK_EX | LOCK_NB) != 0) {
    char pid[32] = {0};
    const auto n = ::pread(fd_, pid, sizeof pid - 1, 0);
    ::close(fd_);
    throw ConfigError(
        dir.string() + " is being " + busy_with +
        (n > 0 ? " (pid " + std::string(pid, static_cast<std::size_t>(n)) + ")" : std::string()) +
        "; wait for it to finish, or give this one another --out");
  }
  const auto me = std::to_string(::getpid());
  if (::ftruncate(fd_, 0) == 0 && ::pwrite(fd_, me.data(), me.size(), 0) < 0) {
    // The pid is only for the message of a second run; the lock holds without it.
  }
}

FolderLock::~FolderLock() {
  ::close(fd_);
}

}  // namespace avaloha::app
