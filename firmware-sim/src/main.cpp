// firmware-sim: plays Dynamixel servo chains on pseudo-terminals so the real bus driver (or any
// other program) can talk to them as to real servos. One thread per bus.
#include <fcntl.h>
#include <poll.h>
#include <sys/file.h>
#include <sys/ioctl.h>
#include <sys/stat.h>
#include <termios.h>
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <algorithm>
#include <atomic>
#include <cerrno>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <future>
#include <iostream>
#include <map>
#include <memory>
#include <mutex>
#include <nlohmann/json.hpp>
#include <queue>
#include <sstream>
#include <thread>
#include <utility>

#include "fwsim/chain.hpp"
#include "fwsim/commands.hpp"
#ifdef AVALOHA_FWSIM_PHYSICS
#include "fwsim/physics.hpp"
#endif
#include "hal/json_file.hpp"
#include "hal/serial_port.hpp"
#include "protocol/parser.hpp"
#include "protocol/robot_description.hpp"

namespace fs = std::filesystem;
using json = nlohmann::json;
using avaloha::fwsim::Chain;
using avaloha::fwsim::Command;
using avaloha::fwsim::PortAction;
using Clock = std::chrono::steady_clock;

namespace {

std::atomic<bool> g_stop{false};
std::mutex g_out_mutex;

void say(const std::string& line) {
  std::lock_guard<std::mutex> lock(g_out_mutex);
  std::cout << line << std::endl;
}

void on_signal(int) {
  g_stop = true;
}

// The Protocol 2.0 inter-byte limit: a longer gap drops a partial packet.
constexpr auto kByteGap = std::chrono::microseconds(1500);

struct Pending {
  Command cmd;
  std::promise<std::string> done;
};

class PtyBus {
 public:
  PtyBus(std::string name, std::unique_ptr<Chain> chain, std::string link, bool wire_timing)
      : name_(std::move(name)),
        chain_(std::move(chain)),
        link_(std::move(link)),
        wire_timing_(wire_timing) {}
  ~PtyBus() { close_pty(); }

  void open_pty() {
    master_ = posix_openpt(O_RDWR | O_NOCTTY | O_CLOEXEC);
    if (master_ < 0 || grantpt(master_) != 0 || unlockpt(master_) != 0) {
      throw std::runtime_error("cannot create a pseudo-terminal: " + std::string(strerror(errno)));
    }
    path_ = ptsname(master_);
    // Hold the slave open: keeps the pty alive between host sessions and lets us read its speed.
    slave_ = ::open(path_.c_str(), O_RDWR | O_NOCTTY | O_CLOEXEC);
    if (slave_ < 0) throw std::runtime_error("cannot open " + path_);
    termios tio{};
    tcgetattr(slave_, &tio);
    cfmakeraw(&tio);  // the line discipline lives on the slave: no echo, no CR mangling
    cfsetispeed(&tio, B1000000);
    cfsetospeed(&tio, B1000000);
    tcsetattr(slave_, TCSANOW, &tio);
    fcntl(master_, F_SETFL, fcntl(master_, F_GETFL) | O_NONBLOCK);
    if (!link_.empty()) {
      std::error_code ec;
      // Our link from an earlier run (or a dangling one) is replaced; anything else is not ours.
      if (fs::is_symlink(fs::symlink_status(link_, ec)))
        fs::remove(link_, ec);
      else if (fs::exists(fs::symlink_status(link_, ec)))
        throw std::runtime_error("--link-dir: " + link_ +
                                 " exists and is not a link; move it away or give another "
                                 "--link-dir");
      fs::create_symlink(path_, link_, ec);
      if (ec) throw std::runtime_error("cannot create link " + link_ + ": " + ec.message());
    }
  }

  void close_pty() {
    if (!link_.empty()) {
      std::error_code ec;
      if (fs::is_symlink(link_, ec)) fs::remove(link_, ec);
    }
    if (slave_ >= 0) ::close(slave_);
    if (master_ >= 0) ::close(master_);
    slave_ = master_ = -1;
  }

