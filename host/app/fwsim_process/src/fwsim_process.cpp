#include "app/fwsim_process.hpp"

#include <pthread.h>

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <filesystem>
#include <nlohmann/json.hpp>

namespace avaloha::app {

namespace {
// A write to the child's stdin that cannot raise SIGPIPE when the child is gone (EPIPE instead):
// SIGPIPE blocked for the write and a pending one taken back, so the process's disposition stays
// what its owner chose.
ssize_t write_quietly(int fd, const void* data, std::size_t size) {
  sigset_t pipe_set, old;
  sigemptyset(&pipe_set);
  sigaddset(&pipe_set, SIGPIPE);
  pthread_sigmask(SIG_BLOCK, &pipe_set, &old);
  const ssize_t n = ::write(fd, data, size);
  if (n < 0 && errno == EPIPE) {
    const timespec zero{0, 0};
    while (sigtimedwait(&pipe_set, nullptr, &zero) > 0) {
    }
  }
  pthread_sigmask(SIG_SETMASK, &old, nullptr);
  return n;
}
}  // namespace

std::string FirmwareSimProcess::default_executable() {
  if (const char* env = std::getenv("AVALOHA_FIRMWARE_SIM"); env != nullptr && *env) return env;
  std::error_code ec;
  const auto self = std::filesystem::read_symlink("/proc/self/exe", ec);
  if (ec) return "avaloha-firmware-sim";
  return (self.parent_path() / "avaloha-firmware-sim").string();
}

Expected<FirmwareSimProcess, std::string> FirmwareSimProcess::start(
    const std::string& executable, const std::vector<std::string>& args) {
  if (access(executable.c_str(), X_OK) != 0) {
    return unexpected("firmware-sim not found at " + executable +
                      " (build it, or set AVALOHA_FIRMWARE_SIM)");
  }
  int to_child[2];
  int from_child[2];
  if (pipe2(to_child, O_CLOEXEC) != 0 || pipe2(from_child, O_CLOEXEC) != 0) {
    return unexpected(std::string("pipe: ") + std::strerror(errno));
  }
  std::vector<std::string> argv_s = {executable, "--json"};
  argv_s.insert(argv_s.end(), args.begin(), args.end());
  std::vector<char*> argv;
  for (auto& a : argv_s)
    argv.push_back(a.data());
  argv.push_back(nullptr);
  const pid_t parent = getpid();
  const pid_t pid = fork();
  if (pid < 0) return unexpected(std::string("fork: ") + std::strerror(errno));
  if (pid == 0) {
    // Die with the parent so a crashed test leaves no servo chain behind.
    prctl(PR_SET_PDEATHSIG, SIGTERM);
    if (getppid() != parent) _exit(1);
    // Its own process group: Ctrl-C in the terminal reaches the host only, which then stops
    // the servos and this process in order (else both got SIGINT and the host wrote to a pipe
    // nobody read).
    setpgid(0, 0);
    dup2(to_child[0], STDIN_FILENO);
    dup2(from_child[1], STDOUT_FILENO);
    execv(executable.c_str(), argv.data());
    _exit(127);
  }
  close(to_child[0]);
  close(from_child[1]);
  FirmwareSimProcess p;
  p.pid_ = pid;
  p.in_fd_ = to_child[1];
  p.out_fd_ = from_child[0];
  const std::string first = p.read_line(std::chrono::milliseconds(10000));
  try {
    const auto j = nlohmann::json::parse(first);
    if (j.is_object() && j.contains("error") && j["error"].is_string()) {
      p.stop();
      return unexpected("firmware-sim: " + j["error"].get<std::string>());
    }
    for (const auto& b : j.at("buses")) {
      p.ptys_[b.at("name").get<std::string>()] = b.at("pty").get<std::string>();
    }
  } catch (const std::exception&) {
    p.stop();
    return unexpected("firmware-sim did not start (" + executable + "); it said: '" + first + "'");
  }
  return p;
}

FirmwareSimProcess::FirmwareSimProcess(FirmwareSimProcess&& o) noexcept
    : pid_(o.pid_),
      in_fd_(o.in_fd_),
      out_fd_(o.out_fd_),
      pending_(std::move(o.pending_)),
      ptys_(std::move(o.ptys_)) {
  o.pid_ = -1;
  o.in_fd_ = o.out_fd_ = -1;
}

FirmwareSimProcess::~FirmwareSimProcess() {
  stop();
}

std::string FirmwareSimProcess::pty(const std::string& bus) const {
  const auto it = ptys_.find(bus);
  return it == ptys_.end() ? "" : it->second;
}

std::string FirmwareSimProcess::read_line(std::chrono::milliseconds timeout) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  for (;;) {
    const auto nl = pending_.find('\n');
    if (nl != std::string::npos) {
      std::string line = pending_.substr(0, nl);
      pending_.erase(0, nl + 1);
      return line;
    }
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(
        deadline - std::chrono::steady_clock::now());
    if (left.count() <= 0 || out_fd_ < 0) return "";
    pollfd p{out_fd_, POLLIN, 0};
    if (poll(&p, 1, static_cast<int>(left.count())) <= 0) continue;
    char buf[4096];
    const ssize_t n = ::read(out_fd_, buf, sizeof buf);
    if (n <= 0) return "";
    pending_.append(buf, static_cast<std::size_t>(n));
  }
}

std::string FirmwareSimProcess::command(const std::string& line,
                                        std::chrono::milliseconds timeout) {
  if (in_fd_ < 0) return "error firmware-sim is not running";
  if (!send(line + "\n")) return "error cannot write to firmware-sim (it is not running)";
  return next_answer(timeout);
}

bool FirmwareSimProcess::send(const std::string& bytes) {
  return in_fd_ >= 0 &&
         write_quietly(in_fd_, bytes.data(), bytes.size()) == static_cast<ssize_t>(bytes.size());
}

std::string FirmwareSimProcess::next_answer(std::chrono::milliseconds timeout) {
  // Skip event lines (e.g. replug notices) until the answer.
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  for (;;) {
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(
        deadline - std::chrono::steady_clock::now());
    if (left.count() <= 0) return "error no answer from firmware-sim";
    std::string r = read_line(left);
    if (r.rfind("{", 0) == 0 && r.find("\"event\":") != std::string::npos) continue;
    return r;
  }
}

void FirmwareSimProcess::stop() {
  if (pid_ <= 0) return;
  if (in_fd_ >= 0) {
    const char q[] = "quit\n";
    (void)write_quietly(in_fd_, q, sizeof q - 1);
    close(in_fd_);
    in_fd_ = -1;
  }
  int status = 0;
  for (int i = 0; i < 200; ++i) {
    if (waitpid(pid_, &status, WNOHANG) == pid_) {
      pid_ = -1;
      break;
    }
    usleep(10000);
  }
  if (pid_ > 0) {
    kill(pid_, SIGKILL);
    waitpid(pid_, &status, 0);
    pid_ = -1;
  }
  if (out_fd_ >= 0) close(out_fd_);
  out_fd_ = -1;
}

}  // namespace avaloha::app
