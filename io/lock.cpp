#include "io/lock.h"

#include <fcntl.h>
#include <fmt/format.h>
#include <sys/file.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

#include "io/error.h"

namespace mvis {

FileLock::FileLock(const std::string& path, Mode mode, const std::string& who, bool create) {
  fd_ = ::open(path.c_str(), create ? O_RDWR | O_CREAT | O_CLOEXEC : O_RDONLY | O_CLOEXEC, 0644);
  if (fd_ < 0) throw IoError(fmt::format("{}: cannot open to lock it: {}", path, std::strerror(errno)));
  if (::flock(fd_, (mode == Mode::Exclusive ? LOCK_EX : LOCK_SH) | LOCK_NB) != 0) {
    const int e = errno;
    ::close(fd_);
    fd_ = -1;
    if (e == EWOULDBLOCK)
      throw IoError(fmt::format("{}: in use by another mvis process ({} needs it {}); run one at a time", path, who,
                                mode == Mode::Exclusive ? "to itself" : "unchanged"));
    throw IoError(fmt::format("{}: cannot lock: {}", path, std::strerror(e)));
  }
}

FileLock::~FileLock() {
  if (fd_ >= 0) ::close(fd_);  // releases the lock
}

}  // namespace mvis