  json describe() const {
    json servos = json::array();
    for (const auto& s : chain_->servos()) {
      servos.push_back({{"id", s.id()},
                        {"model", std::string(s.model().name)},
                        {"baud_register", s.baud_register()}});
    }
    return {{"name", name_},
            {"layout", std::string(chain_->layout().name)},
            {"pty", path_},
            {"link", link_},
            {"servos", servos}};
  }

  json status() {
    std::lock_guard<std::mutex> lock(chain_mutex_);
    const auto& st = chain_->stats();
    json servos = json::array();
    for (const auto& s : chain_->servos()) {
      servos.push_back({{"id", s.id()},
                        {"position", s.reported_position()},
                        {"physical", s.physical_position()},
                        {"current", s.present_current()},
                        {"torque", s.torque_on()},
                        {"mode", s.register_value(avaloha::protocol::reg::kOperatingMode)},
                        {"goal", s.register_value(avaloha::protocol::reg::kGoalPosition)},
                        {"bus_watchdog", s.register_value(avaloha::protocol::reg::kBusWatchdog)},
                        {"hardware_error", s.hardware_error()}});
    }
    return {{"name", name_},
            {"pty", path_},
            {"plugged", master_ >= 0},
            {"instructions", st.instructions},
            {"replies", st.replies},
            {"dropped", st.dropped},
            {"corrupted", st.corrupted},
            {"garbage", st.garbage},
            {"delayed", st.delayed},
            {"wrong_baud", st.wrong_baud},
            {"collisions", st.collisions},
            {"overflowed", overflowed_.load()},
            {"servos", servos}};
  }

  std::future<std::string> post(Command cmd) {
    std::lock_guard<std::mutex> lock(queue_mutex_);
    queue_.push(std::make_unique<Pending>(Pending{std::move(cmd), {}}));
    return queue_.back()->done.get_future();
  }

  const std::string& name() const { return name_; }
  Chain& chain() { return *chain_; }
  std::mutex& chain_mutex() { return chain_mutex_; }
#ifdef AVALOHA_FWSIM_PHYSICS
  void couple(avaloha::fwsim::PhysicsCoupler* coupler, int binding,
              std::chrono::milliseconds bound) {
    coupler_ = coupler;
    binding_ = binding;
    lockstep_bound_ = bound;
  }
#endif

  void run() {
    avaloha::protocol::PacketParser parser(avaloha::protocol::PacketParser::Mode::kInstruction);
    std::vector<avaloha::fwsim::Reply> replies;
    std::uint8_t buf[1024];
    auto last_byte = Clock::now();
    auto last_step = Clock::now();
    while (!g_stop) {
      apply_pending();
      const auto now = Clock::now();
      advance_to(now, last_step);
      if (master_ < 0) {
        if (replug_at_ && now >= *replug_at_) {
          replug_at_.reset();
          open_pty();
          say(json({{"event", "replugged"}, {"bus", name_}, {"pty", path_}}).dump());
        }
        std::this_thread::sleep_for(std::chrono::milliseconds(5));
        continue;
      }
      pollfd p{master_, POLLIN, 0};
      if (poll(&p, 1, 10) <= 0) {
        release_exclusive_if_abandoned();
        continue;
      }
      const ssize_t n = ::read(master_, buf, sizeof buf);
      if (n <= 0) continue;
      const auto t = Clock::now();
      // The model is brought up to the bytes' arrival before they are handled: time spent waiting
      // for them belongs before the instruction (else a watchdog counts it after, and trips early).
      advance_to(t, last_step);
      if (t - last_byte > kByteGap) parser.reset();
      last_byte = t;
      std::span<const std::uint8_t> in(buf, static_cast<std::size_t>(n));
      for (;;) {
        const auto ev = parser.next(in);
        if (ev == avaloha::protocol::ParseEvent::kNone) break;
        if (ev != avaloha::protocol::ParseEvent::kPacket) continue;
        replies.clear();
        const std::uint32_t baud = port_baud();
#ifdef AVALOHA_FWSIM_PHYSICS
        if (coupler_ && avaloha::fwsim::PhysicsCoupler::reads(parser.packet()))
          coupler_->before_read(binding_, lockstep_bound_);
#endif
        {
          std::lock_guard<std::mutex> lock(chain_mutex_);
          chain_->handle(parser.packet(), baud, replies);
        }
#ifdef AVALOHA_FWSIM_PHYSICS
        if (coupler_) coupler_->after_packet(binding_, parser.packet());
#endif
        const auto request_bytes = parser.packet().raw.size();
        send(replies, request_bytes, baud);
        last_byte = Clock::now();
      }
    }
  }

