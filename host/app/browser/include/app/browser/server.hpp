// The headset's one origin: HTTPS for the page and its script, a secure WebSocket (/ws) for
// signalling, status, pose fallback and JPEG fallback video; a session token on every request,
// the Origin checked, one headset at a time. Boost.Beast on its own thread.
#pragma once

#include <atomic>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "app/browser/messages.hpp"

namespace avaloha::app::browser {

struct ServerOptions {
  std::string listen = "127.0.0.1";  // loopback unless told otherwise
  int port = 8443;                   // 0: any free port (tests)
  std::string token;                 // required in every URL (?token=)
  std::string cert_file, key_file;   // PEM
  // Host names the page may be reached by (Origin must be https://NAME:PORT for one of them).
  std::vector<std::string> names;
};

struct ServerCounters {
  std::int64_t pages = 0, refused_token = 0, refused_origin = 0, refused_busy = 0, bad_messages = 0,
               not_found = 0, accept_failures = 0;
};

class Server {
 public:
  struct Handlers {
    std::function<void()> opened;  // a page's WebSocket was accepted
    std::function<void()> closed;  // and went away
    // A parsed message, with the monotonic time (ns) it was read. On the server's thread.
    std::function<void(const PageMessage&, std::int64_t received_ns)> message;
  };
  // Binds and starts serving; throws ConfigError (the address, the port in use, the certificate).
  Server(ServerOptions options, Handlers handlers);
  ~Server();
  Server(const Server&) = delete;
  Server& operator=(const Server&) = delete;

  int port() const noexcept;
  // To the connected page, from any thread; dropped when no page is connected. Text is queued
  // (status and signalling); a binary frame is dropped while the previous one is still being
  // written, so a slow link gets fewer frames, not older ones.
  void send_text(std::string text);
  void send_binary(std::string bytes);
  bool connected() const noexcept;
  ServerCounters counters() const;
  std::string last_refusal() const;  // the newest refusal's reason (shown by the front end)

 private:
  struct Impl;
  std::shared_ptr<Impl> impl_;
};

}  // namespace avaloha::app::browser
