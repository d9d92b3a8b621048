// `avaloha recover`: what a killed recording left (<episode>.partial) turned into an episode
// marked as cut, holding every tick up to its last flush point.
#include <filesystem>
#include <iostream>

#include "app/folder_lock.hpp"
#include "app/lerobot_recovery.hpp"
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
      "marked as cut (attribute recording_cut), with every tick up to its last flush point; or "
      "put right a LeRobot dataset a live recording was killed in (DIR): the episode being "
      "saved kept if it was committed, else taken out");
  r->add_option("file", o->file, "the unfinished recording (.partial), or a LeRobot dataset folder")
      ->required();
  r->add_option("--out", o->out, "the episode to write (default: FILE without .partial)");
  r->add_flag("--json", o->json, "print what was recovered as JSON");
  r->callback([o] {
    run_subcommand("recover", [&] {
      if (std::filesystem::is_directory(o->file)) {
        // A LeRobot dataset: never under a recorder that is writing it.
        const app::FolderLock lock(o->file, ".record.lock", "recorded into");
        const auto done = app::recover_lerobot_dataset(o->file);
        if (o->json) {
          print_json({{"dataset", o->file}, {"done", done}});
        } else {
          std::cout << o->file << ": "
                    << (done.empty() ? "nothing to put right"
                                     : std::to_string(done.size()) + " thing(s) put right")
                    << "\n";
          for (const auto& line : done)
            std::cout << "  " << line << "\n";
        }
        return 0;
      }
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