 private:
  void advance_to(Clock::time_point now, Clock::time_point& last_step) {
    {
      std::lock_guard<std::mutex> lock(chain_mutex_);
      chain_->advance(std::chrono::duration<double>(now - last_step).count());
    }
    last_step = now;
  }
  std::uint32_t port_baud() const {
    std::uint32_t b = 0;
    avaloha::hal::detail::get_baud_termios2(slave_, &b);
    return b;
  }

  // A real servo's exclusivity ends with its last user; ours outlives a host killed with
  // SIGKILL, because firmware-sim holds the pty's slave open itself. When the port is marked
  // exclusive (TIOCEXCL) and nobody holds its flock (cooperating hosts do, and the kernel drops
  // it with the process), the mark is a dead host's: clear it, as closing a real port would.
  void release_exclusive_if_abandoned() {
    int excl = 0;
    if (slave_ < 0 || ioctl(slave_, TIOCGEXCL, &excl) != 0 || excl == 0) return;
    if (flock(slave_, LOCK_EX | LOCK_NB) != 0) return;  // a live host holds it
    ioctl(slave_, TIOCNXCL);
    flock(slave_, LOCK_UN);
  }

  // Waits until `at`, in short slices so that a stop or a command (a `clear` of the delay being
  // waited out) is never held up: a command applied meanwhile ends the waits of the request in
  // flight (its replies go now). False: stopping, send nothing more.
  bool wait_until(Clock::time_point at, std::uint64_t epoch) {
    while (epoch_ == epoch && Clock::now() < at) {
      if (g_stop) return false;
      std::this_thread::sleep_until(std::min(at, Clock::now() + std::chrono::milliseconds(5)));
      if (has_pending()) apply_pending();
    }
    return !g_stop;
  }

  void send(const std::vector<avaloha::fwsim::Reply>& replies, std::size_t request_bytes,
            std::uint32_t baud) {
    auto at = Clock::now();
    const std::uint64_t epoch = epoch_;
    if (wire_timing_ && baud > 0) {
      // The request occupied the wire too, even when nobody answers it (sync write).
      at += avaloha::hal::wire_time(request_bytes, baud);
      if (replies.empty()) wait_until(at, epoch);
    }
    for (const auto& r : replies) {
      at += std::chrono::microseconds(r.delay_us);
      // A packet is whole on the far side only when its last byte has crossed the wire.
      if (wire_timing_ && baud > 0) at += avaloha::hal::wire_time(r.bytes.size(), baud);
      if (!wait_until(at, epoch)) return;
      // A host that does not read: a real adapter's buffer overflows and the bytes are lost.
      // Wait a little for room, never for ever (a stop must always get through); once a reply
      // has been lost, lose the next at once until the host reads again.
      const auto give_up = Clock::now() + std::chrono::milliseconds(overflowing_ ? 0 : 100);
      std::size_t done = 0;
      while (done < r.bytes.size() && master_ >= 0 && !g_stop) {
        const ssize_t w = ::write(master_, r.bytes.data() + done, r.bytes.size() - done);
        if (w > 0) {
          done += static_cast<std::size_t>(w);
          overflowing_ = false;
        } else if (errno == EAGAIN && Clock::now() < give_up) {
          pollfd p{master_, POLLOUT, 0};
          poll(&p, 1, 10);
        } else {
          ++overflowed_;
          overflowing_ = true;
          break;
        }
      }
    }
  }

