// The bus driver against the firmware-sim executable over real pseudo-terminals.
#include <gtest/gtest.h>
#include <poll.h>
#include <signal.h>
#include <sys/syscall.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstring>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <thread>

#include "hal/serial_port.hpp"
#include "protocol/control_table.hpp"
#include "protocol/packet.hpp"
#include "support/fwsim_fixture.hpp"
#include "support/run_cli.hpp"

namespace avaloha::testing {
namespace {

namespace p = avaloha::protocol;
namespace fs = std::filesystem;
using hal::LinkStatus;
using namespace std::chrono_literals;

class BusOverPty : public ::testing::TestWithParam<bool> {
 protected:
  void SetUp() override {
    sim = start_fwsim({"--bus", "arm=vx300s"});
    ASSERT_TRUE(sim);
    bus = open_bus(sim->pty("arm"));
    ASSERT_TRUE(bus);
  }
  bool fast() const { return GetParam(); }
  std::unique_ptr<app::FirmwareSimProcess> sim;
  std::optional<hal::DxlBus> bus;
};

TEST_P(BusOverPty, ReadsAndWritesANineServoArm) {
  const auto all = id_range(1, 9);
  hal::ReadGroup state(all, p::reg::kPresentPosition, 4, fast());
  const std::vector<std::uint8_t> commanded = {1, 2, 4, 6, 7, 8, 9};
  hal::WriteGroup goals(commanded, p::reg::kGoalPosition, 4);
  for (auto id : commanded)
    ASSERT_TRUE(bus->write_value(id, p::reg::kTorqueEnable, 1, 1).ok());
  const std::int32_t target[] = {2300, 2200, 2100, 2000, 1900, 2400, 2500};
  for (std::size_t i = 0; i < commanded.size(); ++i)
    goals.set(i, target[i]);
  hal::TransactionSummary s;
  for (int k = 0; k < 50; ++k) {
    s = bus->transact(goals, state);
    std::this_thread::sleep_for(20ms);
  }
  ASSERT_TRUE(s.all_ok());
  EXPECT_EQ(s.ok, 9u);
  for (std::size_t i = 0; i < commanded.size(); ++i) {
    const auto idx = std::find(all.begin(), all.end(), commanded[i]) - all.begin();
    EXPECT_NEAR(state.value(static_cast<std::size_t>(idx), p::reg::kPresentPosition, 4), target[i],
                2)
        << "ID " << int{commanded[i]};
  }
  // Shadows 3 and 5 follow their masters 2 and 4 through the Secondary ID.
  EXPECT_NEAR(state.value(2, p::reg::kPresentPosition, 4), target[1], 2);
  EXPECT_NEAR(state.value(4, p::reg::kPresentPosition, 4), target[2], 2);
  EXPECT_EQ(bus->counters(5).ok, 50u);
}

TEST_P(BusOverPty, SilentServoKeepsTheOthersReplies) {
  hal::ReadGroup state(id_range(1, 9), p::reg::kPresentPosition, 4, fast());
  ASSERT_EQ(sim->command("silence arm 4").rfind("ok", 0), 0u);
  const auto s = bus->read(state);
  EXPECT_EQ(state.reply(3).link, LinkStatus::kTimeout);
  if (fast()) {
    // The combined packet ends at the silent servo: the leading segments survive.
    EXPECT_EQ(s.ok, 3u);
    for (int i = 0; i < 3; ++i)
      EXPECT_TRUE(state.reply(i).ok());
  } else {
    EXPECT_EQ(s.ok, 8u);
    EXPECT_TRUE(state.reply(8).ok());
  }
  EXPECT_EQ(bus->counters(4).timeout, 1u);
  ASSERT_EQ(sim->command("unsilence arm 4").rfind("ok", 0), 0u);
  EXPECT_TRUE(bus->read(state).all_ok());
  EXPECT_EQ(bus->counters(4).ok, 1u);
}

TEST_P(BusOverPty, CorruptReplyIsCorruptAndTheNextIsFine) {
  hal::ReadGroup state(id_range(1, 9), p::reg::kPresentPosition, 4, fast());
  ASSERT_EQ(sim->command("corrupt arm 1").rfind("ok", 0), 0u);
  const auto s = bus->read(state);
  EXPECT_GE(s.link_errors, 1u);
  std::size_t corrupt = 0;
  for (const auto& r : state.replies())
    corrupt += r.link == LinkStatus::kCorrupt;
  EXPECT_GE(corrupt, 1u);
  EXPECT_EQ(bus->parser_stats().bad_crc + (fast() ? 1u : 0u) >= 1u, true);
  EXPECT_TRUE(bus->read(state).all_ok());
}

TEST_P(BusOverPty, DroppedReplyIsATimeoutAndTheNextIsFine) {
  hal::ReadGroup state(id_range(1, 9), p::reg::kPresentPosition, 4, fast());
  ASSERT_EQ(sim->command("drop arm 1").rfind("ok", 0), 0u);
  const auto s = bus->read(state);
  EXPECT_EQ(s.link_errors, fast() ? 9u : 1u);
  EXPECT_EQ(state.reply(0).link, LinkStatus::kTimeout);
  EXPECT_TRUE(bus->read(state).all_ok());
}

INSTANTIATE_TEST_SUITE_P(SyncAndFastSync, BusOverPty, ::testing::Values(false, true),
                         [](const ::testing::TestParamInfo<bool>& tp) {
                           return tp.param ? "fast" : "sync";
                         });

class BusFaults : public ::testing::Test {
 protected:
  void SetUp() override {
    sim = start_fwsim({"--bus", "arm=vx300s"});
    ASSERT_TRUE(sim);
    bus = open_bus(sim->pty("arm"), 30);
    ASSERT_TRUE(bus);
  }
  std::unique_ptr<app::FirmwareSimProcess> sim;
  std::optional<hal::DxlBus> bus;
};

TEST_F(BusFaults, GarbageBeforeRepliesIsSkipped) {
  hal::ReadGroup state(id_range(1, 9), p::reg::kPresentPosition, 4, false);
  ASSERT_EQ(sim->command("garbage arm all 7").rfind("ok", 0), 0u);
  // Not a timing test: a generous margin, so a loaded CI machine cannot turn it into a timeout.
  bus.reset();
  bus = open_bus(sim->pty("arm"), 300);
  ASSERT_TRUE(bus);
  const auto s = bus->read(state);
  EXPECT_TRUE(s.all_ok());
  EXPECT_GE(bus->parser_stats().garbage_bytes, 9u * 7u - 9u);
}

TEST_F(BusFaults, DelayPastTheTimeoutIsATimeoutThenTheLateBytesAreDrained) {
  hal::ReadGroup state(id_range(1, 3), p::reg::kPresentPosition, 4, false);
  ASSERT_EQ(sim->command("delay arm 300 1").rfind("ok", 0), 0u);
  const auto t0 = hal::MonoClock::now();
  const auto s = bus->read(state);
  EXPECT_LT(hal::MonoClock::now() - t0, 250ms) << "the driver must not wait for the late reply";
  EXPECT_EQ(state.reply(0).link, LinkStatus::kTimeout);
  EXPECT_GE(s.link_errors, 1u);
  // Wait for the late reply to reach the port (however late a busy machine sends it); the next
  // read drains it and is whole.
  pollfd pending{bus->port().fd(), POLLIN, 0};
  ASSERT_EQ(::poll(&pending, 1, 30'000), 1) << "the late reply never came";
  EXPECT_TRUE(bus->read(state).all_ok());
  EXPECT_GT(bus->bus_counters().late_bytes, 0u);
}

TEST_F(BusFaults, HardwareErrorIsAServoErrorNotALinkError) {
  hal::ReadGroup state(id_range(1, 9), p::reg::kPresentPosition, 4, true);
  ASSERT_EQ(sim->command("hwerror arm 9 overload").rfind("ok", 0), 0u);
  const auto s = bus->read(state);
  EXPECT_EQ(s.link_errors, 0u);
  EXPECT_EQ(s.servo_errors, 1u);
  EXPECT_TRUE(state.reply(8).alert());
  EXPECT_TRUE(state.reply(8).link_ok());
  const auto hw = bus->read(9, p::reg::kHardwareErrorStatus, 1);
  ASSERT_TRUE(hw.link_ok());
  EXPECT_EQ(hw.data[0], p::hw_error::kOverload);
  EXPECT_EQ(bus->counters(9).alert, 2u);
  ASSERT_TRUE(bus->reboot(9).link_ok());
  // Deaf while it boots, as a real servo (ServoModel.ARebootedServoIsDeafWhileItBoots): the
  // next read waits for it.
  ASSERT_TRUE(bus->wait_until_answers(9));
  EXPECT_TRUE(bus->read(state).all_ok());
}

TEST_F(BusFaults, ServoRefusalIsReportedWithItsCode) {
  ASSERT_TRUE(bus->write_value(1, p::reg::kTorqueEnable, 1, 1).ok());
  const auto r = bus->write_value(1, p::reg::kReturnDelayTime, 1, 5);
  EXPECT_TRUE(r.link_ok());
  EXPECT_TRUE(r.servo_error());
  EXPECT_EQ(r.error & 0x7F, static_cast<int>(p::StatusError::kAccessError));
  EXPECT_EQ(bus->counters(1).servo_error, 1u);
}

TEST_F(BusFaults, UnpluggedPortIsPortLostThenReconnects) {
  // Use a stable symlink, as udev gives the real adapters.
  sim.reset();
  const std::string dir = ::testing::TempDir() + "/fwsim_links_" + std::to_string(getpid());
  sim = start_fwsim({"--bus", "arm=vx300s", "--link-dir", dir});
  ASSERT_TRUE(sim);
  bus = open_bus(dir + "/ttyDXL_arm", 30);
  ASSERT_TRUE(bus);
  hal::ReadGroup state(id_range(1, 9), p::reg::kPresentPosition, 4, false);
  ASSERT_TRUE(bus->read(state).all_ok());
  ASSERT_EQ(sim->command("unplug arm").rfind("ok", 0), 0u);
  const auto s = bus->read(state);
  EXPECT_TRUE(s.port_lost);
  EXPECT_EQ(state.reply(0).link, LinkStatus::kPortLost);
  EXPECT_TRUE(bus->port_lost());
  EXPECT_EQ(bus->bus_counters().port_lost, 1u);
  // While it is gone every transaction says so quickly.
  const auto t0 = hal::MonoClock::now();
  EXPECT_TRUE(bus->read(state).port_lost);
  EXPECT_LT(hal::MonoClock::now() - t0, 200ms);
  const auto replug = sim->command("replug arm");
  ASSERT_EQ(replug.rfind("ok", 0), 0u) << replug;
  bool back = false;
  for (int i = 0; i < 50 && !back; ++i) {
    std::this_thread::sleep_for(50ms);
    back = bus->read(state).all_ok();
  }
  EXPECT_TRUE(back);
  EXPECT_EQ(bus->bus_counters().reconnects, 1u);
}

TEST(ThreeArms, TwentyOneServosOnOneBus) {
  auto sim = start_fwsim({"--bus", "trio=three_arms"});
  ASSERT_TRUE(sim);
  auto bus = open_bus(sim->pty("trio"));
  ASSERT_TRUE(bus);
  const auto ids = id_range(1, 21);
  for (auto id : ids)
    ASSERT_TRUE(bus->write_value(id, p::reg::kTorqueEnable, 1, 1).ok());
  hal::WriteGroup goals(ids, p::reg::kGoalPosition, 4);
  for (std::size_t i = 0; i < ids.size(); ++i)
    goals.set(i, static_cast<std::int32_t>(1500 + 50 * i));
  for (bool fast : {false, true}) {
    hal::ReadGroup state(ids, p::reg::kPresentCurrent, 10, fast);
    hal::TransactionSummary s;
    for (int k = 0; k < 40; ++k) {
      s = bus->transact(goals, state);
      std::this_thread::sleep_for(20ms);
    }
    std::string why;
    for (const auto& r : state.replies()) {
      if (!r.ok())
        why += " ID " + std::to_string(r.id) + ": " + hal::link_status_name(r.link) + " error " +
               std::to_string(r.error) + ";";
    }
    ASSERT_TRUE(s.all_ok()) << (fast ? "fast" : "sync") << why;
    EXPECT_EQ(s.ok, 21u);
    for (std::size_t i = 0; i < ids.size(); ++i) {
      EXPECT_NEAR(state.value(i, p::reg::kPresentPosition, 4), 1500 + 50 * static_cast<int>(i), 2);
    }
  }
}

TEST(Scan, FactoryDefaultServoAnswersOnlyAtFactorySettings) {
  auto sim = start_fwsim({"--bus", "av=av7,factory=9"});
  ASSERT_TRUE(sim);
  auto bus = open_bus(sim->pty("av"), 20);
  ASSERT_TRUE(bus);
  EXPECT_EQ(bus->ping(9).link, LinkStatus::kTimeout);
  ASSERT_EQ(bus->set_baud(57600), hal::PortErrorKind::kNone);
  bus->timing().return_delay = 500us;
  const auto r = bus->ping(1);
  ASSERT_EQ(r.link, LinkStatus::kOk);
  EXPECT_EQ(r.model, 1020);  // the XM430 that replaces the pan servo
  std::array<hal::PingReply, 16> found{};
  EXPECT_EQ(bus->broadcast_ping(found, 100ms), 1u);
}

// Ctrl-C in a terminal goes to the foreground process group: firmware-sim, started by a host,
// is not in it, so the host stops it in order instead of writing to a pipe nobody reads.
TEST(FirmwareSimProcess, RunsInItsOwnProcessGroupAndADeadOneIsAnErrorNotASigpipe) {
  auto sim = start_fwsim({"--bus", "arm=vx300s"});
  ASSERT_TRUE(sim);
  EXPECT_EQ(::getpgid(sim->pid()), sim->pid());
  EXPECT_NE(::getpgid(sim->pid()), ::getpgid(0));
  ASSERT_EQ(::kill(sim->pid(), SIGKILL), 0);
  // Waits for its end without reaping it (the object reaps its own child).
  siginfo_t info{};
  ASSERT_EQ(::waitid(P_PID, static_cast<id_t>(sim->pid()), &info, WEXITED | WNOWAIT), 0);
  // With SIGPIPE's default action this process would end here.
  const auto answer = sim->command("status");
  EXPECT_EQ(answer.rfind("error", 0), 0u) << answer;
}

// firmware-sim's own inputs, as an adversarial user gives them (issue 18 item 11).
TEST(FirmwareSimInput, OutOfRangeCommandValuesAreRefusedByName) {
  auto sim = start_fwsim({"--bus", "arm=vx300s"});
  ASSERT_TRUE(sim);
  // Recorded hand moves (`play`) are checked whole before any is played.
  const auto dir =
      std::filesystem::temp_directory_path() / ("avaloha_fwsim_play_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  const std::string bad_play = (dir / "back.txt").string(), bad_bus = (dir / "bus.txt").string();
  std::ofstream(bad_play) << "10 arm 1 2048\n# a comment\n5 arm 1 2049\n";
  std::ofstream(bad_bus) << "10 leg 1 2048\n";
  struct Case {
    std::string line, says;
  };
  for (const Case& c : {
           Case{"garbage arm 1 -1", "garbage byte count must be 1..255, got -1"},
           Case{"garbage arm 1 100000", "garbage byte count must be 1..255"},
           Case{"delay arm -1", "delay milliseconds must be 0..10000, got -1"},
           Case{"delay arm 100 1e3", "expected a whole number for count"},
           Case{"drop arm -3", "count (N, all or rate=P) must be 1..1000000"},
           Case{"corrupt arm rate=abc", "rate must be a number in (0, 1], got 'abc'"},
           Case{"corrupt arm rate=0.5x", "rate must be a number in (0, 1]"},
           Case{"hand arm 1 99999999999", "hand ticks must be -1048575..1048575"},
           Case{"load arm 1 99999", "current must be -2047..2047"},
           Case{"unplug arm -5", "replug milliseconds must be 0..600000"},
           Case{"silence arm 300", "servo ID must be 0..252"},
           Case{"play", "play: give a file"},
           Case{"play moves.txt later", "play FILE [wait]: unknown 'later'"},
           Case{"play /nonexistent/moves.txt",
                "play: play file /nonexistent/moves.txt cannot be read (No such file"},
           Case{"play " + bad_play, ":3: t_ms must be >= 0 and must not go back"},
           Case{"play " + bad_bus, ":1: no bus named 'leg'"},
       }) {
    const auto answer = sim->command(c.line);
    EXPECT_EQ(answer.rfind("error", 0), 0u) << c.line << ": " << answer;
    EXPECT_NE(answer.find(c.says), std::string::npos) << c.line << ": " << answer;
  }
  EXPECT_EQ(sim->command("status").rfind("{", 0), 0u) << "still answering";
}

TEST(FirmwareSimInput, BadBusSpecsAndAFileInTheLinksPlaceAreRefusedByName) {
  struct Case {
    std::string bus, says;
  };
  for (const Case& c : {
           Case{"x=vx300s,factory=abc",
                "factory: expected a whole number for factory (a servo ID)"},
           Case{"x=vx300s,factory=300", "factory (a servo ID) must be 0..252, got 300"},
           Case{"x=vx300s,rdt=999", "rdt (2 us units) must be 0..254, got 999"},
           Case{"x=vx300s,baud=12", "12 is not a Dynamixel rate"},
           Case{"x=vx300s,colour=red", "unknown option"},
           Case{"../x=vx300s", "a bus name is letters, digits"},
       }) {
    const auto r =
        run_command(std::string(AVALOHA_FWSIM_EXE) + " --duration 0.01 --bus '" + c.bus + "'");
    EXPECT_EQ(r.code, 2) << c.bus << ": " << r.out;
    EXPECT_NE(r.out.find(c.says), std::string::npos) << c.bus << ": " << r.out;
  }
  const auto dir = fs::path(::testing::TempDir()) / ("fwsim_links_" + std::to_string(getpid()));
  fs::create_directories(dir);
  std::ofstream(dir / "ttyDXL_arm") << "someone's notes";
  const auto r = run_command(std::string(AVALOHA_FWSIM_EXE) + " --duration 0.01 --bus arm=vx300s " +
                             "--link-dir " + dir.string());
  EXPECT_EQ(r.code, 2) << r.out;
  EXPECT_NE(r.out.find("exists and is not a link"), std::string::npos) << r.out;
  std::ifstream kept(dir / "ttyDXL_arm");
  std::string text;
  std::getline(kept, text);
  EXPECT_EQ(text, "someone's notes") << "never deleted";
  fs::remove_all(dir);
}

// Waits (on firmware-sim's status replies, not on time) until the bus has counted `n` of `key`.
bool wait_for_count(app::FirmwareSimProcess& sim, const char* key, std::int64_t n) {
  for (int i = 0; i < 20000; ++i) {
    const auto st = nlohmann::json::parse(sim.command("status"), nullptr, false);
    if (!st.is_discarded() && st["status"][0][key].get<std::int64_t>() >= n) return true;
  }
  return false;
}
std::vector<std::uint8_t> ping(std::uint8_t id) {
  std::vector<std::uint8_t> out(16);
  out.resize(p::encode_ping(out, id).size);
  return out;
}
// SIGINT, then its exit (waited for without reaping it: the object reaps its own child).
bool ends_cleanly_on_sigint(app::FirmwareSimProcess& sim) {
  if (::kill(sim.pid(), SIGINT) != 0) return false;
  siginfo_t info{};
  if (::waitid(P_PID, static_cast<id_t>(sim.pid()), &info, WEXITED | WNOWAIT) != 0) return false;
  return info.si_code == CLD_EXITED && info.si_status == 0;
}
bool write_all(hal::SerialPort& port, const std::vector<std::uint8_t>& bytes) {
  return port.write_all(bytes, hal::MonoClock::now() + 5s) == hal::PortErrorKind::kNone;
}

// A reply held back by `delay` never holds up a command or a stop: `clear` is answered and the
// held replies go at once (the requests queued behind them too), SIGINT ends it.
TEST(FirmwareSimInput, ADelayHoldsUpNeitherACommandNorAStop) {
  auto sim = start_fwsim({"--bus", "arm=vx300s"});
  ASSERT_TRUE(sim);
  auto port = hal::SerialPort::open(sim->pty("arm"), {});
  ASSERT_TRUE(port) << port.error().message;
  ASSERT_EQ(sim->command("delay arm 10000 all").rfind("ok", 0), 0u);
  std::vector<std::uint8_t> burst;
  for (int i = 0; i < 100; ++i) {
    const auto one = ping(1);
    burst.insert(burst.end(), one.begin(), one.end());
  }
  ASSERT_TRUE(write_all(*port, burst));
  ASSERT_TRUE(wait_for_count(*sim, "delayed", 1)) << "the first reply is being held";
  // Before: the bus thread slept the 10 s out, so this timed out after 5 s ("did not answer"),
  // and the 99 pings behind it took 10 s each.
  EXPECT_EQ(sim->command("clear arm"), "ok clear arm");
  std::size_t got = 0;
  std::vector<std::uint8_t> buf(4096);
  const auto until = hal::MonoClock::now() + 20s;  // a bound for a hang, not a timing claim
  while (got < 100 * 14 && hal::MonoClock::now() < until) {
    got += port->read_some(buf, hal::MonoClock::now() + 200ms).bytes;
  }
  EXPECT_EQ(got, 100u * 14u) << "every ping answered (14-byte status packets)";
  ASSERT_EQ(sim->command("delay arm 10000 all").rfind("ok", 0), 0u);
  ASSERT_TRUE(write_all(*port, ping(1)));
  ASSERT_TRUE(wait_for_count(*sim, "delayed", 2));
  EXPECT_TRUE(ends_cleanly_on_sigint(*sim)) << "SIGINT ended it in a delay";
}

// Commands come as a pipe gives them: several lines in one write are each answered now, not
// when more input comes; half a line never holds up SIGTERM.
TEST(FirmwareSimInput, SeveralLinesInOneWriteAreAllAnsweredAndHalfALineBlocksNoStop) {
  auto sim = start_fwsim({"--bus", "arm=vx300s"});
  ASSERT_TRUE(sim);
  ASSERT_TRUE(sim->send("clear arm\r\n# a comment\nstatus\nclear arm\n"));
  EXPECT_EQ(sim->next_answer(), "ok clear arm");
  EXPECT_EQ(sim->next_answer().rfind("{", 0), 0u) << "status, the second line";
  EXPECT_EQ(sim->next_answer(), "ok clear arm") << "the third, with no more input";
  // A line longer than any command is refused once, and the next line is read as usual.
  ASSERT_TRUE(sim->send(std::string(70000, 'x') + "\nclear arm\n"));
  EXPECT_NE(sim->next_answer().find("longer than 64 KiB"), std::string::npos);
  EXPECT_EQ(sim->next_answer(), "ok clear arm");
  ASSERT_TRUE(sim->send("stat"));  // no newline
  ASSERT_EQ(::kill(sim->pid(), SIGTERM), 0);
  // Its exit as an event (a pidfd turns readable), bounded for a hang, not a timing claim.
  const int pidfd = static_cast<int>(::syscall(SYS_pidfd_open, sim->pid(), 0));
  ASSERT_GE(pidfd, 0) << std::strerror(errno);
  pollfd p{pidfd, POLLIN, 0};
  const bool ended = ::poll(&p, 1, 60'000) == 1;
  ::close(pidfd);
  ASSERT_TRUE(ended) << "firmware-sim did not end on SIGTERM with half a line on its stdin";
  siginfo_t info{};
  ASSERT_EQ(::waitid(P_PID, static_cast<id_t>(sim->pid()), &info, WEXITED | WNOWAIT), 0);
  EXPECT_EQ(info.si_code, CLD_EXITED);
  EXPECT_EQ(info.si_status, 0);
}

// A host that writes and never reads: the pty fills, the replies are lost as on a real adapter
// (counted), and firmware-sim still answers its commands and stops on SIGINT.
TEST(FirmwareSimInput, AHostThatNeverReadsNeitherWedgesNorBlocksAStop) {
  auto sim = start_fwsim({"--bus", "arm=vx300s"});
  ASSERT_TRUE(sim);
  auto port = hal::SerialPort::open(sim->pty("arm"), {});
  ASSERT_TRUE(port) << port.error().message;
  std::vector<std::uint8_t> burst;
  for (int i = 0; i < 400; ++i) {
    const auto one = ping(1);
    burst.insert(burst.end(), one.begin(), one.end());
  }
  for (int k = 0; k < 10; ++k)
    ASSERT_TRUE(write_all(*port, burst));  // 4000 pings, never read
  ASSERT_TRUE(wait_for_count(*sim, "overflowed", 1));
  EXPECT_TRUE(ends_cleanly_on_sigint(*sim));
}

// A host killed with SIGKILL leaves the pty marked exclusive (firmware-sim holds it open, so the
// kernel never resets it as it does a real port on its last close): the next host must get in.
TEST(FirmwareSimInput, APortLeftByAKilledHostOpensAgain) {
  auto sim = start_fwsim({"--bus", "arm=vx300s"});
  ASSERT_TRUE(sim);
  const auto pty = sim->pty("arm");
  int ready[2];
  ASSERT_EQ(::pipe(ready), 0);
  const pid_t host = ::fork();
  if (host == 0) {
    auto held = hal::SerialPort::open(pty, {});  // exclusive: flock + TIOCEXCL
    const char ok = held ? '1' : '0';
    (void)::write(ready[1], &ok, 1);
    ::pause();
    _exit(0);
  }
  char ok = 0;
  ASSERT_EQ(::read(ready[0], &ok, 1), 1);
  ASSERT_EQ(ok, '1');
  EXPECT_FALSE(hal::SerialPort::open(pty, {})) << "a live host holds it";
  ::kill(host, SIGKILL);
  ::waitpid(host, nullptr, 0);
  ::close(ready[0]);
  ::close(ready[1]);
  // Any command is answered by the bus's own thread after it has looked at the port.
  ASSERT_EQ(sim->command("clear arm"), "ok clear arm");
  auto again = hal::SerialPort::open(pty, {});
  EXPECT_TRUE(again) << (again ? "" : again.error().message);
}

}  // namespace
}  // namespace avaloha::testing
