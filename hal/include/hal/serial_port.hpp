// A termios serial port for a Dynamixel adapter (U2D2 / FTDI): raw, exclusive, bounded reads.
#pragma once

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <span>
#include <string>

#include "hal/expected.hpp"

namespace avaloha::hal {

using MonoClock = std::chrono::steady_clock;  // CLOCK_MONOTONIC on Linux
using MonoTime = MonoClock::time_point;

enum class PortErrorKind : std::uint8_t {
  kNone,
  kNotFound,          // no such device
  kBusy,              // another program holds it (TIOCEXCL or flock)
  kPermissionDenied,  // not in the dialout group, or a udev rule is missing
  kNotATty,           // the path is not a serial device
  kBadBaud,           // the driver refused the rate
  kVanished,          // the device went away (USB unplugged, pty closed)
  kTimeout,           // nothing arrived before the deadline
  kIo,                // any other system error
};

const char* port_error_name(PortErrorKind k) noexcept;

struct PortError {
  PortErrorKind kind = PortErrorKind::kNone;
  int sys_errno = 0;
  std::string message;  // names the device and says what to do
};

struct PortOptions {
  std::uint32_t baud = 1000000;
  bool exclusive = true;    // TIOCEXCL + flock, so a second program cannot interleave bytes
  bool low_latency = true;  // ASYNC_LOW_LATENCY: the FTDI driver then uses a 1 ms latency timer
};

// Result of a bounded read: bytes read, or why none were.
struct ReadResult {
  std::size_t bytes = 0;
  PortErrorKind error = PortErrorKind::kNone;
};

class SerialPort {
 public:
  static Expected<SerialPort, PortError> open(const std::string& path, const PortOptions& options);

  SerialPort(SerialPort&& other) noexcept;
  SerialPort& operator=(SerialPort&& other) noexcept;
  SerialPort(const SerialPort&) = delete;
  SerialPort& operator=(const SerialPort&) = delete;
  ~SerialPort();

  // Standard rates use Bxxx constants; others (e.g. 4.5 M) go through termios2 BOTHER.
  PortErrorKind set_baud(std::uint32_t baud) noexcept;
  std::uint32_t baud() const noexcept { return baud_; }
  // The speed the driver reports back (what another process, or a pty peer, sees).
  std::uint32_t actual_baud() const noexcept;

  // Writes everything or fails by `deadline`; realtime-safe (no allocation).
  PortErrorKind write_all(std::span<const std::uint8_t> data, MonoTime deadline) noexcept;
  // Returns as soon as at least one byte is available, or at `deadline`; realtime-safe.
  ReadResult read_some(std::span<std::uint8_t> buf, MonoTime deadline) noexcept;
  // Reads whatever is buffered without waiting and discards it; returns the count.
  std::size_t drain_input() noexcept;

  bool low_latency_active() const noexcept { return low_latency_; }
  // FTDI latency timer in ms from sysfs, or -1 when the device has none (pty, non-FTDI).
  int latency_timer_ms() const;
  const std::string& path() const noexcept { return path_; }
  int fd() const noexcept { return fd_; }
  bool is_open() const noexcept { return fd_ >= 0; }
  void close() noexcept;

 private:
  SerialPort(int fd, std::string path) : fd_(fd), path_(std::move(path)) {}

  int fd_ = -1;
  std::string path_;
  std::uint32_t baud_ = 0;
  bool low_latency_ = false;
};

// Wire time of `bytes` at `baud` with 10 bits per byte (8N1 plus start bit).
constexpr std::chrono::nanoseconds wire_time(std::size_t bytes, std::uint32_t baud) {
  return std::chrono::nanoseconds(static_cast<std::int64_t>(bytes) * 10'000'000'000LL / baud);
}

namespace detail {
// termios2 (BOTHER) lives in its own file: <asm/termbits.h> clashes with <termios.h>.
int set_baud_termios2(int fd, std::uint32_t baud) noexcept;
int get_baud_termios2(int fd, std::uint32_t* baud) noexcept;
}  // namespace detail

}  // namespace avaloha::hal