  bool has_pending() {
    std::lock_guard<std::mutex> lock(queue_mutex_);
    return !queue_.empty();
  }

  void apply_pending() {
    for (;;) {
      std::unique_ptr<Pending> item;
      {
        std::lock_guard<std::mutex> lock(queue_mutex_);
        if (queue_.empty()) return;
        item = std::move(queue_.front());
        queue_.pop();
      }
      release_exclusive_if_abandoned();  // before answering: a command sees the port as it is
      try {
        PortAction act;
        {
          std::lock_guard<std::mutex> lock(chain_mutex_);
          act = avaloha::fwsim::apply_command(item->cmd, *chain_);
        }
        if (act.unplug && master_ >= 0) {
          close_pty();
          if (act.replug_after_ms >= 0) {
            replug_at_ = Clock::now() + std::chrono::milliseconds(act.replug_after_ms);
          }
        }
        if (act.replug && master_ < 0) replug_at_ = Clock::now();
        ++epoch_;
        item->done.set_value("ok " + item->cmd.verb + " " + name_);
      } catch (const std::exception& e) {
        item->done.set_value(std::string("error ") + e.what());
      }
    }
  }

  std::string name_;
  std::unique_ptr<Chain> chain_;
  std::string link_;
  bool wire_timing_;
  std::string path_;
  int master_ = -1;
  int slave_ = -1;
  std::optional<Clock::time_point> replug_at_;
  std::atomic<std::int64_t> overflowed_{0};  // replies lost to a host that does not read
  std::uint64_t epoch_ = 0;                  // commands applied (the bus thread's own)
  bool overflowing_ = false;                 // the last reply was lost to a full pty
  std::mutex chain_mutex_;
  std::mutex queue_mutex_;
  std::queue<std::unique_ptr<Pending>> queue_;
#ifdef AVALOHA_FWSIM_PHYSICS
  avaloha::fwsim::PhysicsCoupler* coupler_ = nullptr;
  int binding_ = 0;
  std::chrono::milliseconds lockstep_bound_{2000};
#endif
};

std::unique_ptr<Chain> make_chain(const std::string& spec, std::string& name, std::uint64_t seed) {
  const auto b = avaloha::fwsim::parse_bus_spec(spec);
  name = b.name;
  return std::make_unique<Chain>(*b.layout, b.options, seed);
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"firmware-sim: Dynamixel servo chains on pseudo-terminals.\n" +
               avaloha::fwsim::command_help()};
  std::vector<std::string> bus_specs;
  std::vector<std::string> faults;
  std::string link_dir;
  std::string preset;
  std::uint64_t seed = 1;
  bool wire_timing = false;
  bool json_out = false;
  double duration = 0;
  app.add_option("--bus", bus_specs,
                 "NAME=LAYOUT[,factory=ID][,baud=BPS][,rdt=N]; layouts: vx300s, wx250s, av7, "
                 "three_arms");
  app.add_option("--preset", preset, "avaloha: the five AV-ALOHA buses")
      ->check(CLI::IsMember({"avaloha"}));
  app.add_option("--link-dir", link_dir, "create DIR/ttyDXL_<NAME> symlinks to the ptys");
  app.add_option("--fault", faults,
                 "a command applied at start (see below), e.g. 'silence " +
                     std::string(avaloha::protocol::arms()[0].bus) + " 4'");
  app.add_option("--seed", seed, "seed for random faults");
  app.add_flag("--wire-timing", wire_timing, "hold replies for the wire time at the port's baud");
  app.add_flag("--json", json_out, "print the bus list as one JSON line");
  app.add_option("--duration", duration, "exit after this many seconds (0 = run until stopped)");
#ifdef AVALOHA_FWSIM_PHYSICS
  std::string physics_task;
  std::uint64_t physics_seed = 0;
  std::vector<std::string> calibrations;
  int lockstep_ms = 2000;
  double physics_period_ms = 40.0;
  app.add_option("--physics", physics_task,
                 "move the simulated arms' servos with a MuJoCo world of this task "
                 "(peg_insertion, ...): it steps once per tick, when every puppet bus has had its "
                 "Goal Position sync write, and reads wait for that step");
  app.add_option("--physics-seed", physics_seed, "seed of the world's randomised start");
  app.add_option("--physics-period-ms", physics_period_ms,
                 "world time each tick steps: the host loop's period, a whole number of the "
                 "model's 2 ms physics steps")
      ->check(CLI::Range(0.001, 1000.0));
  app.add_option("--calibration", calibrations,
                 "BUS=FILE: the arm's calibration file (the host's); default: the original "
                 "system's constants");
  app.add_option("--lockstep-timeout-ms", lockstep_ms,
                 "how long a read waits for its tick's physics step before answering anyway")
      ->check(CLI::Range(1, 60000));
#endif
  CLI11_PARSE(app, argc, argv);
  // A start-up failure: said on stderr, and with --json also as the one line a host waits for,
  // so the program that started it can say why.
  auto fail_start = [&](const std::string& why) {
    if (json_out)
      std::cout << json({{"error", why}}).dump() << std::endl;
    else
      std::cerr << "firmware-sim: " << why << std::endl;
    return 2;
  };

