// The headset page in a real browser: `avaloha teleop --browser` on the simulated robot, driven
// by Debian's chromium (headless, software GL) with Meta's IWER emulating a Quest 3
// (tests/browser/headset.mjs). The host is checked by what it recorded; the page by what it saw.
#include <arpa/inet.h>
#include <fcntl.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <poll.h>
#include <signal.h>
#include <spawn.h>
#include <sys/resource.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <avaloha_lcm/teleop_latency_t.hpp>
#include <chrono>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <lcm/lcm-cpp.hpp>
#include <memory>
#include <nlohmann/json.hpp>
#include <regex>
#include <string>
#include <vector>

#include "app/browser/certificate.hpp"
#include "host/episode_reader.hpp"
#include "host/kin/chain.hpp"
#include "support/run_cli.hpp"
#include "support/scratch.hpp"

extern char** environ;

namespace {

namespace fs = std::filesystem;
using avaloha::testing::run_command;
using avaloha::testing::scratch;
using avaloha::testing::scratch_path;
using nlohmann::json;
namespace kin = avaloha::kin;

// `avaloha teleop --browser` as a child, its output read line by line as it comes.
class Host {
 public:
  explicit Host(const std::vector<std::string>& args) {
    int fds[2];
    if (pipe(fds) != 0) return;
    posix_spawn_file_actions_t fa;
    posix_spawn_file_actions_init(&fa);
    posix_spawn_file_actions_adddup2(&fa, fds[1], 1);
    posix_spawn_file_actions_adddup2(&fa, fds[1], 2);
    posix_spawn_file_actions_addclose(&fa, fds[0]);
    std::vector<char*> argv;
    for (const auto& a : args)
      argv.push_back(const_cast<char*>(a.c_str()));
    argv.push_back(nullptr);
    if (posix_spawn(&pid_, argv[0], &fa, nullptr, argv.data(), environ) != 0) pid_ = -1;
    posix_spawn_file_actions_destroy(&fa);
    close(fds[1]);
    fd_ = fds[0];
  }
  ~Host() {
    if (pid_ > 0) {
      kill(pid_, SIGKILL);
      waitpid(pid_, nullptr, 0);
    }
    if (fd_ >= 0) close(fd_);
  }
  // Reads until a line matches (true) or the output ends or `bound` passes (false).
  bool wait_for(const std::regex& re, std::smatch& m, std::chrono::seconds bound) {
    const auto until = std::chrono::steady_clock::now() + bound;
    for (;;) {
      for (std::size_t nl; (nl = pending_.find('\n')) != std::string::npos;) {
        line_ = pending_.substr(0, nl);
        pending_.erase(0, nl + 1);
        out_ += line_ + "\n";
        if (std::regex_search(line_, m, re)) return true;
      }
      if (!read_some(until)) return false;
    }
  }
  // The rest of the output, then the exit code (-1: not within `bound`).
  int finish(std::chrono::seconds bound) {
    const auto until = std::chrono::steady_clock::now() + bound;
    while (read_some(until)) {
    }
    out_ += pending_;
    pending_.clear();
    if (std::chrono::steady_clock::now() >= until) return -1;
    int status = 0;
    waitpid(pid_, &status, 0);
    pid_ = -1;
    return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  }
  const std::string& output() const { return out_; }
  pid_t pid() const { return pid_; }

