// Recording that survives the process: `avaloha run` killed with SIGKILL at random moments (no
// handler runs, as in an OOM kill or a crash) leaves a file `avaloha recover` turns into an
// episode with every tick up to its last flush point, at most a second before the kill; a file
// size limit (EFBIG) ends recording as a full disk does.
#include <fcntl.h>
#include <gtest/gtest.h>
#include <poll.h>
#include <signal.h>
#include <spawn.h>
#include <sys/inotify.h>
#include <sys/syscall.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <lcm/lcm-cpp.hpp>
#include <nlohmann/json.hpp>
#include <opencv2/videoio.hpp>
#include <random>
#include <string>
#include <vector>

#include "host/episode_reader.hpp"
#include "host/episode_recorder.hpp"
#include "support/run_cli.hpp"
#include "support/scratch.hpp"

extern char** environ;

namespace avaloha::testing {
namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;

// Starts `avaloha ARGS...` with its output in `log`; returns its pid.
pid_t spawn_avaloha(const std::vector<std::string>& args, const fs::path& log) {
  std::vector<std::string> words = {AVALOHA_CLI_EXE};
  words.insert(words.end(), args.begin(), args.end());
  std::vector<char*> argv;
  for (auto& w : words)
    argv.push_back(w.data());
  argv.push_back(nullptr);
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_addopen(&fa, 1, log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  posix_spawn_file_actions_adddup2(&fa, 1, 2);
  pid_t pid = -1;
  if (posix_spawn(&pid, argv[0], &fa, nullptr, argv.data(), environ) != 0) pid = -1;
  posix_spawn_file_actions_destroy(&fa);
  return pid;
}

// Ticks the run published before it died: the TICK_TIMING events in its LCM log, which the
// telemetry flushes tick by tick (a witness written by another thread than the recorder).
int ticks_in_log(const fs::path& path) {
  if (!fs::exists(path)) return 0;
  lcm::LogFile log(path.string(), "r");
  if (!log.good()) return 0;
  int n = 0;
  while (const lcm::LogEvent* e = log.readNextEvent())
    if (e->channel.ends_with("TICK_TIMING")) ++n;
  return n;
}

// Renames into a folder, as the kernel reports them (inotify): the recording's file appearing is
// an event the test waits on, not a moment it guesses.
struct Inotify {
  int fd = -1;
  explicit Inotify(const fs::path& dir) : fd(inotify_init1(IN_CLOEXEC | IN_NONBLOCK)) {
    if (fd >= 0) inotify_add_watch(fd, dir.c_str(), IN_MOVED_TO | IN_CREATE);
  }
  ~Inotify() {
    if (fd >= 0) ::close(fd);
  }
  Inotify(const Inotify&) = delete;
  Inotify& operator=(const Inotify&) = delete;
};

// Until `file` exists (its rename reported) or the run has ended on its own (then its exit
// status is in `status`), at most 60 s.
enum class Wait : std::uint8_t { kThere, kEnded, kTimedOut };
Wait wait_for_partial(const Inotify& watch, const fs::path& file, pid_t pid, int& status) {
  const auto until = std::chrono::steady_clock::now() + 60s;
  for (;;) {
    if (fs::exists(file)) return Wait::kThere;
    if (::waitpid(pid, &status, WNOHANG) == pid) return Wait::kEnded;
    if (std::chrono::steady_clock::now() >= until) return Wait::kTimedOut;
    pollfd p{watch.fd, POLLIN, 0};
    if (::poll(&p, 1, 200) > 0) {
      char buf[4096];
      while (::read(watch.fd, buf, sizeof buf) > 0) {
      }
    }
  }
}

// The kill's random moment as a wait on the run itself: until it ends (true, its status in
// `status`: it ended before it was killed) or `ms` pass, on its pidfd, so an early end is seen at
// once and not slept through.
bool ended_within(pid_t pid, int ms, int& status) {
  const int fd = static_cast<int>(::syscall(SYS_pidfd_open, pid, 0));
  if (fd >= 0) {
    pollfd p{fd, POLLIN, 0};
    ::poll(&p, 1, ms);
    ::close(fd);
  }
  return ::waitpid(pid, &status, WNOHANG) == pid;
}

std::string text_of(const fs::path& p) {
  std::ifstream in(p);
  return std::string((std::istreambuf_iterator<char>(in)), {});
}

struct Backend {
  std::string name;  // sim | hil
  std::string config_extra;
  bool compare_images;
};

// A run of `ticks` ticks recording to `dir`, with telemetry beside.
fs::path write_config(const fs::path& dir, const Backend& b, int ticks) {
  const auto cfg = dir / "run.json";
  std::ofstream(cfg) << "{\"backend\": \"" << b.name
                     << "\", \"task\": \"peg_insertion\", \"seed\": 5, \"ticks\": " << ticks
                     << ", \"controller\": {\"type\": \"wave\", \"amplitude\": 0.2}"
                     << b.config_extra << ", \"record\": {\"episode\": \""
                     << (dir / "episode.hdf5").string()
                     << "\"}, \"telemetry\": {\"url\": \"memq://\", \"log\": \""
                     << (dir / "telemetry.lcmlog").string() << "\"}, \"out\": \""
                     << (dir / "out").string() << "\"}";
  return cfg;
}

struct Figures {
  int kills = 0, before_recording = 0;
  std::vector<int> lost;  // ticks published but not recovered, per kill
};

// Kills `kills` runs at random moments and checks what each left.
Figures campaign(const Backend& b, int kills, unsigned seed) {
  Figures fig;
  const auto base = scratch(b.name);
  // The reference: the same run to its end (the lockstep backends are deterministic).
  constexpr int kReference = 150;
  const auto ref_dir = base / "reference";
  fs::create_directories(ref_dir);
  const auto ref_run = run_avaloha("run --config " + write_config(ref_dir, b, kReference).string());
  EXPECT_EQ(ref_run.code, 0) << ref_run.out;
  if (ref_run.code != 0) return fig;
  const host::EpisodeReader reference((ref_dir / "episode.hdf5").string());
  std::mt19937 rng(seed);
  std::uniform_int_distribution<int> delay_ms(0, 2500);
  for (int k = 0; k < kills; ++k) {
    const auto dir = base / std::to_string(k);
    fs::create_directories(dir);
    // Watched before the run starts, so its rename to .partial cannot be missed.
    const Inotify watch(dir);
    const pid_t pid =
        spawn_avaloha({"run", "--config", write_config(dir, b, 1000000).string()}, dir / "log.txt");
    EXPECT_GT(pid, 0);
    if (pid <= 0) return fig;
    // The kill comes at a random moment: from the start for every other run (start-up, the
    // layout, the first ticks), from when the recording exists for the others (so that, however
    // slow the machine, half the kills come while it records). The wait is on the file: an
    // event, bounded.
    int status = 0;
    const Wait waited = k % 2 == 0
                            ? wait_for_partial(watch, dir / "episode.hdf5.partial", pid, status)
                            : Wait::kThere;
    if (waited == Wait::kTimedOut)
      ADD_FAILURE() << "run " << k
                    << " had not begun recording after 60 s: " << text_of(dir / "log.txt");
    if (waited != Wait::kEnded && !ended_within(pid, delay_ms(rng), status)) {
      ::kill(pid, SIGKILL);
      ::waitpid(pid, &status, 0);
    }
    EXPECT_TRUE(WIFSIGNALED(status))
        << "run " << k << " ended before it was killed: " << text_of(dir / "log.txt");
    ++fig.kills;
    const int witnessed = ticks_in_log(dir / "telemetry.lcmlog");
    const auto partial = dir / "episode.hdf5.partial";
    if (!fs::exists(partial)) {
      EXPECT_EQ(witnessed, 0) << "run " << k << " published ticks but left no recording";
      ++fig.before_recording;
      continue;
    }
    const auto recovered = dir / "recovered.hdf5";
    const auto r =
        run_avaloha("recover " + partial.string() + " --out " + recovered.string() + " --json");
    if (r.code == 2 && r.out.find("holds no tick yet") != std::string::npos) {
      // Killed after the layout, before the first flush point: nothing was recorded yet.
      EXPECT_LE(witnessed, 25) << "run " << k;
      ++fig.before_recording;
      continue;
    }
    EXPECT_EQ(r.code, 0) << "run " << k << ": " << r.out;
    if (r.code != 0) continue;
    const auto j = nlohmann::json::parse(r.out.substr(r.out.find('{')));
    const int rows = j["ticks"].get<int>();
    const host::EpisodeReader e(recovered.string());
    EXPECT_EQ(e.ticks(), rows);
    EXPECT_NE(e.text_attribute("recording_cut"), "") << "marked as cut";
    EXPECT_NO_THROW(e.verify_checksums());
    // At most a second (25 ticks) of what the loop had published is lost.
    fig.lost.push_back(std::max(0, witnessed - rows));
    EXPECT_LE(witnessed - rows, 25)
        << "run " << k << ": " << witnessed << " ticks published, " << rows << " recovered";
    // What was recovered is what the run recorded: the reference's rows, bit for bit.
    const int common = std::min<int>(rows, kReference);
    const std::size_t n = static_cast<std::size_t>(common) * static_cast<std::size_t>(e.joints());
    EXPECT_GE(e.action().size(), n);
    if (e.action().size() < n || e.qpos().size() < n) continue;
    EXPECT_TRUE(std::equal(e.action().begin(), e.action().begin() + static_cast<long>(n),
                           reference.action().begin()))
        << "run " << k;
    EXPECT_TRUE(std::equal(e.qpos().begin(), e.qpos().begin() + static_cast<long>(n),
                           reference.qpos().begin()))
        << "run " << k;
    if (b.compare_images && common > 0) {
      std::vector<std::uint8_t> a, c;
      int w = 0, h = 0;
      for (const auto& cam : e.cameras()) {
        e.frame(cam, common - 1, a, w, h);
        reference.frame(cam, common - 1, c, w, h);
        EXPECT_EQ(a, c) << cam << " run " << k;
      }
    }
    EXPECT_EQ(e.cameras().size(), 6u);
    fs::remove_all(dir);  // the disk this suite runs on is not ours to fill
  }
  return fig;
}

void print(const std::string& what, const Figures& f) {
  std::vector<int> lost = f.lost;
  std::sort(lost.begin(), lost.end());
  std::cout << what << ": " << f.kills << " kills, " << f.before_recording
            << " before recording began, " << lost.size() << " recovered; ticks lost: median "
            << (lost.empty() ? 0 : lost[lost.size() / 2]) << ", max "
            << (lost.empty() ? 0 : lost.back()) << " (25 = 1 s)\n";
}

TEST(RecordingCrash, ASimRunKilledAtRandomMomentsLeavesEpisodesWithinASecondOfTheKill) {
  const Figures f = campaign(
      {"sim", ", \"cameras\": {\"render\": true, \"width\": 64, \"height\": 48}", true}, 30, 11);
  print("sim, six rendered cameras", f);
  EXPECT_EQ(f.kills, 30);
  EXPECT_GE(f.lost.size(), 1u) << "no kill came while it recorded";
}

TEST(RecordingCrash, AHilRunKilledAtRandomMomentsLeavesEpisodesWithinASecondOfTheKill) {
  // Six cameras on the hil backend: four D405-like devices and the ZED's two eyes, played from
  // video files through the UVC path (what the robot's cameras go through).
  const auto media = scratch("media");
  const auto clip = media / "cam.avi";
  {
    cv::VideoWriter out(clip.string(), cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), 30,
                        cv::Size(64, 48));
    ASSERT_TRUE(out.isOpened());
    for (int i = 0; i < 300; ++i)
      out.write(cv::Mat(48, 64, CV_8UC3, cv::Scalar(i % 256, 80, 160)));
  }
  std::string devices;
  for (const char* n : {"overhead_cam", "worms_eye_cam", "wrist_cam_left", "wrist_cam_right"})
    devices += std::string(devices.empty() ? "" : ", ") + "{\"name\": \"" + n +
               "\", \"device\": \"" + clip.string() +
               "\", \"width\": 64, \"height\": 48, \"fps\": 200}";
  devices += ", {\"name\": \"zed_cam\", \"device\": \"" + clip.string() +
             "\", \"width\": 32, \"height\": 48, \"fps\": 200, \"stereo\": true}";
  const Figures f =
      campaign({"hil", ", \"cameras\": {\"devices\": [" + devices + "]}", false}, 20, 12);
  print("hil, six UVC cameras", f);
  EXPECT_EQ(f.kills, 20);
  EXPECT_GE(f.lost.size(), 1u) << "no kill came while it recorded";
}

TEST(RecordingCrash, AFileSizeLimitStopsRecordingOnceAndLeavesAReadableEpisode) {
  const auto dir = scratch("efbig");
  const Backend b{"sim", ", \"cameras\": {\"render\": true, \"width\": 320, \"height\": 240}",
                  false};
  const auto cfg = write_config(dir, b, 300);
  // ulimit -f: writes past 12 MB fail with EFBIG (and would send SIGXFSZ).
  const auto r = run_command("prlimit --fsize=12000000 " + std::string(AVALOHA_CLI_EXE) +
                             " run --config " + cfg.string());
  EXPECT_EQ(r.code, 1) << r.out;
  EXPECT_EQ(r.out.find("HDF5-DIAG"), std::string::npos) << "no library diagnostics: " << r.out;
  EXPECT_NE(r.out.find("recording stopped at tick "), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("file size limit"), std::string::npos) << r.out;
  const host::EpisodeReader e((dir / "episode.hdf5.partial").string());
  EXPECT_GT(e.ticks(), 0);
  EXPECT_LT(e.ticks(), 300);
  EXPECT_NE(e.text_attribute("recording_stopped").find("file size limit"), std::string::npos);
  EXPECT_NO_THROW(e.verify_checksums());
}

// One byte flipped at 1,000 places of an episode's metadata (its first and last 16 KiB: the
// superblock, the object headers, the chunk indexes; with the latest format some are written at
// the end): reading it whole, as `replay --check` does, either works or is refused with an
// error. Each read is a child process, so a crash is seen as one and named by its offset.
TEST(EpisodeDamage, AThousandFlippedHeaderBytesNeitherCrashNorHangTheReader) {
  const auto dir = scratch("flips");
  const Backend b{"sim", ", \"cameras\": {\"render\": true, \"width\": 32, \"height\": 24}", false};
  ASSERT_EQ(run_avaloha("run --config " + write_config(dir, b, 40).string()).code, 0);
  std::ifstream in(dir / "episode.hdf5", std::ios::binary);
  const std::string good((std::istreambuf_iterator<char>(in)), {});
  ASSERT_GT(good.size(), 32'768u);
  std::mt19937_64 rng(29);
  const std::size_t region = 16'384;
  int refused = 0, read_whole = 0;
  std::vector<std::string> crashed, hung;
  const auto damaged = dir / "damaged.hdf5";
  for (int flip = 0; flip < 1000; ++flip) {
    std::size_t at = rng() % (2 * region);
    if (at >= region) at = good.size() - 2 * region + at;
    const auto bit = static_cast<char>(1u << (rng() % 8));
    std::string bytes = good;
    bytes[at] = static_cast<char>(bytes[at] ^ bit);
    std::ofstream(damaged, std::ios::binary | std::ios::trunc) << bytes;
    const pid_t child = ::fork();
    ASSERT_GE(child, 0);
    if (child == 0) {
      ::alarm(30);  // a bound for a hang (hours of hashing), not a timing claim
      try {
        const host::EpisodeReader e(damaged.string());
        (void)e.verify_checksums();
        std::vector<std::uint8_t> rgb;
        int w = 0, h = 0;
        for (const auto& cam : e.cameras()) {
          e.frame(cam, 0, rgb, w, h);
          e.frame(cam, e.ticks() - 1, rgb, w, h);
        }
        ::_exit(0);
      } catch (const std::exception&) {
        ::_exit(3);
      }
    }
    int status = 0;
    ASSERT_EQ(::waitpid(child, &status, 0), child);
    const std::string where =
        "byte " + std::to_string(at) + " bit " + std::to_string(static_cast<unsigned char>(bit));
    if (WIFSIGNALED(status)) {
      (WTERMSIG(status) == SIGALRM ? hung : crashed).push_back(where);
    } else if (WEXITSTATUS(status) == 3) {
      ++refused;
    } else if (WEXITSTATUS(status) == 0) {
      ++read_whole;
    } else {
      crashed.push_back(where + " (exit " + std::to_string(WEXITSTATUS(status)) + ")");
    }
  }
  EXPECT_TRUE(crashed.empty()) << crashed.size() << " crashed: " << nlohmann::json(crashed).dump();
  EXPECT_TRUE(hung.empty()) << hung.size() << " hung, the first at " << hung.front();
  EXPECT_GT(refused, 0) << "no flip was noticed: the campaign missed the metadata";
  std::printf("1000 flips: %d refused, %d read whole (bits no reader uses)\n", refused, read_whole);
}

TEST(RecordingCrash, RecoverRefusesWhatItCannotUseByName) {
  const auto dir = scratch("refuse");
  auto r = run_avaloha("recover " + (dir / "none.partial").string());
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find("no such file"), std::string::npos) << r.out;
  std::ofstream(dir / "junk.partial") << "not hdf5";
  r = run_avaloha("recover " + (dir / "junk.partial").string());
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find("HDF5 cannot open it"), std::string::npos) << r.out;
  EXPECT_EQ(r.out.find("HDF5-DIAG"), std::string::npos) << r.out;
  std::ofstream(dir / "junk") << "x";
  r = run_avaloha("recover " + (dir / "junk.partial").string() + " --out " +
                  (dir / "junk").string());
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find("already exists"), std::string::npos) << r.out;
}

}  // namespace
}  // namespace avaloha::testing