  if (preset == "avaloha") {
    // Every bus of the robot description, the leaders' first (the order seeds their faults).
    namespace pr = avaloha::protocol;
    for (const bool leaders : {true, false})
      for (const auto& arm : pr::arms())
        if ((arm.role == pr::ArmRole::kLeader) == leaders)
          bus_specs.push_back(std::string(arm.bus) + "=" + std::string(arm.layout));
  }
  if (bus_specs.empty()) bus_specs.push_back(avaloha::protocol::bus_spec_example());

  std::signal(SIGINT, on_signal);
  std::signal(SIGTERM, on_signal);
  std::signal(SIGPIPE, SIG_IGN);

  std::vector<std::unique_ptr<PtyBus>> buses;
  std::map<std::string, PtyBus*> by_name;
  try {
    if (!link_dir.empty()) fs::create_directories(link_dir);
    for (const auto& spec : bus_specs) {
      std::string name;
      auto chain = make_chain(spec, name, seed + buses.size());
      if (by_name.count(name)) throw std::invalid_argument("bus name '" + name + "' given twice");
      const std::string link =
          link_dir.empty() ? "" : (fs::path(link_dir) / ("ttyDXL_" + name)).string();
      buses.push_back(std::make_unique<PtyBus>(name, std::move(chain), link, wire_timing));
      buses.back()->open_pty();
      by_name[name] = buses.back().get();
    }
  } catch (const std::exception& e) {
    return fail_start(e.what());
  }
#ifdef AVALOHA_FWSIM_PHYSICS
  std::unique_ptr<avaloha::fwsim::PhysicsCoupler> coupler;
  if (!physics_task.empty()) {
    try {
      std::map<std::string, std::string> cal_files;
      for (const auto& c : calibrations) {
        const auto eq = c.find('=');
        if (eq == std::string::npos || !by_name.count(c.substr(0, eq)))
          throw std::invalid_argument("--calibration '" + c +
                                      "': expected BUS=FILE with a bus "
                                      "given by --bus or --preset");
        cal_files[c.substr(0, eq)] = c.substr(eq + 1);
      }
      coupler = std::make_unique<avaloha::fwsim::PhysicsCoupler>(physics_task, physics_seed,
                                                                 physics_period_ms / 1e3);
      int bound = 0;
      for (auto& b : buses) {
        const std::string& n = b->name();
        // The robot description says which buses are simulated arms (the leaders are not).
        const auto* described = avaloha::protocol::find_arm(n);
        if (described == nullptr || described->first_control < 0) continue;
        const std::string arm(described->name);
        const auto cal = cal_files.count(n) ? avaloha::hal::load_calibration(cal_files[n])
                                            : *avaloha::hal::default_calibration(n);
        const int index = coupler->bind(arm, b->chain(), b->chain_mutex(), cal);
        b->couple(coupler.get(), index, std::chrono::milliseconds(lockstep_ms));
        ++bound;
      }
      if (bound == 0) {
        std::string simulated;
        for (const auto& a : avaloha::protocol::simulated_arms())
          simulated += (simulated.empty() ? "" : ", ") + std::string(a.bus);
        throw std::invalid_argument("--physics needs a bus of a simulated arm (" + simulated +
                                    ", or the arms' names)");
      }
      coupler->start();
    } catch (const std::exception& e) {
      return fail_start("--physics " + physics_task + ": " + e.what());
    }
  }
#endif

