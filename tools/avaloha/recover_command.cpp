// `avaloha recover`: what a killed recording left (<episode>.partial) turned into an episode
// marked as cut, holding every tick up to its last flush point.
#include <iostream>

#include "common.hpp"
#include "host/episode_recorder.hpp"

namespace avaloha::cli {

void register_recover(CLI::App& app) {
  struct Options {
    std::string file, out;
    bool json = false;
  };
  auto o = std::make_shared<Options>();
  auto* r = app.add_subcommand(
      "recover",
      "turn what a killed or crashed recording left (EPISODE.hdf5.partial) into an episode "
      "marked as cut (attribute recording_cut), with every tick up to its last flush point");
  r->add_option("file", o->file, "the unfinished recording (.partial)")->required();
  r->add_option("--out", o->out, "the episode to write (default: FILE without .partial)");
  r->add_flag("--json", o->json, "print what was recovered as JSON");
  r->callback([o] {
    run_subcommand("recover", [&] {
      std::string out = o->out;
      if (out.empty()) {
        out = o->file;
        const std::string suffix = ".partial";
        if (out.size() > suffix.size() && out.ends_with(suffix))
          out.resize(out.size() - suffix.size());
        else
          out += ".recovered.hdf5";
      }
      const auto rec = host::recover_episode(o->file, out);
      if (o->json) {
        print_json(
            {{"episode", rec.path}, {"ticks", rec.ticks}, {"was_finished", rec.was_finished}});
      } else {
        std::cout << rec.path << ": " << rec.ticks << " ticks"
                  << (rec.was_finished ? " (the recording had finished: copied whole)"
                                       : " recovered, marked as cut (recording_cut)")
                  << "\n";
      }
      return 0;
    });
  });
}

}  // namespace avaloha::cli
