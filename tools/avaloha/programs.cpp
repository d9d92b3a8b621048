// The three programs behind `avaloha`: which one a command line needs, handing it over by exec
// with the same arguments, and the summaries of what is handed over, for --help.
#include <unistd.h>

#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <iostream>

#include "common.hpp"

namespace avaloha::cli {
namespace {
int g_argc = 0;
char** g_argv = nullptr;

struct Forwarded {
  const char* parent;  // "" top level, "sim"
  const char* name;
  Program program;
};
constexpr Forwarded kForwarded[] = {
    {"", "demo", Program::kMedia},      {"", "replay", Program::kMedia},
    {"", "bench", Program::kMedia},     {"", "bringup", Program::kMedia},
    {"sim", "render", Program::kMedia}, {"sim", "gaze", Program::kMedia},
    {"", "train", Program::kLearn},     {"", "eval", Program::kLearn},
    {"", "act", Program::kLearn},       {"", "sweep", Program::kMedia},
    {"", "dataset", Program::kMedia},
};

const char* program_name(Program p) {
  switch (p) {
    case Program::kCore:
      return "avaloha";
    case Program::kMedia:
      return "avaloha-media";
    case Program::kLearn:
      return "avaloha-learn";
  }
  return "avaloha";
}
}  // namespace

const char* summary(std::string_view subcommand) {
  struct Entry {
    std::string_view name;
    const char* text;
  };
  static constexpr Entry kSummaries[] = {
      {"demo",
       "the main job: a scripted peg insertion with active vision on the simulation, recorded "
       "with six cameras (--bus: firmware-sim's five buses driven at 50 Hz instead)"},
      {"replay",
       "inspect an episode, replay its actions in the simulation (--check) and export its "
       "cameras (--video, --sheet)"},
      {"bench",
       "latency of every stage of the tick on a run config's backend (sim, hil, dxl): bus round "
       "trip per arm vs its wire time, IK, controller/policy, camera frame age, render, physics, "
       "record, tick work, interval and jitter vs the period; table, JSON and a histogram plot"},
      {"bringup",
       "guided bring-up of an arm (the 7-DoF AV arm by default): discover (servos across baud "
       "rates, replacements moved into place), configure (modes, limits, the pan servo, "
       "shadows), zero and directions (torque off, by hand), sweep (slow wrist sweeps watching "
       "current, limits narrowed at a spike), camera (ZED Mini side-by-side check), write "
       "(calibration file + report). Each step shows its changes and asks before writing; exit 1 "
       "on a fault, 3 when a change was not approved"},
      {"render", "render every camera of a task at a seed"},
      {"gaze",
       "the AV arm watches points in turn (look-at + DLS, closed loop); images, video, gaze "
       "error"},
      {"train",
       "train ACT on a dataset of episodes (avaloha collect) for a camera configuration; "
       "checkpoints in LeRobot's layout under OUT/checkpoints/<step>/pretrained_model"},
      {"sweep",
       "the paper's experiment from one sweep file: tasks x camera configurations (collect, "
       "train, eval, report), resumable, here or on Slurm; the table with 95 % intervals"},
      {"act",
       "look into an ACT checkpoint: predict (the raw chunk of one recorded observation, no "
       "guard) and info (config, statistics, pipelines, whether LeRobot can load it)"},
      {"dataset",
       "datasets that leave the robot: export a folder of episodes as a LeRobot v3.0 dataset "
       "(lerobot-train reads it), and what a LeRobot dataset holds (info)"},
      {"eval",
       "roll ACT checkpoints out in the simulation on seeded starts, in parallel; the stage "
       "table (per stage, % of episodes) as markdown, CSV and a plot, and rollout videos"},
  };
  for (const auto& e : kSummaries)
    if (e.name == subcommand) return e.text;
  return "";
}

Program program_for(int argc, char** argv) {
  // The first two words that are not options: the subcommand and, for `sim`, its subcommand.
  std::string_view words[2];
  int n = 0;
  for (int i = 1; i < argc && n < 2; ++i) {
    if (argv[i][0] == '-') {
      if (n == 0) return Program::kCore;  // a top-level flag (--help, --version)
      break;
    }
    words[n++] = argv[i];
  }
  for (const auto& f : kForwarded) {
    if (f.parent[0] == '\0' && words[0] == f.name) return f.program;
    if (f.parent[0] != '\0' && words[0] == f.parent && words[1] == f.name) return f.program;
  }
  return Program::kCore;
}

void list_forwarded(CLI::App& app, CLI::App& sim, Program here) {
  for (const auto& f : kForwarded) {
    if (f.program <= here) continue;
    CLI::App& parent = f.parent[0] == '\0' ? app : sim;
    // Never reached: main() hands these over before parsing. allow_extras keeps CLI11 quiet.
    parent.add_subcommand(f.name, summary(f.name))->allow_extras();
  }
}

void set_program_args(int argc, char** argv) {
  g_argc = argc;
  g_argv = argv;
}

int exec_program(Program program) {
  std::error_code ec;
  const auto self = std::filesystem::read_symlink("/proc/self/exe", ec);
  const auto path = (ec ? std::filesystem::path(".") : self.parent_path()) / program_name(program);
  if (program == Program::kLearn)
    // libtorch's OpenMP workers spin at every barrier by default; on a machine with more
    // runnable processes than cores (the robot host's loop, recorder and cameras; a busy CI
    // box) each barrier then waits a time slice: training took 48.7 s instead of 8.6 s beside
    // two CPU-bound processes, the same idle (docs/BENCHMARKS.md). libgomp reads this when it
    // loads, so it is set here, before the exec; a user's own setting wins.
    ::setenv("OMP_WAIT_POLICY", "PASSIVE", 0);
  if (g_argv != nullptr && g_argc > 0) {
    std::vector<char*> args(g_argv, g_argv + g_argc);
    args.push_back(nullptr);
    ::execv(path.c_str(), args.data());
  }
  std::cerr << "avaloha: " << (g_argc > 1 ? g_argv[1] : "this") << " needs " << path.string()
            << (program == Program::kLearn ? " (a build with libtorch, AVALOHA_ACT=ON)" : "")
            << ": " << std::strerror(errno) << "; build it with `ninja -C build "
            << program_name(program) << "`\n";
  return 2;
}

}  // namespace avaloha::cli
