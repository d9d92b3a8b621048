// termios2 custom baud rates; kept apart because <asm/termbits.h> and <termios.h> conflict.
#include <asm/termbits.h>
#include <sys/ioctl.h>

#include <cerrno>
#include <cstdint>

namespace avaloha::hal::detail {

int set_baud_termios2(int fd, std::uint32_t baud) noexcept {
  struct termios2 tio {};
  if (ioctl(fd, TCGETS2, &tio) != 0) return errno;
  tio.c_cflag &= ~static_cast<tcflag_t>(CBAUD);
  tio.c_cflag |= BOTHER;
  tio.c_ispeed = baud;
  tio.c_ospeed = baud;
  if (ioctl(fd, TCSETS2, &tio) != 0) return errno;
  struct termios2 back {};
  if (ioctl(fd, TCGETS2, &back) != 0) return errno;
  return back.c_ospeed == baud ? 0 : EINVAL;
}

int get_baud_termios2(int fd, std::uint32_t* baud) noexcept {
  struct termios2 tio {};
  if (ioctl(fd, TCGETS2, &tio) != 0) return errno;
  *baud = tio.c_ospeed;
  return 0;
}

}  // namespace avaloha::hal::detail
