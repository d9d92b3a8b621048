// Sweeps: the file, the units, running one unit (retries, markers, logs), the local executor and
// the Slurm executor. A unit is an `avaloha` command line; nothing here is inside a unit.
#include "app/sweep.hpp"

#include <fcntl.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <mutex>
#include <set>
#include <sstream>
#include <thread>
#include <type_traits>

#include "app/dataset.hpp"
#include "app/find_program.hpp"
#include "app/run_config.hpp"
#include "hal/json_file.hpp"
#include "host/act/act_config.hpp"
#include "sim/scripted.hpp"
#include "sim/task.hpp"

namespace avaloha::app {

namespace fs = std::filesystem;
using json = nlohmann::json;

namespace {

[[noreturn]] void bad(const std::string& where, const std::string& why) {
  throw ConfigError(where + ": " + why);
}

// Only the keys named; anything else is a typo the user wants to hear about.
void only_keys(const json& j, const std::set<std::string>& keys, const std::string& where) {
  if (!j.is_object()) bad(where, "must be a JSON object");
  for (const auto& [k, _] : j.items())
    if (!keys.count(k)) {
      std::string list;
      for (const auto& key : keys)
        list += (list.empty() ? "" : ", ") + key;
      bad(where, "unknown key '" + k + "' (known: " + list + ")");
    }
}

template <class T>
void field(const json& j, const char* key, T& out, const std::string& where) {
  if (!j.contains(key) || j[key].is_null()) return;
  const json& v = j[key];
  if constexpr (std::is_integral_v<T> && !std::is_same_v<T, bool>) {
    // Whole numbers only: 2.5 episodes is a mistake to name, not 2 to run.
    const auto lo = static_cast<std::int64_t>(std::numeric_limits<T>::min());
    const auto hi = static_cast<std::int64_t>(std::min<std::uint64_t>(
        std::numeric_limits<T>::max(),
        static_cast<std::uint64_t>(std::numeric_limits<std::int64_t>::max())));
    try {
      out = static_cast<T>(hal::int_field(j, key, 0, lo, hi, where));
    } catch (const hal::JsonFileError& e) {
      throw ConfigError(e.what());
    }
  } else if constexpr (std::is_floating_point_v<T>) {
    if (!v.is_number() || !std::isfinite(v.get<double>()))
      bad(where, std::string("'") + key + "' must be a number (got " + v.dump() + ")");
    out = v.get<T>();
  } else {
    try {
      out = v.get<T>();
    } catch (const json::exception&) {
      bad(where, std::string("'") + key + "' has the wrong type (" + v.dump() + ")");
    }
  }
}

// Each name once: a second 'peg_insertion' would be a second unit writing the same folder.
void unique(const std::vector<std::string>& names, const char* key, const std::string& where) {
  std::set<std::string> seen;
  for (const auto& n : names)
    if (!seen.insert(n).second) bad(where, std::string("'") + key + "' lists '" + n + "' twice");
}

// HEIGHTxWIDTH as `avaloha collect --cameras` reads it, "none" not allowed.
bool valid_size(const std::string& s) {
  try {
    return parse_camera_size(s).first > 0;
  } catch (const ConfigError&) {
    return false;
  }
}

std::string number(double v) {
  char b[32];
  std::snprintf(b, sizeof b, "%.9g", v);
  return b;
}

std::uint64_t fnv1a(const std::string& s) {
  std::uint64_t h = 1469598103934665603ULL;
  for (const unsigned char c : s) {
    h ^= c;
    h *= 1099511628211ULL;
  }
  return h;
}

std::string safe_name(const std::string& id) {
  std::string s = id;
  std::replace(s.begin(), s.end(), ':', '_');
  return s;
}

fs::path marker(const SweepSpec& s, const std::string& id, const char* kind) {
  return fs::path(s.out) / "units" / (safe_name(id) + "." + kind + ".json");
}
fs::path marker(const SweepSpec& s, const SweepUnit& u, const char* kind) {
  return marker(s, u.id, kind);
}

double now_s() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

// Written whole under another name, then renamed: a marker that exists is complete.
void write_json_atomically(const fs::path& path, const json& j) {
  fs::create_directories(path.parent_path());
  const auto tmp = path.string() + ".tmp";
  {
    std::ofstream f(tmp);
    f << j.dump(2) << "\n";
    f.close();
    if (!f) throw std::runtime_error(tmp + ": write failed (disk full?)");
  }
  fs::rename(tmp, path);
}

bool output_present(const SweepSpec& s, const SweepUnit& u) {
  const fs::path d(u.dir);
  const auto kind = stage_kind(u.stage);
  if (kind == "collect") return fs::exists(d / "data" / "index.json");
  if (kind == "train") {  // the last checkpoint is the last step (not one a Ctrl-C wrote)
    const auto step = d / "checkpoints" / "last" / "training_state" / "training_step.json";
    if (!fs::exists(step)) return false;
    try {
      return hal::read_json_file(step.string(), "training step").value("step", -1) == s.steps;
    } catch (const std::exception&) {
      return false;
    }
  }
  if (kind == "eval") return fs::exists(d / "eval.json");
  return fs::exists(fs::path(s.out) / "report" / "report.json");
}

std::string tail_of(const std::string& path, std::size_t lines) {
  std::ifstream f(path);
  std::vector<std::string> all;
  std::string line;
  while (std::getline(f, line))
    all.push_back(line);
  std::string out;
  for (std::size_t i = all.size() > lines ? all.size() - lines : 0; i < all.size(); ++i)
    out += all[i] + "\n";
  return out;
}

int free_port() {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  if (fd < 0) return 29500;
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  socklen_t len = sizeof a;
  int port = 29500;
  if (::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0 &&
      ::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len) == 0)
    port = ntohs(a.sin_port);
  ::close(fd);
  return port;
}

// fork + exec with the output appended to `log`; the child dies with us (PR_SET_PDEATHSIG), so a
// killed sweep leaves no unit running on. `env` entries are added to the child's environment.
// Everything the child needs is built before the fork: the sweep has threads, so the child may
// only make async-signal-safe calls. Returns -1 when the fork fails.
pid_t spawn(const std::vector<std::string>& argv, const std::string& log,
            const std::vector<std::string>& env) {
  std::vector<std::string> args = argv, vars = env;
  std::vector<char*> cargv, cenv;
  for (auto& a : args)
    cargv.push_back(a.data());
  cargv.push_back(nullptr);
  for (char** e = environ; *e != nullptr; ++e)
    cenv.push_back(*e);
  for (auto& v : vars)
    cenv.push_back(v.data());
  cenv.push_back(nullptr);
  const std::string failed = "cannot run " + args[0] + "\n";
  const pid_t parent = ::getpid();
  const pid_t pid = ::fork();
  if (pid != 0) return pid;
  ::prctl(PR_SET_PDEATHSIG, SIGKILL);
  if (::getppid() != parent) ::_exit(137);
  const int fd = ::open(log.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
  if (fd >= 0) {
    ::dup2(fd, 1);
    ::dup2(fd, 2);
    ::close(fd);
  }
  ::execvpe(cargv[0], cargv.data(), cenv.data());
  [[maybe_unused]] const auto n = ::write(2, failed.data(), failed.size());
  ::_exit(127);
}

int exit_code(int status) {
  if (WIFEXITED(status)) return WEXITSTATUS(status);
  if (WIFSIGNALED(status)) return 128 + WTERMSIG(status);
  return 1;
}

// One attempt: every rank's process, waited for. A test can have the sweep "killed" at an event
// (AVALOHA_SWEEP_KILL_WHEN=<path>: when the path exists, the unit and this process die).
int attempt(const SweepUnit& u, const UnitLauncher& l, const std::string& log) {
  std::vector<std::string> args = u.args;
  if (const char* brk = std::getenv("AVALOHA_SWEEP_BREAK"); brk && u.id == brk)
    args.push_back("--a-flag-the-test-broke-this-unit-with");
  std::vector<pid_t> pids;
  if (u.ranks > 1 && l.use_srun) {
    std::vector<std::string> argv = {"srun", "--ntasks", std::to_string(u.ranks),
                                     "--kill-on-bad-exit=1", l.avaloha};
    argv.insert(argv.end(), args.begin(), args.end());
    if (const pid_t p = spawn(argv, log, {}); p > 0) pids.push_back(p);
  } else {
    std::vector<std::string> argv = {l.avaloha};
    argv.insert(argv.end(), args.begin(), args.end());
    const int port = u.ranks > 1 ? free_port() : 0;
    for (int r = 0; r < u.ranks; ++r) {
      std::vector<std::string> env;
      if (u.ranks > 1)
        env = {"RANK=" + std::to_string(r), "WORLD_SIZE=" + std::to_string(u.ranks),
               "MASTER_ADDR=127.0.0.1", "MASTER_PORT=" + std::to_string(port)};
      const pid_t p = spawn(argv, log, env);
      if (p <= 0) {  // no process to wait for: the ranks already started cannot meet
        for (const pid_t started : pids)
          ::kill(started, SIGTERM);
        for (const pid_t started : pids)
          ::waitpid(started, nullptr, 0);
        return 126;
      }
      pids.push_back(p);
    }
  }
  if (pids.empty()) return 126;  // fork failed
  // Each of our own children by pid (other units' children belong to other threads). A rank that
  // fails takes the others down, as srun --kill-on-bad-exit does.
  const char* kill_when = std::getenv("AVALOHA_SWEEP_KILL_WHEN");
  int worst = 0;
  std::vector<bool> alive(pids.size(), true);
  for (std::size_t left = pids.size(); left > 0;) {
    for (std::size_t i = 0; i < pids.size(); ++i) {
      if (!alive[i]) continue;
      int status = 0;
      const pid_t done = pids.size() == 1 && !kill_when ? ::waitpid(pids[i], &status, 0)
                                                        : ::waitpid(pids[i], &status, WNOHANG);
      if (done != pids[i]) continue;
      alive[i] = false;
      --left;
      const int code = exit_code(status);
      worst = std::max(worst, code);
      if (code != 0)
        for (std::size_t k = 0; k < pids.size(); ++k)
          if (alive[k]) ::kill(pids[k], SIGTERM);
    }
    if (kill_when && fs::exists(kill_when)) {  // the event the test waits for: die here
      for (const pid_t p : pids)
        ::kill(p, SIGKILL);
      ::_exit(137);
    }
    if (left > 0 && (pids.size() > 1 || kill_when))
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  return worst;
}

}  // namespace

const SweepResources& SweepSpec::resources_of(const std::string& stage) const {
  static const SweepResources fallback;
  const auto it = resources.find(stage_kind(stage));
  return it == resources.end() ? fallback : it->second;
}

int SweepSpec::matched_cap(int round) const {
  const std::int64_t cap = std::int64_t{round} * dagger_episodes * dagger_max_ticks / 100 + 1;
  return static_cast<int>(std::clamp<std::int64_t>(cap, 1, 10000));
}

std::vector<std::string> sweep_stages(const SweepSpec& s) {
  std::vector<std::string> stages = {"collect", "train"};
  for (int k = 1; k <= s.dagger_rounds; ++k)
    for (const char* st : {"dagger", "match", "train"})
      stages.push_back(st + std::to_string(k));
  stages.insert(stages.end(), {"eval", "report"});
  return stages;
}

std::string stage_kind(const std::string& stage) {
  const auto name = stage.substr(0, stage.find_first_of("0123456789"));
  return name == "dagger" || name == "match" ? "collect" : name;
}

SweepSpec read_sweep(const std::string& path) {
  const json j = hal::read_json_file(path, "sweep file");
  SweepSpec s;
  s.file = fs::absolute(path).lexically_normal().string();
  only_keys(j,
            {"name", "out", "seed", "tasks", "configurations", "collect", "train", "eval",
             "retries", "resources", "slurm", "estimated_gpu_hours", "dagger", "comment"},
            path);
  field(j, "name", s.name, path);
  if (s.name.empty()) s.name = fs::path(path).stem().string();
  field(j, "out", s.out, path);
  if (s.out.empty()) s.out = "out/sweeps/" + s.name;
  s.out = fs::absolute(s.out).lexically_normal().string();
  field(j, "seed", s.seed, path);
  field(j, "tasks", s.tasks, path);
  field(j, "configurations", s.configurations, path);
  if (s.tasks.empty()) bad(path, "'tasks' must list at least one task");
  for (const auto& t : s.tasks)  // a sweep collects with the scripted demonstrator
    if (!sim::has_demonstrator(t))
      bad(path, "task '" + t + "': use " + std::string(sim::task_names()));
  if (s.configurations.empty()) bad(path, "'configurations' must list at least one");
  unique(s.tasks, "tasks", path);
  unique(s.configurations, "configurations", path);
  {
    std::error_code ec;
    if (fs::exists(s.out, ec) && !fs::is_directory(s.out, ec))
      bad(path, "'out' " + s.out + " is a file, not a folder: give a folder for the sweep");
  }
  for (const auto& c : s.configurations) {
    try {
      act::cameras_of_configuration(c);
    } catch (const std::invalid_argument& e) {
      bad(path, e.what());
    }
  }
  if (j.contains("collect")) {
    const auto& c = j["collect"];
    const auto where = path + ": collect";
    only_keys(c, {"episodes", "cameras", "first_seed"}, where);
    field(c, "episodes", s.episodes, where);
    field(c, "cameras", s.cameras, where);
    field(c, "first_seed", s.first_seed, where);
    if (s.episodes < 1 || s.episodes > 10000) bad(where, "'episodes' must be 1..10000");
    if (!valid_size(s.cameras)) bad(where, "'cameras' must be HEIGHTxWIDTH, e.g. 96x128");
  }
  if (j.contains("train")) {
    const auto& t = j["train"];
    const auto where = path + ": train";
    only_keys(t,
              {"preset", "image", "steps", "batch", "chunk", "lr", "lr_backbone",
               "checkpoint_every", "threads", "ranks", "dropout", "device", "trainer",
               "lerobot_train", "lerobot_args", "codec"},
              where);
    field(t, "trainer", s.trainer, where);
    field(t, "lerobot_train", s.lerobot_train, where);
    field(t, "lerobot_args", s.lerobot_args, where);
    field(t, "codec", s.codec, where);
    if (s.trainer != "avaloha" && s.trainer != "lerobot")
      bad(where, "'trainer' must be avaloha or lerobot");
    if (s.codec != "av1" && s.codec != "h264") bad(where, "'codec' must be av1 or h264");
    if (s.lerobot_train.find_first_not_of(" \t") == std::string::npos)
      bad(where, "'lerobot_train' must name the lerobot-train command");
    field(t, "preset", s.preset, where);
    field(t, "image", s.image, where);
    field(t, "steps", s.steps, where);
    field(t, "batch", s.batch, where);
    field(t, "chunk", s.chunk, where);
    field(t, "lr", s.lr, where);
    field(t, "lr_backbone", s.lr_backbone, where);
    field(t, "checkpoint_every", s.checkpoint_every, where);
    field(t, "threads", s.threads, where);
    field(t, "ranks", s.ranks, where);
    field(t, "dropout", s.dropout, where);
    field(t, "device", s.device, where);
    if (s.device != "cpu" && s.device != "cuda") bad(where, "'device' must be cpu or cuda");
    if (s.steps < 1 || s.batch < 1 || s.chunk < 1 || s.threads < 1)
      bad(where, "steps, batch, chunk and threads must be >= 1");
    if (s.ranks < 1 || s.ranks > 64 || s.batch % s.ranks != 0)
      bad(where, "'ranks' must be 1..64 and divide 'batch' (the global batch is split)");
    if (!valid_size(s.image)) bad(where, "'image' must be HEIGHTxWIDTH, e.g. 96x128");
    // What `avaloha train` would refuse, refused here: before the plan, not in every unit.
    const auto [ih, iw] = parse_camera_size(s.image);
    if (ih < 32 || iw < 32) bad(where, "'image' must be at least 32x32 (the trainer's minimum)");
    if (!(s.lr > 0) || !(s.lr_backbone >= 0)) bad(where, "'lr' must be > 0 and 'lr_backbone' >= 0");
    if (t.contains("dropout") && !(s.dropout >= 0 && s.dropout < 1))
      bad(where, "'dropout' must be in [0, 1)");
    if (s.checkpoint_every < 1)
      bad(where, "'checkpoint_every' must be >= 1 (a killed training resumes from the last one)");
    if (s.trainer == "lerobot") {
      if (s.preset != "lerobot" && s.preset != "compact")
        bad(where, "'preset' " + s.preset +
                       " is avaloha's own (a narrower ResNet-18 LeRobot cannot build): with "
                       "trainer lerobot use compact or lerobot");
      if (s.ranks != 1)
        bad(where,
            "'ranks' must be 1 with trainer lerobot (its several-GPU runs go through "
            "accelerate, which the sweep does not launch)");
    }
  }
  if (s.trainer == "lerobot" && s.image != s.cameras)
    bad(path, "train.image " + s.image + " and collect.cameras " + s.cameras +
                  " differ: lerobot-train trains at the dataset's frame size; collect at the "
                  "model's");
  if (j.contains("eval")) {
    const auto& e = j["eval"];
    const auto where = path + ": eval";
    only_keys(e, {"episodes", "seed_start", "jobs", "ticks"}, where);
    field(e, "episodes", s.eval_episodes, where);
    field(e, "seed_start", s.eval_seed_start, where);
    field(e, "jobs", s.eval_jobs, where);
    field(e, "ticks", s.eval_ticks, where);
    if (s.eval_episodes < 1 || s.eval_jobs < 1 || s.eval_ticks < 0)
      bad(where, "episodes and jobs must be >= 1, ticks >= 0");
  }
  if (j.contains("dagger")) {
    const auto& d = j["dagger"];
    const auto where = path + ": dagger";
    only_keys(d,
              {"rounds", "episodes", "max_attempts", "first_seed", "matched_first_seed", "stall_s",
               "lost_s", "max_ticks", "labels", "policy_weight"},
              where);
    field(d, "rounds", s.dagger_rounds, where);
    field(d, "episodes", s.dagger_episodes, where);
    field(d, "max_attempts", s.dagger_attempts, where);
    field(d, "first_seed", s.dagger_first_seed, where);
    field(d, "matched_first_seed", s.matched_first_seed, where);
    field(d, "stall_s", s.stall_s, where);
    field(d, "lost_s", s.lost_s, where);
    field(d, "max_ticks", s.dagger_max_ticks, where);
    field(d, "labels", s.labels, where);
    field(d, "policy_weight", s.policy_weight, where);
    if (s.dagger_rounds < 1 || s.dagger_rounds > 20) bad(where, "'rounds' must be 1..20");
    if (s.dagger_episodes < 1 || s.dagger_episodes > 3000) bad(where, "'episodes' must be 1..3000");
    if (s.dagger_attempts != 0 &&
        (s.dagger_attempts < s.dagger_episodes || s.dagger_attempts > 15000))
      bad(where, "'max_attempts' must be 0 (5 x episodes) or episodes..15000");
    if (!(s.stall_s >= 0.1 && s.stall_s <= 600) || !(s.lost_s >= 0 && s.lost_s <= 60))
      bad(where, "'stall_s' must be 0.1..600 and 'lost_s' 0..60 (seconds)");
    if (s.dagger_max_ticks < 100 || s.dagger_max_ticks > 1000000)
      bad(where, "'max_ticks' must be 100..1000000");
    if (s.labels != "operator" && s.labels != "all" && s.labels != "weighted")
      bad(where, "'labels' must be operator, all or weighted (avaloha train --labels)");
    if (!(s.policy_weight >= 0 && s.policy_weight <= 1))
      bad(where, "'policy_weight' must be in [0, 1]");
    for (const auto& c : s.configurations)
      if (!act::configuration_uses_av(c))
        bad(where, "configuration '" + c +
                       "' is trained on the 2-arm robot, and collect --dagger records the 3-arm "
                       "one: DAgger rounds take the AV configurations");
    if (s.trainer != "avaloha")
      bad(where,
          "DAgger rounds train with avaloha's trainer (train.trainer avaloha): lerobot-train "
          "does not read who commanded each tick");
  }
  // Every set of seeds apart, and the evaluation starts unseen by all of them. Seeds are at most
  // 2^63 - 1 (field's range) and counts at most 10,000 x 3 x 20 rounds: no sum below wraps.
  {
    struct Seeds {
      std::string what;
      std::uint64_t first, count;
    };
    const auto n = static_cast<std::uint64_t>(s.episodes);
    std::vector<Seeds> sets = {
        {"the collection's seeds (with retries)", s.first_seed, 2 * n},
        {"eval.seed_start " + std::to_string(s.eval_seed_start) + " (the evaluation starts)",
         s.eval_seed_start, static_cast<std::uint64_t>(s.eval_episodes)}};
    if (s.dagger_rounds > 0) {
      sets.push_back({"dagger.first_seed (the DAgger episodes, max_attempts a round)",
                      s.dagger_first_seed,
                      static_cast<std::uint64_t>(s.dagger_attempts_per_round()) *
                          static_cast<std::uint64_t>(s.dagger_rounds)});
      sets.push_back({"dagger.matched_first_seed (the matched demonstrations, with retries)",
                      s.matched_first_seed,
                      2ULL * static_cast<std::uint64_t>(s.matched_cap(s.dagger_rounds))});
    }
    for (std::size_t a = 0; a < sets.size(); ++a)
      for (std::size_t b = a + 1; b < sets.size(); ++b)
        if (sets[a].first < sets[b].first + sets[b].count &&
            sets[b].first < sets[a].first + sets[a].count)
          bad(path, sets[b].what + " overlaps " + sets[a].what + " (" +
                        std::to_string(sets[a].first) + ".." +
                        std::to_string(sets[a].first + sets[a].count - 1) +
                        "): move one above the other");
  }
  field(j, "retries", s.retries, path);
  if (s.retries < 0 || s.retries > 10) bad(path, "'retries' must be 0..10");
  if (j.contains("resources")) {
    only_keys(j["resources"], {"collect", "train", "eval", "report"}, path + ": resources");
    for (const auto& [stage, r] : j["resources"].items()) {
      const auto where = path + ": resources." + stage;
      only_keys(r, {"cpus", "mem_gb", "gpus", "time_min"}, where);
      SweepResources res;
      field(r, "cpus", res.cpus, where);
      field(r, "mem_gb", res.mem_gb, where);
      field(r, "gpus", res.gpus, where);
      field(r, "time_min", res.time_min, where);
      if (res.cpus < 1 || res.gpus < 0 || res.mem_gb <= 0 || res.time_min < 1)
        bad(where, "cpus and time_min must be >= 1, gpus >= 0, mem_gb > 0");
      s.resources[stage] = res;
    }
  }
  if (j.contains("slurm")) {
    const auto where = path + ": slurm";
    only_keys(j["slurm"], {"partition", "account", "extra"}, where);
    field(j["slurm"], "partition", s.slurm_partition, where);
    field(j["slurm"], "account", s.slurm_account, where);
    field(j["slurm"], "extra", s.slurm_extra, where);
  }
  field(j, "estimated_gpu_hours", s.estimated_gpu_hours, path);
  return s;
}

std::vector<SweepUnit> plan_sweep(const SweepSpec& s) {
  std::vector<SweepUnit> units;
  const fs::path out(s.out);
  const bool any_two_arm =
      std::any_of(s.configurations.begin(), s.configurations.end(),
                  [](const std::string& c) { return !act::configuration_uses_av(c); });
  for (const auto& task : s.tasks) {
    SweepUnit c;
    c.id = "collect:" + task;
    c.stage = "collect";
    c.task = task;
    c.dir = (out / "collect" / task).string();
    // A collection of the task into `folder` (the demonstrations, a round's, the matched ones).
    const auto collect_args = [&](int episodes, std::uint64_t first_seed,
                                  const std::string& folder) {
      return std::vector<std::string>{"collect",
                                      "--task",
                                      task,
                                      "--episodes",
                                      std::to_string(episodes),
                                      "--first-seed",
                                      std::to_string(first_seed),
                                      "--cameras",
                                      s.cameras,
                                      "--out",
                                      folder};
    };
    // The 2-arm re-render of each kept episode goes with its collection (--two-arm), into
    // data_2arms beside it: the non-AV configurations train on it, as the paper does.
    c.args = collect_args(s.episodes, s.first_seed, c.dir + "/data");
    if (any_two_arm) c.args.push_back("--two-arm");
    units.push_back(c);
    for (const auto& cfg : s.configurations) {
      const bool av = act::configuration_uses_av(cfg);
      const auto data = c.dir + (av ? "/data" : "/data_2arms");
      // The same file gives the same seed for the cell on any executor; every round of a cell
      // trains from the same seed, so that its policies differ by their data alone.
      const auto seed = fnv1a(std::to_string(s.seed) + "/" + task + "/" + cfg) % 1000000007ULL;
      const auto cell = [&](const std::string& variant) {
        return variant.empty() ? cfg : cfg + "_" + variant;
      };
      const auto suffix = [](const std::string& variant) {
        return variant.empty() ? std::string() : ":" + variant;
      };
      // A training on `datasets` (the first the demonstrations) and its evaluation.
      const auto train_and_eval = [&](const std::string& variant, const std::string& stage,
                                      const std::vector<std::string>& datasets,
                                      const std::vector<std::string>& deps) {
        SweepUnit t;
        t.id = "train:" + task + ":" + cfg + suffix(variant);
        t.stage = stage;
        t.task = task;
        t.configuration = cfg;
        t.variant = variant;
        t.datasets = datasets;
        t.dir = (out / "train" / task / cell(variant)).string();
        t.deps = deps;
        t.ranks = s.ranks;
        t.args = {"train", "--dataset", datasets.front()};
        for (std::size_t i = 1; i < datasets.size(); ++i)
          t.args.insert(t.args.end(), {"--add-dataset", datasets[i]});
        if (variant.rfind("dagger", 0) == 0) {
          t.args.insert(t.args.end(), {"--labels", s.labels});
          if (s.labels == "weighted")
            t.args.insert(t.args.end(), {"--policy-weight", number(s.policy_weight)});
        }
        t.args.insert(t.args.end(), {"--cameras",
                                     cfg,
                                     "--preset",
                                     s.preset,
                                     "--image",
                                     s.image,
                                     "--chunk",
                                     std::to_string(s.chunk),
                                     "--steps",
                                     std::to_string(s.steps),
                                     "--batch",
                                     std::to_string(s.batch),
                                     "--lr",
                                     number(s.lr),
                                     "--lr-backbone",
                                     number(s.lr_backbone),
                                     "--seed",
                                     std::to_string(seed),
                                     "--checkpoint-every",
                                     std::to_string(s.checkpoint_every),
                                     "--threads",
                                     std::to_string(s.threads),
                                     "--out",
                                     t.dir,
                                     "--resume",
                                     "--json"});
        if (s.device != "cpu") t.args.insert(t.args.end(), {"--device", s.device});
        if (s.trainer == "lerobot") {
          // lerobot-train on the collection exported with this configuration's cameras (into
          // the unit's folder), at the same sizes and rates; its checkpoints land in
          // t.dir/checkpoints.
          t.args.insert(t.args.end(), {"--trainer", "lerobot", "--lerobot-train", s.lerobot_train,
                                       "--codec", s.codec});
          for (const auto& a : s.lerobot_args)
            t.args.insert(t.args.end(), {"--lerobot-arg", a});
        }
        if (s.dropout >= 0) t.args.insert(t.args.end(), {"--dropout", number(s.dropout)});
        units.push_back(t);
        SweepUnit e;
        e.id = "eval:" + task + ":" + cfg + suffix(variant);
        e.stage = "eval";
        e.task = task;
        e.configuration = cfg;
        e.variant = variant;
        e.datasets = datasets;
        e.dir = (out / "eval" / task / cell(variant)).string();
        e.deps = {t.id};
        e.args = {"eval",
                  "--checkpoint",
                  t.dir + "/checkpoints/last",
                  "--task",
                  task,
                  "--episodes",
                  std::to_string(s.eval_episodes),
                  "--seed-start",
                  std::to_string(s.eval_seed_start),
                  "--dataset",
                  c.dir + "/data",  // the collection's seeds (the re-render has the same)
                  "--jobs",
                  std::to_string(s.eval_jobs),
                  "--videos",
                  "0",
                  "--out",
                  e.dir,
                  "--json"};
        if (s.eval_ticks > 0)
          e.args.insert(e.args.end(), {"--ticks", std::to_string(s.eval_ticks)});
        units.push_back(e);
        return t;
      };
      SweepUnit policy = train_and_eval("", "train", {data}, {c.id});
      // DAgger rounds: round k's policy drives, the demonstrator corrects; the next trains on
      // everything so far. Beside it, plain behaviour cloning at the same demonstrated ticks.
      std::vector<std::string> corrections, dagger_ids;
      for (int k = 1; k <= s.dagger_rounds; ++k) {
        const auto round = std::to_string(k);
        // A collection of round k: "dagger" (the policy corrected) or "match" (BC's).
        const auto round_unit = [&](const std::string& kind, const std::string& variant) {
          SweepUnit u;
          u.id = kind + ":" + task + ":" + cfg + ":" + round;
          u.stage = kind + round;
          u.task = task;
          u.configuration = cfg;
          u.variant = variant + round;
          u.dir = (out / kind / task / cfg / ("round" + round)).string();
          return u;
        };
        SweepUnit d = round_unit("dagger", "dagger");
        d.deps = {policy.id};
        const auto attempts = s.dagger_attempts_per_round();
        const auto first = s.dagger_first_seed +
                           static_cast<std::uint64_t>(attempts) * static_cast<std::uint64_t>(k - 1);
        d.args = collect_args(s.dagger_episodes, first, d.dir + "/data");
        d.args.insert(
            d.args.end(),
            {"--dagger", "--checkpoint", policy.dir + "/checkpoints/last/pretrained_model",
             "--max-attempts", std::to_string(attempts), "--stall-s", number(s.stall_s), "--lost-s",
             number(s.lost_s), "--max-ticks", std::to_string(s.dagger_max_ticks)});
        units.push_back(d);
        corrections.push_back(d.dir + "/data");
        dagger_ids.push_back(d.id);
        SweepUnit m = round_unit("match", "bc");
        m.deps = dagger_ids;
        m.args = collect_args(s.matched_cap(k), s.matched_first_seed, m.dir + "/data");
        for (const auto& folder : corrections)
          m.args.insert(m.args.end(), {"--match-ticks", folder});
        units.push_back(m);
        std::vector<std::string> with = {data};
        with.insert(with.end(), corrections.begin(), corrections.end());
        policy = train_and_eval("dagger" + round, "train" + round, with, {d.id});
        train_and_eval("bc" + round, "train" + round, {data, m.dir + "/data"}, {m.id});
      }
    }
  }
  SweepUnit r;
  r.id = "report";
  r.stage = "report";
  r.dir = (out / "report").string();
  // No dependencies: the report runs after the evaluations whatever became of them, and names
  // the cells that are missing.
  r.args = {"sweep", "report", s.file};
  units.push_back(r);
  // Stage order: collect, train, [dagger1, match1, train1, ...], eval, report.
  const auto stages = sweep_stages(s);
  std::stable_sort(units.begin(), units.end(), [&](const SweepUnit& a, const SweepUnit& b) {
    return std::find(stages.begin(), stages.end(), a.stage) <
           std::find(stages.begin(), stages.end(), b.stage);
  });
  return units;
}

std::vector<std::string> sweep_missing_programs(const SweepSpec& s) {
  std::vector<std::string> missing;
  if (s.trainer == "lerobot") {
    std::istringstream words(s.lerobot_train);
    std::string program;
    words >> program;
    if (find_program(program).empty())
      missing.push_back("train.trainer is lerobot, but " + program +
                        " is not installed here: pip install lerobot in the Python that trains "
                        "(or set train.lerobot_train to its lerobot-train); on a cluster, run "
                        "this where the jobs run");
  }
  return missing;
}

UnitState unit_state(const SweepSpec& s, const SweepUnit& u) {
  if (fs::exists(marker(s, u, "done"))) return UnitState::kDone;
  if (fs::exists(marker(s, u, "failed"))) return UnitState::kFailed;
  return UnitState::kPending;
}

std::string unit_log(const SweepSpec& s, const SweepUnit& u) {
  return (fs::path(s.out) / "logs" / (safe_name(u.id) + ".log")).string();
}

json unit_record(const SweepSpec& s, const SweepUnit& u) {
  for (const char* kind : {"done", "failed"}) {
    const auto p = marker(s, u, kind);
    if (fs::exists(p)) return hal::read_json_file(p.string(), "unit record");
  }
  return json::object();
}

bool run_unit(const SweepSpec& s, const SweepUnit& u, const UnitLauncher& l,
              const std::atomic<bool>* stop) {
  if (unit_state(s, u) == UnitState::kDone) return true;
  for (const auto& d : u.deps)
    if (!fs::exists(marker(s, d, "done"))) return false;
  std::error_code ec;
  fs::remove(marker(s, u, "failed"), ec);
  // An evaluation killed half-way is redone from nothing, never half-used; collection and
  // training continue from their last whole episode / checkpoint themselves.
  if (stage_kind(u.stage) == "eval") fs::remove_all(u.dir, ec);
  const auto log = unit_log(s, u);
  fs::create_directories(fs::path(log).parent_path());
  const auto& res = s.resources_of(u.stage);
  const double started = now_s();
  int code = 0, attempts = 0;
  for (attempts = 1; attempts <= 1 + s.retries; ++attempts) {
    {
      std::ofstream f(log, std::ios::app);
      f << "== " << u.id << ", attempt " << attempts << " of " << 1 + s.retries << ": avaloha";
      for (const auto& a : u.args)
        f << " " << a;
      f << "\n";
    }
    code = attempt(u, l, log);
    if (code == 0 && output_present(s, u)) {
      const double finished = now_s();
      write_json_atomically(marker(s, u, "done"), {{"id", u.id},
                                                   {"stage", u.stage},
                                                   {"args", u.args},
                                                   {"attempts", attempts},
                                                   {"started", started},
                                                   {"finished", finished},
                                                   {"wall_s", finished - started},
                                                   {"cpus", res.cpus},
                                                   {"gpus", res.gpus},
                                                   {"ranks", u.ranks},
                                                   {"log", log}});
      return true;
    }
    if (stop && stop->load()) return false;  // stopped, not failed: no marker, no retry
    if (code == 0) code = -1;                // exited 0 without its output
  }
  const double finished = now_s();
  write_json_atomically(marker(s, u, "failed"), {{"id", u.id},
                                                 {"stage", u.stage},
                                                 {"args", u.args},
                                                 {"attempts", attempts - 1},
                                                 {"exit", code},
                                                 {"started", started},
                                                 {"finished", finished},
                                                 {"log", log},
                                                 {"log_tail", tail_of(log, 15)}});
  return false;
}

int run_sweep_local(const SweepSpec& s, const UnitLauncher& l, int jobs,
                    const std::function<void(const SweepProgress&)>& progress,
                    const std::atomic<bool>* stop) {
  const auto units = plan_sweep(s);
  int not_done = 0;
  bool ran_any = false;
  for (const auto& stage : sweep_stages(s)) {
    // The report is made again whenever anything before it ran (it is cheap and must be of now).
    if (stage == "report" && ran_any) fs::remove(marker(s, "report", "done"));
    std::vector<const SweepUnit*> todo;
    int total = 0, done = 0;
    for (const auto& u : units) {
      if (u.stage != stage) continue;
      ++total;
      if (unit_state(s, u) == UnitState::kDone)
        ++done;
      else
        todo.push_back(&u);
    }
    if (todo.empty()) continue;
    ran_any = true;
    const int hw = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
    const int need = s.resources_of(stage).cpus * (stage_kind(stage) == "train" ? s.ranks : 1);
    const int pool = std::max(
        1, std::min<int>(static_cast<int>(todo.size()), jobs > 0 ? jobs : hw / std::max(1, need)));
    SweepProgress p;
    p.stage = stage;
    p.total = total;
    p.done = done;
    std::mutex m;
    std::atomic<std::size_t> next{0};
    const auto t0 = std::chrono::steady_clock::now();
    int ran = 0;
    auto worker = [&] {
      for (;;) {
        if (stop && stop->load()) return;  // no new unit; the running ones finish or stop
        const std::size_t i = next++;
        if (i >= todo.size()) return;
        const auto& u = *todo[i];
        const bool ok = run_unit(s, u, l, stop);
        std::lock_guard lock(m);
        const auto state = unit_state(s, u);
        if (ok) {
          ++p.done;
          ++ran;
          p.last = u.id + " done";
        } else if (state == UnitState::kFailed) {
          ++p.failed;
          ++ran;
          p.last = u.id + " FAILED (log: " + unit_log(s, u) + ")";
        } else {
          ++p.skipped;
          p.last = u.id + (stop && stop->load() ? " stopped (Ctrl-C); it runs again next time"
                                                : " skipped: what it needs did not finish");
        }
        p.elapsed_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
        const int left = static_cast<int>(todo.size()) - (p.done - done) - p.failed - p.skipped;
        p.left_s = ran > 0 ? p.elapsed_s / ran * left / pool : -1;
        if (progress) progress(p);
      }
    };
    std::vector<std::thread> threads;
    for (int k = 0; k < pool; ++k)
      threads.emplace_back(worker);
    for (auto& t : threads)
      t.join();
    not_done += p.failed + p.skipped;
    if (stop && stop->load()) {
      for (const auto& u : units)
        not_done += unit_state(s, u) != UnitState::kDone && u.stage != stage;
      break;
    }
  }
  return not_done;
}

// ---- Slurm ---------------------------------------------------------------------------------

namespace {
std::string run_capture(const std::string& cmd, int* code) {
  std::string out;
  if (FILE* f = ::popen((cmd + " 2>&1").c_str(), "r")) {
    char buf[4096];
    while (std::fgets(buf, sizeof buf, f))
      out += buf;
    const int st = ::pclose(f);
    if (code) *code = WIFEXITED(st) ? WEXITSTATUS(st) : 1;
  } else if (code) {
    *code = 127;
  }
  return out;
}

std::string shell_quote(const std::string& s) {
  std::string q = "'";
  for (const char c : s)
    q += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return q + "'";
}
}  // namespace

namespace {

// OUT/slurm/jobs.json: {"submissions": [{"number": N, "jobs": {stage: id}}]}; a file from before
// submissions were numbered ({stage: id}) is submission 0.
json read_submissions(const fs::path& file) {
  if (!fs::exists(file)) return json::array();
  const json j = hal::read_json_file(file.string(), "slurm jobs");
  if (j.is_object() && j.contains("submissions") && j["submissions"].is_array())
    return j["submissions"];
  if (j.is_object()) return json::array({{{"number", 0}, {"jobs", j}}});
  throw ConfigError(file.string() + " is not a list of submissions: move it away");
}

std::string beside(const std::string& command, const std::string& tool) {
  const auto slash = command.rfind('/');
  return slash == std::string::npos ? tool : command.substr(0, slash + 1) + tool;
}

}  // namespace

SweepUnit slurm_unit(const SweepSpec& s, const std::string& stage, int index, int submission) {
  const auto list = submission > 0
                        ? fs::path(s.out) / "slurm" / ("submission_" + std::to_string(submission)) /
                              (stage + ".units")
                        : fs::path(s.out) / "slurm" / (stage + ".units");
  std::ifstream f(list);
  if (!f) throw ConfigError(list.string() + " cannot be read: submit the sweep first");
  std::string id;
  for (int i = 0; std::getline(f, id); ++i)
    if (i == index) {
      for (const auto& u : plan_sweep(s))
        if (u.id == id) return u;
      throw ConfigError(list.string() + ": unit " + id + " is not in " + s.file);
    }
  throw ConfigError(list.string() + " has no line " + std::to_string(index));
}

SlurmSubmission submit_sweep_slurm(const SweepSpec& s, const UnitLauncher& l,
                                   const std::string& sbatch) {
  const auto units = plan_sweep(s);
  const fs::path dir = fs::path(s.out) / "slurm";
  json history = read_submissions(dir / "jobs.json");
  SlurmSubmission result;
  if (!history.empty()) {
    // What Slurm still holds of the earlier submissions (array jobs by their master id).
    std::set<std::string> ids;
    for (const auto& sub : history)
      for (const auto& [stage, id] : sub["jobs"].items())
        ids.insert(id.get<std::string>());
    const std::string squeue = beside(sbatch, "squeue");
    int code = 0;
    const auto listing = run_capture(squeue + " -h -a -o '%A %T %r'", &code);
    if (code != 0)
      throw ConfigError("cannot ask Slurm whether this sweep's earlier jobs still run (" + squeue +
                        " exit " + std::to_string(code) + "): " + listing);
    std::map<std::string, std::pair<std::string, std::string>> held;  // id -> state, reason
    std::istringstream lines(listing);
    for (std::string line; std::getline(lines, line);) {
      std::istringstream f(line);
      std::string id, state, reason;
      f >> id >> state;
      std::getline(f, reason);
      if (ids.count(id)) held[id] = {state, reason};
    }
    // A submission is a chain, each stage afterok on the one before. A stage whose job has
    // ended (gone from the queue, or in an end state) left a marker for every unit it ran,
    // done or failed (a unit that fails records it and exits 0); a unit with neither means its
    // job was cancelled or killed, so the pending stages after it can never run. That is read
    // from the sweep's own markers, at once: Slurm marks only the first dependent, and only in a
    // later scheduling pass (DependencyNeverSatisfied, also taken).
    const auto planned = plan_sweep(s);
    const auto unfinished = [&](int number, const std::string& stage) {
      const fs::path list =
          number > 0 ? dir / ("submission_" + std::to_string(number)) / (stage + ".units")
                     : dir / (stage + ".units");
      std::ifstream f(list);
      for (std::string id; std::getline(f, id);)
        for (const auto& u : planned)
          if (u.id == id && unit_state(s, u) == UnitState::kPending) return true;
      return false;
    };
    const auto ended = [](const std::string& state) {
      return state == "COMPLETED" || state == "CANCELLED" || state == "FAILED" ||
             state == "TIMEOUT" || state == "OUT_OF_MEMORY" || state == "NODE_FAIL" ||
             state == "PREEMPTED" || state == "BOOT_FAIL" || state == "DEADLINE";
    };
    std::set<std::string> active, stale;
    for (const auto& sub : history) {
      bool broken = false;
      for (const auto& stage : sweep_stages(s)) {
        if (!sub["jobs"].contains(stage)) continue;
        const std::string id = sub["jobs"][stage];
        const auto it = held.find(id);
        if (it == held.end() || ended(it->second.first)) {
          broken = broken || unfinished(sub.value("number", 0), stage);
          continue;
        }
        const auto& [state, reason] = it->second;
        if (state == "PENDING" &&
            (broken || reason.find("DependencyNeverSatisfied") != std::string::npos)) {
          stale.insert(id);
          broken = true;
        } else {
          active.insert(id + " " + state);
        }
      }
    }
    if (!active.empty()) {
      std::string names;
      for (const auto& a : active)
        names += (names.empty() ? "" : ", ") + a;
      throw ConfigError("this sweep's earlier submission still has jobs in Slurm (" + names +
                        "): wait for them (avaloha sweep status " + s.file +
                        "), or scancel them and submit again");
    }
    if (!stale.empty()) {
      std::string list;
      for (const auto& id : stale)
        list += " " + id;
      const auto said = run_capture(beside(sbatch, "scancel") + list, &code);
      if (code != 0)
        throw ConfigError("scancel" + list + " (jobs that can never run) failed: " + said);
      result.cancelled.assign(stale.begin(), stale.end());
    }
  }
  result.number = 1;
  for (const auto& sub : history)
    result.number = std::max(result.number, sub.value("number", 0) + 1);
  const fs::path lists = dir / ("submission_" + std::to_string(result.number));
  fs::create_directories(dir / "logs");
  std::map<std::string, std::string>& jobs = result.jobs;
  std::string previous;
  for (const auto& stage : sweep_stages(s)) {
    const bool multi_rank = stage_kind(stage) == "train";
    if (stage == "report" && !previous.empty())  // made again after what runs before it
      fs::remove(marker(s, "report", "done"));
    std::vector<std::string> ids;
    int ranks = 1;
    for (const auto& u : units)
      if (u.stage == stage && unit_state(s, u) != UnitState::kDone) {
        ids.push_back(u.id);
        ranks = std::max(ranks, u.ranks);
      }
    if (ids.empty()) continue;
    fs::create_directories(lists);
    {
      std::ofstream f(lists / (stage + ".units"));
      for (const auto& id : ids)
        f << id << "\n";
    }
    const auto& r = s.resources_of(stage);
    std::ostringstream sh;
    sh << "#!/bin/bash\n"
       << "#SBATCH --job-name=" << s.name << "-" << stage << "\n"
       << "#SBATCH --array=0-" << ids.size() - 1 << "\n"
       << "#SBATCH --cpus-per-task=" << r.cpus << "\n"
       << "#SBATCH --mem=" << static_cast<long>(r.mem_gb * 1024) << "M\n"
       << "#SBATCH --time=" << r.time_min << "\n"
       << "#SBATCH --output=" << (dir / "logs" / (stage + "_%a.out")).string() << "\n"
       << "#SBATCH --open-mode=append\n"
       << "#SBATCH --requeue\n";
    if (multi_rank && ranks > 1) sh << "#SBATCH --ntasks=" << ranks << "\n";
    if (r.gpus > 0) sh << "#SBATCH --gres=gpu:" << r.gpus << "\n";
    if (!s.slurm_partition.empty()) sh << "#SBATCH --partition=" << s.slurm_partition << "\n";
    if (!s.slurm_account.empty()) sh << "#SBATCH --account=" << s.slurm_account << "\n";
    for (const auto& e : s.slurm_extra)
      sh << "#SBATCH " << e << "\n";
    // The unit records its own failure after its retries and exits 0, so the stages after it
    // run for every other cell (afterok); a preempted task is requeued and continues.
    if (multi_rank && ranks > 1)  // the ranks' rendezvous: the allocation's first node
      sh << "export MASTER_ADDR=$(scontrol show hostnames \"$SLURM_JOB_NODELIST\" | head -n1)\n"
         << "export MASTER_PORT=$((20000 + SLURM_JOB_ID % 20000))\n";
    sh << "exec " << shell_quote(l.avaloha) << " sweep unit " << shell_quote(s.file) << " --stage "
       << stage << " --index \"$SLURM_ARRAY_TASK_ID\" --submission " << result.number
       << (multi_rank && ranks > 1 ? " --srun" : "") << "\n";
    const auto script = dir / (stage + ".sbatch");
    {
      std::ofstream f(script);
      f << sh.str();
    }
    std::string cmd = sbatch + " --parsable";
    if (!previous.empty()) cmd += " --dependency=afterok:" + previous;
    cmd += " " + shell_quote(script.string());
    int code = 0;
    auto out = run_capture(cmd, &code);
    out.erase(out.find_last_not_of(" \n\r\t") + 1);
    const auto id = out.substr(0, out.find(';'));
    if (code != 0 || id.empty() || id.find_first_not_of("0123456789") != std::string::npos)
      throw std::runtime_error("sbatch refused " + script.string() + " (exit " +
                               std::to_string(code) + "): " + out);
    jobs[stage] = id;
    previous = id;
  }
  if (jobs.empty()) {
    result.number = 0;
    return result;
  }
  json j = json::object();
  for (const auto& [stage, id] : jobs)
    j[stage] = id;
  history.push_back({{"number", result.number}, {"jobs", j}});
  write_json_atomically(dir / "jobs.json", {{"submissions", history}});
  return result;
}

json sweep_status(const SweepSpec& s, bool ask_slurm) {
  json units = json::array();
  std::map<std::string, std::map<std::string, int>> counts;
  for (const auto& u : plan_sweep(s)) {
    const auto st = unit_state(s, u);
    const char* name = st == UnitState::kDone     ? "done"
                       : st == UnitState::kFailed ? "failed"
                                                  : "pending";
    ++counts[u.stage][name];
    json e = {{"id", u.id}, {"stage", u.stage}, {"state", name}};
    const auto rec = unit_record(s, u);
    if (rec.contains("wall_s")) e["wall_s"] = rec["wall_s"];
    if (rec.contains("log")) e["log"] = rec["log"];
    if (st == UnitState::kFailed) e["log_tail"] = rec.value("log_tail", "");
    units.push_back(e);
  }
  json out = {{"sweep", s.file}, {"out", s.out}, {"units", units}, {"stages", counts}};
  const auto jobs_file = fs::path(s.out) / "slurm" / "jobs.json";
  if (ask_slurm && fs::exists(jobs_file)) {
    const auto history = read_submissions(jobs_file);
    std::string ids;
    json jobs = json::object();  // the newest submission's, by stage
    for (const auto& sub : history) {
      jobs = sub["jobs"];
      for (const auto& [stage, id] : sub["jobs"].items())
        ids += (ids.empty() ? "" : ",") + id.get<std::string>();
    }
    int code = 0;
    out["slurm"] = {{"jobs", jobs},
                    {"submissions", history},
                    {"squeue", run_capture("squeue -h -j " + ids + " -o '%i %T %r'", &code)},
                    {"sacct", run_capture("sacct -n -P -X -j " + ids +
                                              " -o JobID,JobName,State,ExitCode,Elapsed",
                                          &code)}};
  }
  return out;
}

std::pair<double, double> wilson_interval(int k, int n) {
  if (n <= 0) return {0.0, 0.0};
  const double z = 1.959963984540054, p = static_cast<double>(k) / n;
  const double den = 1 + z * z / n;
  const double centre = (p + z * z / (2.0 * n)) / den;
  const double half = z * std::sqrt(p * (1 - p) / n + z * z / (4.0 * n * n)) / den;
  return {100.0 * std::max(0.0, centre - half), 100.0 * std::min(1.0, centre + half)};
}

}  // namespace avaloha::app