  // `play FILE`: a recorded operator's hand moves (the leader arms), each at its time from the
  // command, on a thread of its own; `status` says how many are still to come.
  std::vector<std::thread> players;
  std::atomic<int> moves_pending{0};
  auto play = [&](const std::string& path, bool wait) -> std::string {
    try {
      avaloha::hal::require_regular_file(path, "play file", avaloha::hal::kMaxSettingsBytes);
    } catch (const avaloha::hal::FileError& e) {
      return std::string("error play: ") + e.what();
    }
    std::ifstream in(path);
    if (!in) return "error play: cannot read " + path;
    struct Move {
      double t_ms;
      Command hand;
      int line;
    };
    std::vector<Move> moves;
    std::string text;
    for (int n = 1; std::getline(in, text); ++n) {
      if (text.empty() || text[0] == '#') continue;
      std::istringstream row(text);
      double t = -1;
      std::string rest;
      row >> t;
      std::getline(row, rest);
      const std::string at = path + ":" + std::to_string(n);
      if (!row.eof() && row.fail()) return "error play " + at + ": expected 't_ms BUS ID TICKS'";
      if (!std::isfinite(t) || t < 0 || (!moves.empty() && t < moves.back().t_ms))
        return "error play " + at + ": t_ms must be >= 0 and must not go back";
      Command c;
      try {
        c = avaloha::fwsim::parse_command("hand" + rest);
      } catch (const std::exception& e) {
        return "error play " + at + ": " + e.what();
      }
      if (!by_name.count(c.bus)) return "error play " + at + ": no bus named '" + c.bus + "'";
      if (c.args.size() != 2) return "error play " + at + ": expected 't_ms BUS ID TICKS'";
      moves.push_back({t, c, n});
    }
    moves_pending += static_cast<int>(moves.size());
    const double span = moves.empty() ? 0.0 : moves.back().t_ms;
    const std::size_t count = moves.size();
    auto perform = [&, path, moves = std::move(moves)] {
      const auto start = Clock::now();
      for (const Move& m : moves) {
        // Slices, so that quit stops a long trace at once.
        const auto when = start + std::chrono::duration_cast<Clock::duration>(
                                      std::chrono::duration<double, std::milli>(m.t_ms));
        while (!g_stop && Clock::now() < when)
          std::this_thread::sleep_for(
              std::min<Clock::duration>(std::chrono::milliseconds(5), when - Clock::now()));
        if (g_stop) return;
        auto fut = by_name.at(m.hand.bus)->post(m.hand);
        const std::string r = fut.wait_for(std::chrono::seconds(5)) == std::future_status::ready
                                  ? fut.get()
                                  : "error bus " + m.hand.bus + " did not answer";
        if (r.rfind("error", 0) == 0) say("play " + path + ":" + std::to_string(m.line) + ": " + r);
        --moves_pending;
      }
    };
    if (wait) {  // answered once played: what a caller synchronises on
      perform();
      return "ok played " + std::to_string(count) + " hand moves over " +
             std::to_string(static_cast<long>(span)) + " ms";
    }
    players.emplace_back(std::move(perform));
    return "ok playing " + std::to_string(count) + " hand moves over " +
           std::to_string(static_cast<long>(span)) + " ms";
  };

