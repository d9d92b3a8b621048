// The headset front end of `avaloha teleop --browser`, behind an interface: only avaloha-media
// links the server, GStreamer and OpenSSL; the other programs hand such a call over to it.
#pragma once

#include <functional>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>

#include "app/run_config.hpp"
#include "app/session.hpp"
#include "host/teleop.hpp"

namespace avaloha::cli {

class BrowserFrontEnd {
 public:
  virtual ~BrowserFrontEnd() = default;
  virtual host::teleop::Source& source() = 0;
  virtual app::SessionHooks& hooks() = 0;
  virtual void attach(app::Session* session, int episode) = 0;
  virtual bool page_gone() const = 0;
  virtual nlohmann::json timings() const = 0;
};
// Serves the page (prints its URL, QR code and certificate); throws app::ConfigError.
using BrowserFactory = std::function<std::unique_ptr<BrowserFrontEnd>(
    const app::BrowserConfig& browser, const std::string& token, double stop_ms,
    bool banner_to_stderr)>;
void set_browser_factory(BrowserFactory factory);
void register_browser_teleop();  // avaloha-media's main: sets the factory

}  // namespace avaloha::cli
