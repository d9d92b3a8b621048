// Every controller type a session runs, built in (hold, replay, look_at, wave, scripted, teleop)
// or registered by the programs that link it (act: libtorch), made through one registry; each
// brings its own episode rules (which ticks are recorded, what is added, whether it is kept).
#pragma once

#include <cstddef>
#include <cstdint>
#include <functional>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <utility>
#include <vector>

#include "app/backend.hpp"
#include "app/run_config.hpp"
#include "host/episode_writer.hpp"
#include "host/loop.hpp"

namespace avaloha::host::teleop {
class TeleopController;
class Source;
}  // namespace avaloha::host::teleop

namespace avaloha::app {

// What a controller is made for: its config, the backend it drives, the loop's settings.
struct ControllerContext {
  const ControllerConfig& config;
  const Backend& backend;
  const host::LoopConfig& loop;
  const std::string& where;
};

// How a recorded run ended, for a controller's episode rules.
struct EpisodeEnd {
  host::StopReason stop = host::StopReason::kStartFailed;
  int stage = -1, max_stage = -1;
};

// What becomes of a recorded run's episode.
enum class EpisodeVerdict : std::uint8_t {
  kKeep,          // finished under its final name
  kDiscard,       // removed: nothing of it stays
  kLeavePartial,  // left as .partial (a run that is no episode, yet worth `avaloha recover`)
};

// A controller type in a session: made from the config before anything is opened (it reads its
// files then), it makes the loop's controller once the backend exists, and says what an episode
// of it keeps. The defaults: every tick recorded, the episode kept.
class SessionController {
 public:
  virtual ~SessionController() = default;
  // The loop's controller for this backend. Throws ConfigError.
  virtual std::unique_ptr<host::Controller> make(const ControllerContext& ctx) = 0;
  // Ticks the run needs room for (0: the config's ticks, else a default).
  virtual std::size_t planned_ticks() const noexcept { return 0; }
  // The per-tick series this controller adds to the episode (name, width: EpisodeInfo::extras),
  // after the session's own.
  virtual std::vector<std::pair<std::string, int>> extras(const Backend&) const { return {}; }
  // The sink through which the episode gets its ticks (a teleop episode: start to stop only);
  // this controller's extras are the episode's series from `first_extra` on.
  virtual host::TickSink* episode_sink(host::EpisodeWriter& episode, std::size_t first_extra) {
    (void)first_extra;
    return &episode;
  }
  // At the end of a recorded run: adds this controller's attributes and tables, and says what
  // becomes of the episode.
  virtual EpisodeVerdict finish_episode(host::EpisodeWriter&, const EpisodeEnd&) {
    return EpisodeVerdict::kKeep;
  }
  // Adds to the run's report.
  virtual void report(nlohmann::json&) const {}
  // The teleop controller of a teleop session (nullptr otherwise): its status for a front end.
  virtual host::teleop::TeleopController* teleop() noexcept { return nullptr; }
};

// A plain controller: made for the backend, what it needs kept alive put in `keep`.
using ControllerFactory = std::function<std::unique_ptr<host::Controller>(
    const ControllerContext&, std::vector<std::shared_ptr<void>>& keep)>;

// What a session controller is made from. `teleop_source`: a front end's input (a browser, a
// trace of several episodes) that outlives the session; nullptr: the config's.
struct ControllerRequest {
  const RunConfig& run;
  const std::string& where;
  host::teleop::Source* teleop_source = nullptr;
};
using SessionControllerFactory =
    std::function<std::unique_ptr<SessionController>(const ControllerRequest&)>;

// The registry: one factory a type. The built-in types are there from the start.
void register_controller(ControllerType type, SessionControllerFactory factory);
// A plain controller type with the default episode rules (act).
void register_controller(ControllerType type, ControllerFactory factory);
bool has_controller(ControllerType type);
// The session controller of a request's type. Throws ConfigError (a type this program has not).
std::unique_ptr<SessionController> make_session_controller(const ControllerRequest& request);
// A front end's own plain controller (eval's loaded policy) with the default episode rules.
std::unique_ptr<SessionController> plain_session_controller(ControllerFactory factory);

}  // namespace avaloha::app