  auto run_command = [&](const std::string& line) -> std::string {
    try {
      const Command c = avaloha::fwsim::parse_command(line);
      if (c.verb == "play") return play(c.bus, !c.args.empty());
      if (c.verb == "quit") {
        g_stop = true;
        return "ok quit";
      }
      if (c.verb == "help") return avaloha::fwsim::command_help();
      if (c.verb == "status") {
        json all = json::array();
        for (auto& b : buses)
          all.push_back(b->status());
        json out = {{"status", all}, {"play", {{"pending", moves_pending.load()}}}};
#ifdef AVALOHA_FWSIM_PHYSICS
        if (coupler) {
          const auto st = coupler->stats();
          out["physics"] = {{"steps", st.steps},
                            {"read_waits_missed", st.read_waits_missed},
                            {"step_failures", st.step_failures},
                            {"stage", st.stage},
                            {"last_error", coupler->last_error()}};
        }
#endif
        return out.dump();
      }
      auto it = by_name.find(c.bus);
      if (it == by_name.end()) return "error no bus named '" + c.bus + "'";
      auto fut = it->second->post(c);
      if (fut.wait_for(std::chrono::seconds(5)) != std::future_status::ready) {
        return "error bus " + c.bus + " did not answer";
      }
      return fut.get();
    } catch (const std::exception& e) {
      return std::string("error ") + e.what();
    }
  };

  std::vector<std::thread> threads;
  for (auto& b : buses)
    threads.emplace_back([&b] { b->run(); });
  for (const auto& f : faults) {
    const auto r = run_command(f);
    if (r.rfind("error", 0) == 0) {
      g_stop = true;
      for (auto& t : threads)
        t.join();
      return fail_start("--fault '" + f + "': " + r);
    }
  }

  if (json_out) {
    json all = json::array();
    for (auto& b : buses)
      all.push_back(b->describe());
    say(json({{"buses", all}}).dump());
  } else {
    for (auto& b : buses) {
      const auto d = b->describe();
      say("bus " + d["name"].get<std::string>() + " " + d["layout"].get<std::string>() + " " +
          d["pty"].get<std::string>() +
          (d["link"].get<std::string>().empty() ? "" : " -> " + d["link"].get<std::string>()));
    }
    say("ready");
  }

  // Commands on stdin; EOF (no stdin, as in CI) just stops listening.
  // Read with read(2), not std::getline: one read may carry several lines (each is answered
  // now, not when more input comes), or half of one (which must not block a stop).
  std::thread input([&] {
    constexpr std::size_t kMaxLine = 64 * 1024;
    std::string pending;
    bool skipping = false;  // the rest of a line over kMaxLine, already refused
    char buf[4096];
    while (!g_stop) {
      pollfd p{STDIN_FILENO, POLLIN, 0};
      if (poll(&p, 1, 100) <= 0) continue;
      const ssize_t n = read(STDIN_FILENO, buf, sizeof buf);
      if (n == 0) break;  // EOF: stop listening
      if (n < 0) {
        if (errno == EINTR || errno == EAGAIN) continue;
        break;
      }
      pending.append(buf, static_cast<std::size_t>(n));
      for (std::size_t nl; (nl = pending.find('\n')) != std::string::npos;) {
        std::string line = pending.substr(0, nl);
        pending.erase(0, nl + 1);
        if (std::exchange(skipping, false)) continue;
        if (!line.empty() && line.back() == '\r') line.pop_back();
        if (line.empty() || line[0] == '#') continue;
        say(run_command(line));
      }
      if (pending.size() > kMaxLine && !skipping) {
        say("error a command line longer than 64 KiB: refused (commands are one short line each)");
        skipping = true;
      }
      if (skipping) pending.clear();
    }
  });
  const auto start = Clock::now();
  while (!g_stop) {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
    if (duration > 0 && Clock::now() - start > std::chrono::duration<double>(duration))
      g_stop = true;
  }
  for (auto& t : threads)
    t.join();
  input.join();
  for (auto& t : players)
    t.join();
  buses.clear();
  return 0;
}
