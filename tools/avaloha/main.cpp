// avaloha: the one command of the AV-ALOHA stack; each job is a subcommand with --help. Built as
// three programs (tools/CMakeLists.txt): `avaloha` hands a call that needs video or libtorch to
// `avaloha-media` or `avaloha-learn` beside it, with the same arguments.
#include <CLI/CLI.hpp>

#include "common.hpp"
#ifdef AVALOHA_WITH_MEDIA
#include "app/lerobot_recorder.hpp"
#include "app/uvc_cameras.hpp"
#include "teleop_command.hpp"
#endif
#ifdef AVALOHA_WITH_ACT
#include "app/act_controller.hpp"
#endif

namespace cli = avaloha::cli;

int main(int argc, char** argv) {
  cli::set_program_args(argc, argv);
#ifdef AVALOHA_WITH_MEDIA
  avaloha::app::register_uvc_cameras();
  avaloha::app::register_lerobot_recording();
  cli::register_browser_teleop();
#endif
#ifdef AVALOHA_WITH_ACT
  avaloha::app::register_act_controller();
#endif
#ifndef AVALOHA_BUS_ONLY
  const cli::Program here =
#if defined(AVALOHA_WITH_ACT)
      cli::Program::kLearn;
#elif defined(AVALOHA_WITH_MEDIA)
      cli::Program::kMedia;
#else
      cli::Program::kCore;
#endif
  // A subcommand this program lacks goes to the one that has it, before any parsing.
  const cli::Program wanted = cli::program_for(argc, argv);
  if (wanted > here) return cli::exec_program(wanted);
#endif

  CLI::App app{
      "avaloha: the AV-ALOHA robot stack (bus tools, simulation, teleoperation, learning)"};
  app.set_version_flag("--version", "avaloha 0.1.0");
  app.require_subcommand(1);
  cli::register_dxl(app);
#ifdef AVALOHA_WITH_KIN
  cli::register_kin(app);
#endif
#ifndef AVALOHA_BUS_ONLY
  CLI::App* sim = cli::register_sim(app);
  cli::register_run(app);
  cli::register_teleop(app);
  cli::register_collect(app);
  cli::register_recover(app);
#ifdef AVALOHA_WITH_MEDIA
  cli::register_dataset(app);
  cli::register_demo(app);
  cli::register_replay(app);
  cli::register_bench(app);
  cli::register_bringup(app);
  cli::register_sweep(app);
  cli::register_sim_render(sim);
  cli::register_gaze(sim);
#endif
#ifdef AVALOHA_WITH_ACT
  cli::register_train(app);
  cli::register_eval(app);
  cli::register_act(app);
#endif
  // What this program hands over is still listed, so --help shows every subcommand.
  cli::list_forwarded(app, *sim, here);
#endif
  try {
    app.parse(argc, argv);
  } catch (const CLI::RuntimeError& e) {
    return app.exit(e);  // a command's own exit code (run_subcommand)
  } catch (const CLI::ParseError& e) {
    // --help and --version: 0. A flag CLI11 refuses (a range, a path that is not there) is a
    // usage error like those the commands name themselves: 2, whichever check it was.
    return app.exit(e) == 0 ? 0 : 2;
  }
  return 0;
}
