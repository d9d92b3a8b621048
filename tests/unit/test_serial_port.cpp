// The termios port over real pseudo-terminals: raw mode, baud rates, and every error kind.
#include <fcntl.h>
#include <stdlib.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <termios.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include <cstring>
#include <filesystem>
#include <string>

#include "hal/serial_port.hpp"

namespace avaloha::hal {
namespace {

// A pty pair: the test plays the servo side on the master.
struct Pty {
  int master = -1;
  std::string slave;
  Pty() {
    master = posix_openpt(O_RDWR | O_NOCTTY);
    grantpt(master);
    unlockpt(master);
    slave = ptsname(master);
  }
  ~Pty() {
    if (master >= 0) close(master);
  }
  void close_master() {
    close(master);
    master = -1;
  }
};

TEST(SerialPort, OpensRawAndPassesBinaryBothWays) {
  Pty pty;
  auto port = SerialPort::open(pty.slave, {});
  ASSERT_TRUE(port) << port.error().message;
  // Bytes a cooked tty would mangle: CR, NL, XON/XOFF, ^C, 0xFF.
  const std::uint8_t out[] = {0x0D, 0x0A, 0x11, 0x13, 0x03, 0xFF, 0x00, 0x7F};
  ASSERT_EQ(port->write_all(out, MonoClock::now() + std::chrono::milliseconds(100)),
            PortErrorKind::kNone);
  std::uint8_t got[8] = {};
  ASSERT_EQ(read(pty.master, got, sizeof got), 8);
  EXPECT_EQ(std::memcmp(got, out, 8), 0);
  ASSERT_EQ(write(pty.master, out, sizeof out), 8);
  std::uint8_t back[16] = {};
  std::size_t n = 0;
  while (n < 8) {
    const auto r = port->read_some(std::span(back + n, sizeof back - n),
                                   MonoClock::now() + std::chrono::milliseconds(200));
    ASSERT_EQ(r.error, PortErrorKind::kNone);
    n += r.bytes;
  }
  EXPECT_EQ(std::memcmp(back, out, 8), 0);
}

TEST(SerialPort, StandardAndCustomBaudRatesReadBack) {
  Pty pty;
  auto port = SerialPort::open(pty.slave, {});
  ASSERT_TRUE(port);
  for (std::uint32_t b : {57600u, 1000000u, 3000000u, 4000000u}) {
    ASSERT_EQ(port->set_baud(b), PortErrorKind::kNone) << b;
    EXPECT_EQ(port->actual_baud(), b);
  }
  // 4.5 Mbps has no Bxxx constant: termios2 BOTHER.
  ASSERT_EQ(port->set_baud(4500000), PortErrorKind::kNone);
  EXPECT_EQ(port->actual_baud(), 4500000u);
  EXPECT_EQ(port->baud(), 4500000u);
  EXPECT_EQ(port->set_baud(0), PortErrorKind::kBadBaud);
}

TEST(SerialPort, ReadTimesOutWithinItsBound) {
  Pty pty;
  auto port = SerialPort::open(pty.slave, {});
  ASSERT_TRUE(port);
  std::uint8_t buf[4];
  const auto t0 = MonoClock::now();
  const auto r = port->read_some(buf, t0 + std::chrono::milliseconds(20));
  const auto waited = MonoClock::now() - t0;
  EXPECT_EQ(r.error, PortErrorKind::kTimeout);
  EXPECT_EQ(r.bytes, 0u);
  EXPECT_GE(waited, std::chrono::milliseconds(19));
  EXPECT_LT(waited, std::chrono::seconds(2));  // bounded, not a hang
}

TEST(SerialPort, MissingDeviceNamesThePathAndTheFix) {
  auto port = SerialPort::open("/dev/ttyDXL_does_not_exist", {});
  ASSERT_FALSE(port);
  EXPECT_EQ(port.error().kind, PortErrorKind::kNotFound);
  EXPECT_NE(port.error().message.find("/dev/ttyDXL_does_not_exist"), std::string::npos);
  EXPECT_NE(port.error().message.find("udev"), std::string::npos);
}

TEST(SerialPort, NotATty) {
  auto port = SerialPort::open("/dev/null", {});
  ASSERT_FALSE(port);
  EXPECT_EQ(port.error().kind, PortErrorKind::kNotATty);
}

TEST(SerialPort, SecondOpenIsBusy) {
  Pty pty;
  auto first = SerialPort::open(pty.slave, {});
  ASSERT_TRUE(first);
  auto second = SerialPort::open(pty.slave, {});
  ASSERT_FALSE(second);
  EXPECT_EQ(second.error().kind, PortErrorKind::kBusy);
  EXPECT_NE(second.error().message.find("in use"), std::string::npos);
  first->close();
  EXPECT_TRUE(SerialPort::open(pty.slave, {}));  // released on close
}

TEST(SerialPort, WrongPermissionIsReportedAsSuch) {
  Pty pty;
  // Root ignores file modes, so try as an unprivileged user in a child process.
  ASSERT_EQ(chmod(pty.slave.c_str(), 0600), 0);
  const pid_t pid = fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    if (getuid() == 0 && setuid(65534) != 0) _exit(10);
    auto port = SerialPort::open(pty.slave, {});
    if (port) _exit(11);
    if (port.error().kind != PortErrorKind::kPermissionDenied) _exit(12);
    if (port.error().message.find("dialout") == std::string::npos) _exit(13);
    _exit(0);
  }
  int status = 0;
  waitpid(pid, &status, 0);
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 0) << "10 setuid failed, 11 opened, 12 wrong kind, 13 message";
}

TEST(SerialPort, VanishedDeviceIsDetectedOnReadAndWrite) {
  Pty pty;
  auto port = SerialPort::open(pty.slave, {});
  ASSERT_TRUE(port);
  pty.close_master();  // the adapter goes away
  std::uint8_t buf[4];
  const auto r = port->read_some(buf, MonoClock::now() + std::chrono::milliseconds(200));
  EXPECT_EQ(r.error, PortErrorKind::kVanished);
  const std::uint8_t out[] = {1, 2, 3};
  EXPECT_EQ(port->write_all(out, MonoClock::now() + std::chrono::milliseconds(200)),
            PortErrorKind::kVanished);
}

TEST(SerialPort, DrainCountsStaleBytes) {
  Pty pty;
  auto port = SerialPort::open(pty.slave, {});
  ASSERT_TRUE(port);
  const std::uint8_t junk[5] = {1, 2, 3, 4, 5};
  ASSERT_EQ(write(pty.master, junk, 5), 5);
  usleep(5000);
  EXPECT_EQ(port->drain_input(), 5u);
  EXPECT_EQ(port->drain_input(), 0u);
}

TEST(SerialPort, WireTime) {
  EXPECT_EQ(wire_time(59, 1000000), std::chrono::microseconds(590));
  EXPECT_EQ(wire_time(59, 4000000), std::chrono::nanoseconds(147500));
}

}  // namespace
}  // namespace avaloha::hal
