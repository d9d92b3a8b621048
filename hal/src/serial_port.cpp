#include "hal/serial_port.hpp"

#include <fcntl.h>
#include <linux/serial.h>
#include <poll.h>
#include <sys/file.h>
#include <sys/ioctl.h>
#include <termios.h>
#include <unistd.h>

#include <cerrno>
#include <climits>
#include <cstring>
#include <fstream>

namespace avaloha::hal {
namespace {

speed_t standard_speed(std::uint32_t baud) {
  switch (baud) {
    case 9600:
      return B9600;
    case 19200:
      return B19200;
    case 38400:
      return B38400;
    case 57600:
      return B57600;
    case 115200:
      return B115200;
    case 230400:
      return B230400;
    case 460800:
      return B460800;
    case 500000:
      return B500000;
    case 576000:
      return B576000;
    case 921600:
      return B921600;
    case 1000000:
      return B1000000;
    case 1152000:
      return B1152000;
    case 1500000:
      return B1500000;
    case 2000000:
      return B2000000;
    case 2500000:
      return B2500000;
    case 3000000:
      return B3000000;
    case 3500000:
      return B3500000;
    case 4000000:
      return B4000000;
    default:
      return B0;
  }
}

bool is_vanished_errno(int e) {
  return e == EIO || e == ENXIO || e == ENODEV || e == EBADF;
}

PortError make_error(PortErrorKind kind, int err, const std::string& path) {
  std::string what;
  switch (kind) {
    case PortErrorKind::kNotFound:
      what =
          "no such device; is the U2D2 plugged in and the udev rule installed "
          "(tools/udev/99-avaloha-dxl.rules)? For firmware-sim, check the path it printed";
      break;
    case PortErrorKind::kBusy:
      what =
          "the port is in use by another program (close Dynamixel Wizard or the other "
          "avaloha process)";
      break;
    case PortErrorKind::kPermissionDenied:
      what =
          "permission denied; add your user to the 'dialout' group (sudo usermod -aG dialout "
          "$USER, then log in again) or install the udev rule";
      break;
    case PortErrorKind::kNotATty:
      what = "not a serial device";
      break;
    case PortErrorKind::kBadBaud:
      what = "the driver refused the baud rate";
      break;
    case PortErrorKind::kVanished:
      what = "the device went away (USB unplugged?)";
      break;
    default:
      what = "cannot open";
      break;
  }
  std::string msg = path + ": " + what;
  if (err != 0) msg += " (" + std::string(std::strerror(err)) + ")";
  return PortError{kind, err, msg};
}

PortErrorKind kind_from_open_errno(int e) {
  switch (e) {
    case ENOENT:
    case ENODEV:
    case ENXIO:
      return PortErrorKind::kNotFound;
    case EACCES:
    case EPERM:
      return PortErrorKind::kPermissionDenied;
    case EBUSY:
    case EWOULDBLOCK:
      return PortErrorKind::kBusy;
    case ENOTTY:
      return PortErrorKind::kNotATty;
    default:
      return PortErrorKind::kIo;
  }
}

timespec remaining(MonoTime deadline) {
  const auto left = deadline - MonoClock::now();
  if (left <= MonoClock::duration::zero()) return {0, 0};
  const auto ns = std::chrono::duration_cast<std::chrono::nanoseconds>(left).count();
  return {static_cast<time_t>(ns / 1'000'000'000), static_cast<long>(ns % 1'000'000'000)};
}

}  // namespace

const char* port_error_name(PortErrorKind k) noexcept {
  switch (k) {
    case PortErrorKind::kNone:
      return "ok";
    case PortErrorKind::kNotFound:
      return "not found";
    case PortErrorKind::kBusy:
      return "busy";
    case PortErrorKind::kPermissionDenied:
      return "permission denied";
    case PortErrorKind::kNotATty:
      return "not a tty";
    case PortErrorKind::kBadBaud:
      return "bad baud rate";
    case PortErrorKind::kVanished:
      return "device vanished";
    case PortErrorKind::kTimeout:
      return "timeout";
    case PortErrorKind::kIo:
      return "I/O error";
  }
  return "?";
}

Expected<SerialPort, PortError> SerialPort::open(const std::string& path,
                                                 const PortOptions& options) {
  const int fd = ::open(path.c_str(), O_RDWR | O_NOCTTY | O_NONBLOCK | O_CLOEXEC);
  if (fd < 0) {
    const int e = errno;
    return unexpected(make_error(kind_from_open_errno(e), e, path));
  }
  SerialPort port(fd, path);
  if (!isatty(fd)) return unexpected(make_error(PortErrorKind::kNotATty, 0, path));
  if (options.exclusive) {
    // flock catches cooperating tools; TIOCEXCL makes further open()s fail with EBUSY.
    if (flock(fd, LOCK_EX | LOCK_NB) != 0) {
      const int e = errno;
      return unexpected(make_error(PortErrorKind::kBusy, e, path));
    }
    int excl = 0;
    if (ioctl(fd, TIOCGEXCL, &excl) == 0 && excl != 0) {
      return unexpected(make_error(PortErrorKind::kBusy, EBUSY, path));
    }
    ioctl(fd, TIOCEXCL);
  }
  termios tio{};
  if (tcgetattr(fd, &tio) != 0) {
    const int e = errno;
    return unexpected(make_error(kind_from_open_errno(e), e, path));
  }
  cfmakeraw(&tio);
  tio.c_cflag |= CLOCAL | CREAD;
  tio.c_cflag &= ~static_cast<tcflag_t>(CSTOPB | CRTSCTS | PARENB);
  tio.c_iflag &= ~static_cast<tcflag_t>(IXON | IXOFF | IXANY);
  // VMIN 1 with O_NONBLOCK: an empty read is EAGAIN, so a read of 0 bytes means hang-up.
  tio.c_cc[VMIN] = 1;
  tio.c_cc[VTIME] = 0;
  if (tcsetattr(fd, TCSANOW, &tio) != 0) {
    const int e = errno;
    return unexpected(make_error(PortErrorKind::kIo, e, path));
  }
  if (port.set_baud(options.baud) != PortErrorKind::kNone) {
    return unexpected(make_error(PortErrorKind::kBadBaud, EINVAL,
                                 path + " at " + std::to_string(options.baud) + " bps"));
  }
  if (options.low_latency) {
    serial_struct ss{};
    if (ioctl(fd, TIOCGSERIAL, &ss) == 0) {
      ss.flags |= ASYNC_LOW_LATENCY;
      port.low_latency_ = ioctl(fd, TIOCSSERIAL, &ss) == 0;
    }
  }
  tcflush(fd, TCIOFLUSH);
  return port;
}

SerialPort::SerialPort(SerialPort&& o) noexcept
    : fd_(o.fd_), path_(std::move(o.path_)), baud_(o.baud_), low_latency_(o.low_latency_) {
  o.fd_ = -1;
}

SerialPort& SerialPort::operator=(SerialPort&& o) noexcept {
  if (this != &o) {
    close();
    fd_ = o.fd_;
    path_ = std::move(o.path_);
    baud_ = o.baud_;
    low_latency_ = o.low_latency_;
    o.fd_ = -1;
  }
  return *this;
}

SerialPort::~SerialPort() {
  close();
}

void SerialPort::close() noexcept {
  if (fd_ >= 0) {
    ioctl(fd_, TIOCNXCL);
    ::close(fd_);
    fd_ = -1;
  }
}

PortErrorKind SerialPort::set_baud(std::uint32_t baud) noexcept {
  if (baud == 0) return PortErrorKind::kBadBaud;
  const speed_t s = standard_speed(baud);
  if (s != B0) {
    termios tio{};
    if (tcgetattr(fd_, &tio) != 0) return PortErrorKind::kIo;
    cfsetispeed(&tio, s);
    cfsetospeed(&tio, s);
    if (tcsetattr(fd_, TCSANOW, &tio) != 0) return PortErrorKind::kBadBaud;
  } else if (detail::set_baud_termios2(fd_, baud) != 0) {
    return PortErrorKind::kBadBaud;
  }
  baud_ = baud;
  return PortErrorKind::kNone;
}

std::uint32_t SerialPort::actual_baud() const noexcept {
  std::uint32_t b = 0;
  return detail::get_baud_termios2(fd_, &b) == 0 ? b : 0;
}

PortErrorKind SerialPort::write_all(std::span<const std::uint8_t> data,
                                    MonoTime deadline) noexcept {
  if (fd_ < 0) return PortErrorKind::kVanished;
  std::size_t done = 0;
  while (done < data.size()) {
    const ssize_t n = ::write(fd_, data.data() + done, data.size() - done);
    if (n > 0) {
      done += static_cast<std::size_t>(n);
      continue;
    }
    const int e = errno;
    if (n < 0 && e == EINTR) continue;
    if (n < 0 && e != EAGAIN)
      return is_vanished_errno(e) ? PortErrorKind::kVanished : PortErrorKind::kIo;
    pollfd p{fd_, POLLOUT, 0};
    const timespec ts = remaining(deadline);
    if (ts.tv_sec == 0 && ts.tv_nsec == 0) return PortErrorKind::kTimeout;
    const int r = ppoll(&p, 1, &ts, nullptr);
    if (r < 0 && errno != EINTR) return PortErrorKind::kIo;
    if (r > 0 && (p.revents & (POLLHUP | POLLERR | POLLNVAL))) return PortErrorKind::kVanished;
  }
  return PortErrorKind::kNone;
}

ReadResult SerialPort::read_some(std::span<std::uint8_t> buf, MonoTime deadline) noexcept {
  if (fd_ < 0) return {0, PortErrorKind::kVanished};
  for (;;) {
    const ssize_t n = ::read(fd_, buf.data(), buf.size());
    if (n > 0) return {static_cast<std::size_t>(n), PortErrorKind::kNone};
    if (n == 0) return {0, PortErrorKind::kVanished};  // hang-up on a tty
    const int e = errno;
    if (e == EINTR) continue;
    if (e != EAGAIN) {
      return {0, is_vanished_errno(e) ? PortErrorKind::kVanished : PortErrorKind::kIo};
    }
    const timespec ts = remaining(deadline);
    if (ts.tv_sec == 0 && ts.tv_nsec == 0) return {0, PortErrorKind::kTimeout};
    pollfd p{fd_, POLLIN, 0};
    const int r = ppoll(&p, 1, &ts, nullptr);
    if (r < 0 && errno != EINTR) return {0, PortErrorKind::kIo};
    if (r == 0) return {0, PortErrorKind::kTimeout};
    if (r > 0 && !(p.revents & POLLIN) && (p.revents & (POLLHUP | POLLERR | POLLNVAL))) {
      return {0, PortErrorKind::kVanished};
    }
  }
}

std::size_t SerialPort::drain_input() noexcept {
  if (fd_ < 0) return 0;
  std::uint8_t scratch[256];
  std::size_t total = 0;
  for (;;) {
    const ssize_t n = ::read(fd_, scratch, sizeof scratch);
    if (n <= 0) break;
    total += static_cast<std::size_t>(n);
  }
  return total;
}

int SerialPort::latency_timer_ms() const {
  char resolved[PATH_MAX];
  if (realpath(path_.c_str(), resolved) == nullptr) return -1;
  std::string name(resolved);
  name = name.substr(name.rfind('/') + 1);
  std::ifstream f("/sys/bus/usb-serial/devices/" + name + "/latency_timer");
  int ms = -1;
  if (f >> ms) return ms;
  return -1;
}

}  // namespace avaloha::hal
