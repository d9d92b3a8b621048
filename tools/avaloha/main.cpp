// avaloha: the one command of the AV-ALOHA stack; each job is a subcommand with --help.
#include <CLI/CLI.hpp>

#include "common.hpp"

int main(int argc, char** argv) {
  CLI::App app{
      "avaloha: the AV-ALOHA robot stack (bus tools, simulation, teleoperation, learning)"};
  app.set_version_flag("--version", "avaloha 0.1.0");
  app.require_subcommand(1);
  avaloha::cli::register_dxl(app);
  avaloha::cli::register_demo(app);
#ifdef AVALOHA_WITH_SIM
  avaloha::cli::register_sim(app);
  avaloha::cli::register_run(app);
  avaloha::cli::register_bringup(app);
  avaloha::cli::register_bench(app);
#ifdef AVALOHA_WITH_ACT
  avaloha::cli::register_train(app);
  avaloha::cli::register_eval(app);
#endif
  avaloha::cli::register_replay(app);
#endif
#ifdef AVALOHA_WITH_KIN
  avaloha::cli::register_kin(app);
#ifdef AVALOHA_WITH_SIM
  avaloha::cli::register_collect(app);
#endif
#endif
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  }
  return 0;
}