 private:
  bool read_some(std::chrono::steady_clock::time_point until) {
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(
        until - std::chrono::steady_clock::now());
    if (left.count() <= 0) return false;
    pollfd p{fd_, POLLIN, 0};
    if (poll(&p, 1, static_cast<int>(left.count())) <= 0) return false;
    char buf[4096];
    const ssize_t n = read(fd_, buf, sizeof buf);
    if (n <= 0) return false;
    pending_.append(buf, static_cast<std::size_t>(n));
    return true;
  }
  pid_t pid_ = -1;
  int fd_ = -1;
  std::string pending_, line_, out_;
};

// The page's driver; its JSON, or a failure naming what is missing.
json drive(const std::string& mode, const std::string& url, const std::string& extra = "") {
  const std::string dir = AVALOHA_BROWSER_TESTS;
  const auto r = run_command("cd " + dir + " && node headset.mjs " + mode + " '" + url + "' " +
                             extra + " 2>/dev/null");
  const auto start = r.out.find('{');
  if (start == std::string::npos) return {{"error", r.out}};
  const json j = json::parse(r.out.substr(start), nullptr, false);
  return j.is_discarded() ? json{{"error", r.out}} : j;
}

void expect_all_checks(const json& j) {
  ASSERT_TRUE(j.contains("checks")) << j.dump(1);
  for (const auto& [name, c] : j["checks"].items())
    EXPECT_TRUE(c["ok"].get<bool>()) << name << ": " << c["detail"].dump() << "\n"
                                     << j["notes"].dump(1);
}

std::string requirements() {
  if (!fs::exists("/usr/bin/chromium")) return "Debian's chromium (apt install chromium)";
  if (!fs::exists(fs::path(AVALOHA_BROWSER_TESTS) / "node_modules" / "playwright-core"))
    return std::string("the test's npm packages (cd ") + AVALOHA_BROWSER_TESTS + " && npm ci)";
  return "";
}

fs::path write_config(const fs::path& dir) {
  json c = {{"backend", "sim"},
            {"task", "peg_insertion"},
            {"seed", 3},
            {"controller",
             {{"type", "teleop"},
              {"teleop",
               {{"hands", "controllers"},
                {"head_clutch", "always"},
                {"browser",
                 {{"listen", "127.0.0.1"},
                  {"port", 0},
                  {"bitrate_kbps", 1500},
                  {"cert_dir", (dir / "cert").string()}}}}}}},
            {"ik", {{"position_integral", 0.2}}},
            {"cameras", {{"render", true}, {"width", 320}, {"height", 240}}},
            {"record", {{"episode", (dir / "episode_{n}.hdf5").string()}}},
            {"telemetry", {{"url", "memq://"}, {"log", (dir / "telemetry_{n}.lcmlog").string()}}},
            {"out", (dir / "run").string()}};
  std::ofstream(dir / "teleop.json") << c.dump(2);
  return dir / "teleop.json";
}

kin::JointVector row(const std::vector<double>& m, int joints, std::int64_t tick, int first,
                     int n) {
  kin::JointVector q(n);
  for (int j = 0; j < n; ++j)
    q[j] = m[static_cast<std::size_t>(tick * joints + first + j)];
  return q;
}

// `avaloha teleop --browser` on write_config in scratch folder NAME, and its page's URL ("" when
// it printed none within a minute: the host's output says why).
std::string serve(std::unique_ptr<Host>& host, const std::string& name, const std::string& token) {
  const fs::path dir = scratch(name);
  host = std::make_unique<Host>(std::vector<std::string>{AVALOHA_CLI_EXE, "teleop", "--browser",
                                                         "--config", write_config(dir).string(),
                                                         "--token", token});
  std::smatch m;
  if (!host->wait_for(std::regex(R"((https://localhost:\d+/\?token=\S+))"), m,
                      std::chrono::seconds(60)))
    return "";
  return m[1];
}

TEST(Browser, AnEmulatedQuestDrivesTheSimulatedRobotAndAClosedPageStopsItSafe) {
  if (const std::string missing = requirements(); !missing.empty())
    FAIL() << "this test needs " << missing << ": bash tools/bootstrap.sh deps installs both";
  const fs::path dir = scratch("xr");
  const fs::path config = write_config(dir);
  const std::string token = "test-token-0123456789abcdef";
  Host host({AVALOHA_CLI_EXE, "teleop", "--browser", "--config", config.string(), "--token", token,
             "--episodes", "3"});
  std::smatch m;
  ASSERT_TRUE(host.wait_for(std::regex(R"((https://localhost:\d+/\?token=\S+))"), m,
                            std::chrono::seconds(60)))
      << host.output();
  const std::string url = m[1];

  // Token and Origin, before any page: plain HTTPS requests.
  expect_all_checks(drive("refusals", url));

  // The operator's session: XR entered, video decoded with increasing ids, level head, A,
  // a head path the camera follows, a hand that moves engaged and holds released, B (saved),
  // a second page refused, A again, then the page closes mid-episode.
  const json xr = drive("xr", url, "--screenshot " + (dir / "xr.png").string());
  expect_all_checks(xr);
  EXPECT_TRUE(fs::exists(dir / "xr.png"));

  const int code = host.finish(std::chrono::seconds(60));
  EXPECT_EQ(code, 0) << host.output();
  EXPECT_NE(host.output().find("closed mid-episode: stopped safe"), std::string::npos)
      << host.output();
  EXPECT_NE(host.output().find("new: accept it once"), std::string::npos) << host.output();

  // Episode 1: saved by B; the camera turned with the head, the released hand held still.
  const avaloha::host::EpisodeReader e(dir / "episode_0.hdf5");
  EXPECT_EQ(e.text_attribute("teleop_phase"), "saved");
  ASSERT_GT(e.ticks(), 30);
  const kin::Chain middle = kin::Chain::builtin(kin::ArmId::kMiddle);
  const kin::Pose c0 = middle.fk(row(e.qpos(), e.joints(), 0, 14, 7), middle.ee_frame());
  const kin::Pose c1 =
      middle.fk(row(e.qpos(), e.joints(), e.ticks() - 1, 14, 7), middle.ee_frame());
  // The head turned 0.4 rad left (about the headset's up axis): the camera's heading (its x
  // axis, levelled) turned as much about the world's z.
  auto heading = [](const kin::Pose& p) { return std::atan2(p.rot(1, 0), p.rot(0, 0)); };
  EXPECT_NEAR(heading(c1) - heading(c0), 0.4, 0.08);

  // The input log: the ticks where the right grip was released after having been held.
  std::int64_t rows = 0;
  int cols = 0;
  const std::vector<double> log = e.matrix("teleop/messages", rows, cols);
  ASSERT_EQ(cols, 33);
  const auto first = static_cast<std::int64_t>(e.number_attribute("teleop_first_tick", -1));
  // Accepted messages only, and only after the grip was held: on a busy machine the messages
  // sent before the squeeze can be taken in the episode's first tick.
  std::int64_t released_from = -1, released_to = -1;
  double z_released_from = 0, z_released_to = 0;
  bool held = false;
  for (std::int64_t i = 0; i < rows; ++i) {
    const double grip = log[static_cast<std::size_t>(i * cols + 3 + 27)];  // grip_right
    const double z = log[static_cast<std::size_t>(i * cols + 3 + 18)];     // right_pz
    const auto tick = static_cast<std::int64_t>(log[static_cast<std::size_t>(i * cols)]) - first;
    const bool accepted = log[static_cast<std::size_t>(i * cols + 2)] == 0;  // rejection
    if (tick < 0 || tick >= e.ticks() || !accepted) continue;
    if (grip >= 0.5 && released_from < 0) held = true;
    if (grip < 0.5 && held) {
      if (released_from < 0) {
        released_from = tick;
        z_released_from = z;
      }
      released_to = tick;
      z_released_to = z;
    }
  }
  ASSERT_GE(released_from, 0) << "no released grip in the input log";
  EXPECT_LT(z_released_to - z_released_from, -0.1);  // the controller moved 12 cm forward
  const kin::Chain right = kin::Chain::builtin(kin::ArmId::kRight);
  const kin::Pose g0 = right.fk(row(e.action(), e.joints(), released_from, 7, 6), right.ee_frame());
  const kin::Pose g1 = right.fk(row(e.action(), e.joints(), released_to, 7, 6), right.ee_frame());
  EXPECT_LT((g1.pos - g0.pos).norm(), 0.002) << "the released hand followed the controller";
  const kin::Pose g_start = right.fk(row(e.action(), e.joints(), 0, 7, 6), right.ee_frame());
  EXPECT_GT((g0.pos - g_start.pos).norm(), 0.03) << "the engaged hand did not move";

  // Episode 2: started, then the page closed: stopped safe, what ran kept.
  const avaloha::host::EpisodeReader e2(dir / "episode_1.hdf5");
  EXPECT_EQ(e2.text_attribute("teleop_phase"), "input lost");
  EXPECT_GT(e2.ticks(), 0);
  EXPECT_FALSE(fs::exists(dir / "episode_2.hdf5"));

  // The page's latencies went beside the loop's telemetry, into each episode's own log.
  EXPECT_TRUE(fs::exists(dir / "telemetry_1.lcmlog")) << "the second episode's log";
  lcm::LogFile in((dir / "telemetry_0.lcmlog").string(), "r");
  ASSERT_TRUE(in.good());
  int summaries = 0, frames = 0, poses = 0, ticks = 0;
  double decoded_p50 = 0, bus_p50 = 0;
  std::int64_t last_tick_stamp = -1;
  std::string last_channel;
  while (const lcm::LogEvent* ev = in.readNextEvent()) {
    last_channel = ev->channel;
    if (ev->channel == "AVALOHA_JOINT_STATE") {
      ++ticks;
      last_tick_stamp = ev->timestamp;
    }
    if (ev->channel != "AVALOHA_TELEOP_LATENCY") continue;
    avaloha_lcm::teleop_latency_t t;
    ASSERT_EQ(t.decode(ev->data, 0, ev->datalen), ev->datalen);
    ++summaries;
    EXPECT_EQ(ev->timestamp, last_tick_stamp) << "stamped with the tick before it, in its place";
    EXPECT_EQ(t.codec, "h264");
    frames += t.frames;
    poses += t.poses;
    if (t.frames > 0) decoded_p50 = std::max(decoded_p50, t.capture_to_decoded_p50);
    if (t.poses > 0) bus_p50 = std::max(bus_p50, t.pose_sent_to_bus_p50);
  }
  EXPECT_GT(ticks, 0);
  EXPECT_EQ(last_channel, "AVALOHA_TELEOP_LATENCY") << "the episode's last partial second, last";
  EXPECT_GE(summaries, 1);
  EXPECT_GT(frames, 0);
  EXPECT_GT(poses, 0);
  EXPECT_GT(decoded_p50, 0.0);
  EXPECT_GT(bus_p50, 0.0);
}

// Shared control from the headset (issue 32): a driver (here the hold controller) commands; the
// right grip takes the right arm, and the page and the headset's own status panel say who
// commands each arm, before, during and after.
TEST(Browser, TheHeadsetShowsWhoCommandsAsAGripTakesAnArmFromTheDriverAndHandsItBack) {
  if (const std::string missing = requirements(); !missing.empty())
    FAIL() << "this test needs " << missing << ": bash tools/bootstrap.sh deps installs both";
  const fs::path dir = scratch("shared");
  json c = json::parse(std::ifstream(write_config(dir)));
  c["controller"]["type"] = "hold";
  c["controller"]["shared"] = true;
  c["ticks"] = 100000;  // ended by the page closing
  std::ofstream(dir / "shared.json") << c.dump(2);
  Host host({AVALOHA_CLI_EXE, "teleop", "--browser", "--config", (dir / "shared.json").string(),
             "--token", "test-token-shared-0123456789"});
  std::smatch m;
  ASSERT_TRUE(host.wait_for(std::regex(R"((https://localhost:\d+/\?token=\S+))"), m,
                            std::chrono::seconds(60)))
      << host.output();
  expect_all_checks(drive("shared", m[1], "--screenshot " + (dir / "shared.png").string()));
  EXPECT_TRUE(fs::exists(dir / "shared.png"));
  // The page closed: nobody could take over any more, so the robot stopped safe (the driver
  // does not go on unwatched); the episode kept says who commanded, tick by tick.
  EXPECT_EQ(host.finish(std::chrono::seconds(60)), 0) << host.output();
  EXPECT_NE(host.output().find("closed mid-episode: stopped safe"), std::string::npos)
      << host.output();
  const avaloha::host::EpisodeReader e(dir / "episode_0.hdf5");
  std::int64_t rows = 0;
  int cols = 0;
  const auto who = e.matrix("observations/intervention", rows, cols);
  ASSERT_EQ(cols, 3);
  std::array<int, 3> operated{};
  for (std::int64_t t = 0; t < rows; ++t)
    for (int a = 0; a < 3; ++a)
      operated[static_cast<std::size_t>(a)] += who[static_cast<std::size_t>(t * 3 + a)] > 0.5;
  EXPECT_EQ(operated[0], 0) << "the left arm stayed the driver's";
  EXPECT_GT(operated[1], 0) << "the right arm was the operator's while the grip was held";
  EXPECT_LT(operated[1], rows) << "and the driver's before and after";
}

TEST(Browser, WithoutWebRtcThePageFallsBackToJpegOverTheSocketAndSaysSo) {
  if (const std::string missing = requirements(); !missing.empty())
    FAIL() << "this test needs " << missing << ": bash tools/bootstrap.sh deps installs both";
  const fs::path dir = scratch("jpeg");
  const fs::path config = write_config(dir);
  Host host({AVALOHA_CLI_EXE, "teleop", "--browser", "--config", config.string(), "--token",
             "test-token-jpeg-0123456789"});
  std::smatch m;
  ASSERT_TRUE(host.wait_for(std::regex(R"((https://localhost:\d+/\?token=\S+))"), m,
                            std::chrono::seconds(60)))
      << host.output();
  // Desktop mode (no headset): the mouse turns the head; the video is JPEG frames.
  expect_all_checks(drive("desktop", m[1], "--jpeg --frames 15"));
  // Nothing started: the page gone ends the waiting session.
  EXPECT_EQ(host.finish(std::chrono::seconds(60)), 0) << host.output();
  EXPECT_NE(host.output().find("the headset page has gone"), std::string::npos) << host.output();
  EXPECT_FALSE(fs::exists(dir / "episode_0.hdf5"));
}

// A browser without an H.264 decoder for WebRTC (Firefox without its OpenH264 plugin) gets VP8,
// and the page says why (issue 29 item 5: it said "VP8" alone).
TEST(Browser, ABrowserWithoutH264OrWithoutWebGlIsServedAndToldWhy) {
  if (const std::string missing = requirements(); !missing.empty())
    FAIL() << "this test needs " << missing << ": bash tools/bootstrap.sh deps installs both";
  std::unique_ptr<Host> host;
  const std::string url = serve(host, "vp8", "test-token-vp8-0123456789");
  ASSERT_FALSE(url.empty()) << host->output();
  expect_all_checks(drive("desktop", url, "--codec vp8 --frames 10"));
  // A browser with WebGL off (issue 29 item 5: a black view and hundreds of TypeErrors): the
  // view drawn flat, said on the page, no page error.
  expect_all_checks(drive("desktop", url, "--no-webgl --frames 10"));
}

TEST(Browser, TwoUpgradesAtOneInstantGiveOnePageAndOneRefusal) {
  if (const std::string missing = requirements(); !missing.empty())
    FAIL() << "this test needs " << missing << ": bash tools/bootstrap.sh deps installs both";
  std::unique_ptr<Host> host;
  const std::string url = serve(host, "race", "test-token-race-0123456789");
  ASSERT_FALSE(url.empty()) << host->output();
  // Twenty trials of two TLS connections writing their upgrade in one turn of the client's
  // loop: one 101 and one 409 each time, never two pages.
  expect_all_checks(drive("race", url));
}

TEST(Browser, AServerOutOfFileDescriptorsAcceptsAgainOnceTheyAreFree) {
  if (const std::string missing = requirements(); !missing.empty())
    FAIL() << "this test needs " << missing << ": bash tools/bootstrap.sh deps installs both";
  const fs::path dir = scratch("emfile");
  Host host({AVALOHA_CLI_EXE, "teleop", "--browser", "--config", write_config(dir).string(),
             "--token", "test-token-emfile-0123456789"});
  std::smatch m;
  ASSERT_TRUE(host.wait_for(std::regex(R"((https://localhost:(\d+)/\?token=\S+))"), m,
                            std::chrono::seconds(60)))
      << host.output();
  const std::string url = m[1];
  const int port = std::stoi(m[2]);
  // The host's descriptor limit set 24 above what it has open now: a burst of connections
  // exhausts it, as 400 connects against `ulimit -n 256` did.
  int open_now = 0;
  for ([[maybe_unused]] const auto& e :
       fs::directory_iterator("/proc/" + std::to_string(host.pid()) + "/fd"))
    ++open_now;
  const rlimit low{static_cast<rlim_t>(open_now + 24), static_cast<rlim_t>(open_now + 24)};
  ASSERT_EQ(prlimit(host.pid(), RLIMIT_NOFILE, &low, nullptr), 0) << std::strerror(errno);
  std::vector<int> held;
  for (int i = 0; i < 120; ++i) {
    const int fd = socket(AF_INET, SOCK_STREAM, 0);
    ASSERT_GE(fd, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_port = htons(static_cast<std::uint16_t>(port));
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    ASSERT_EQ(connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a), 0) << std::strerror(errno);
    held.push_back(fd);
  }
  std::smatch said;
  ASSERT_TRUE(host.wait_for(std::regex("cannot accept a connection \\(([^)]*)\\)"), said,
                            std::chrono::seconds(60)))
      << host.output();
  EXPECT_EQ(said[1], "Too many open files");
  for (const int fd : held)
    close(fd);
  // The same server takes the page, its script and its socket again.
  expect_all_checks(drive("refusals", url));
  EXPECT_TRUE(host.wait_for(std::regex("accepts connections again"), said, std::chrono::seconds(5)))
      << host.output();
}

// The pair made once is reused; a key that others can read is refused, as ssh refuses one.
TEST(Browser, APrivateKeyOthersCanReadIsRefusedNotReused) {
  const fs::path dir = scratch("key_mode");
  const auto made = avaloha::app::browser::ensure_certificate((dir / "cert").string(), {});
  EXPECT_TRUE(made.created);
  EXPECT_EQ(fs::status(made.key_file).permissions() & fs::perms::all,
            fs::perms::owner_read | fs::perms::owner_write);
  EXPECT_FALSE(avaloha::app::browser::ensure_certificate((dir / "cert").string(), {}).created);
  fs::permissions(made.key_file, fs::perms::owner_read | fs::perms::owner_write |
                                     fs::perms::group_read | fs::perms::others_read);
  try {
    (void)avaloha::app::browser::ensure_certificate((dir / "cert").string(), {});
    ADD_FAILURE() << "a 0644 key was reused";
  } catch (const std::exception& e) {
    EXPECT_NE(std::string(e.what()).find("the headset's private key " + made.key_file +
                                         " can be read by others (mode 0644): chmod 600 it"),
              std::string::npos)
        << e.what();
  }
}

TEST(Browser, BadBrowserSettingsAreOneLineErrorsNamingTheKey) {
  const fs::path dir = scratch("bad");
  const fs::path config = write_config(dir);
  auto r = avaloha::testing::run_avaloha("teleop --browser --config " + config.string() +
                                         " --token short");
  EXPECT_NE(r.code, 0);
  EXPECT_NE(r.out.find("at least 16 characters"), std::string::npos) << r.out;
  r = avaloha::testing::run_avaloha("teleop --browser --config " + config.string() +
                                    " --listen 300.1.1.1");
  EXPECT_NE(r.code, 0);
  EXPECT_NE(r.out.find("--listen 300.1.1.1 is not an IP address"), std::string::npos) << r.out;
  r = avaloha::testing::run_avaloha("teleop --config " + config.string() + " --port 9000");
  EXPECT_NE(r.code, 0);
  EXPECT_NE(r.out.find("go with --browser"), std::string::npos) << r.out;
  json c = json::parse(std::ifstream(config));
  c["controller"]["teleop"]["browser"]["codec"] = "h265";
  std::ofstream(dir / "h265.json") << c.dump();
  r = avaloha::testing::run_avaloha("teleop --browser --config " + (dir / "h265.json").string());
  EXPECT_NE(r.code, 0);
  EXPECT_NE(r.out.find("'codec' must be h264 or vp8"), std::string::npos) << r.out;
  EXPECT_EQ(r.out.find("terminate"), std::string::npos) << r.out;
}

}  // namespace
