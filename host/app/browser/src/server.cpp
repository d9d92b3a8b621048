// HTTPS + WSS on one port with Boost.Beast, C++20 coroutines on one io thread. Every request
// carries the token; the WebSocket also a same-origin Origin; one page at a time.
#include "app/browser/server.hpp"
#include "mono_clock.hpp"

#include <openssl/crypto.h>

#include <boost/asio/co_spawn.hpp>
#include <boost/asio/detached.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/redirect_error.hpp>
#include <boost/asio/ssl.hpp>
#include <boost/asio/steady_timer.hpp>
#include <boost/asio/use_awaitable.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/ssl.hpp>
#include <boost/beast/websocket.hpp>
#include <boost/beast/websocket/ssl.hpp>
#include <chrono>
#include <cstdio>
#include <deque>
#include <mutex>
#include <thread>

#include "app/browser/assets.hpp"
#include "app/run_config.hpp"

namespace avaloha::app::browser {

namespace asio = boost::asio;
namespace beast = boost::beast;
namespace http = beast::http;
namespace ws = beast::websocket;
using tcp = asio::ip::tcp;
using asio::use_awaitable;

namespace {

using detail::mono_ns;

// The token of a target "/path?token=...&x=y"; empty when there is none.
std::string query_value(std::string_view target, std::string_view key) {
  const auto q = target.find('?');
  if (q == std::string_view::npos) return {};
  std::string_view rest = target.substr(q + 1);
  while (!rest.empty()) {
    const auto amp = rest.find('&');
    const std::string_view pair = rest.substr(0, amp);
    const auto eq = pair.find('=');
    if (eq != std::string_view::npos && pair.substr(0, eq) == key)
      return std::string(pair.substr(eq + 1));
    if (amp == std::string_view::npos) break;
    rest = rest.substr(amp + 1);
  }
  return {};
}

std::string_view path_of(std::string_view target) {
  return target.substr(0, target.find('?'));
}

bool same_secret(const std::string& a, const std::string& b) {
  return a.size() == b.size() && !a.empty() && CRYPTO_memcmp(a.data(), b.data(), a.size()) == 0;
}

}  // namespace

struct Server::Impl : std::enable_shared_from_this<Server::Impl> {
  using Stream = beast::ssl_stream<beast::tcp_stream>;
  using Socket = ws::stream<Stream>;

  ServerOptions options;
  Handlers handlers;
  asio::io_context io{1};
  asio::ssl::context tls{asio::ssl::context::tls_server};
  tcp::acceptor acceptor{io};
  std::thread thread;

  mutable std::mutex mutex;  // counters, refusal
  ServerCounters counts;
  std::string refusal;

  // The page's socket and its write queue: touched on the io thread only.
  std::shared_ptr<Socket> page;
  std::deque<std::pair<bool, std::string>> queue;  // (binary, bytes)
  bool writing = false, binary_queued = false;
  // The page's slot, taken before the upgrade's reply is written: two upgrades at one instant
  // both passed `page` (set only after the handshake) and both got 101.
  bool slot_taken = false;
  bool accept_trouble = false;  // said once per run of failed accepts
  std::atomic<bool> connected{false};

  void refuse(std::int64_t ServerCounters::*counter, std::string why) {
    std::lock_guard<std::mutex> lock(mutex);
    ++(counts.*counter);
    refusal = std::move(why);
  }

  bool origin_allowed(std::string_view origin, std::string_view host) const {
    // The Host must be one of our names at our port, and the Origin that same https origin:
    // another site's page (or a DNS-rebound name) cannot open the socket.
    const std::string port = ":" + std::to_string(acceptor.local_endpoint().port());
    bool known = false;
    for (const auto& n : options.names) {
      const std::string h = (n.find(':') != std::string::npos ? "[" + n + "]" : n) + port;
      known = known || host == h;
    }
    return known && origin == "https://" + std::string(host);
  }

  // A refusal: said, then the connection closed (TLS close_notify first).
  template <class Body>
  asio::awaitable<void> refuse_with(Stream& stream, const http::request<Body>& req,
                                    http::status status, std::string body) {
    auto res = reply(req, status, std::move(body));
    res.keep_alive(false);
    co_await http::async_write(stream, res, use_awaitable);
    beast::error_code ec;
    co_await stream.async_shutdown(asio::redirect_error(use_awaitable, ec));
  }

  template <class Body>
  static http::response<http::string_body> reply(const http::request<Body>& req,
                                                 http::status status, std::string body,
                                                 std::string_view type = "text/plain") {
    http::response<http::string_body> res{status, req.version()};
    res.set(http::field::server, "avaloha");
    res.set(http::field::content_type, type);
    res.set(http::field::cache_control, "no-store");
    // The token is in the URL: never send it on as a referrer; nothing from elsewhere runs.
    res.set("Referrer-Policy", "no-referrer");
    res.set("X-Content-Type-Options", "nosniff");
    res.set("Content-Security-Policy",
            "default-src 'self'; connect-src 'self' wss:; img-src 'self' blob: data:; "
            "media-src 'self' blob:; style-src 'self'; frame-ancestors 'none'");
    res.keep_alive(req.keep_alive());
    res.body() = std::move(body);
    res.prepare_payload();
    return res;
  }

  asio::awaitable<void> serve(tcp::socket socket) {
    auto self = shared_from_this();
    Stream stream(std::move(socket), tls);
    beast::get_lowest_layer(stream).expires_after(std::chrono::seconds(10));
    co_await stream.async_handshake(asio::ssl::stream_base::server, use_awaitable);
    beast::flat_buffer buffer(16384);
    for (;;) {
      beast::get_lowest_layer(stream).expires_after(std::chrono::seconds(30));
      http::request_parser<http::empty_body> parser;
      parser.header_limit(8192);
      parser.body_limit(0);
      co_await http::async_read(stream, buffer, parser, use_awaitable);
      auto req = parser.release();
      const std::string target(req.target());
      const std::string_view path = path_of(target);
      if (!same_secret(query_value(target, "token"), options.token)) {
        refuse(&ServerCounters::refused_token,
               "a request without the session token (" + std::string(path) + ")");
        co_await refuse_with(stream, req, http::status::forbidden,
                             "avaloha: this page needs the session token: open the URL avaloha "
                             "teleop printed (with ?token=...)\n");
        co_return;
      }
      if (ws::is_upgrade(req)) {
        if (path != "/ws") {
          refuse(&ServerCounters::not_found, "a WebSocket on " + std::string(path));
          co_await refuse_with(stream, req, http::status::not_found, "no socket here\n");
          co_return;
        }
        if (!origin_allowed(req[http::field::origin], req[http::field::host])) {
          refuse(&ServerCounters::refused_origin,
                 "a WebSocket from Origin '" + std::string(req[http::field::origin]) + "' (Host '" +
                     std::string(req[http::field::host]) + "')");
          co_await refuse_with(stream, req, http::status::forbidden,
                               "avaloha: the socket is for the page this host served (wrong "
                               "Origin)\n");
          co_return;
        }
        if (slot_taken) {
          refuse(&ServerCounters::refused_busy, "a second page while one is connected");
          co_await refuse_with(stream, req, http::status::conflict,
                               "avaloha: another headset is connected; close it first\n");
          co_return;
        }
        slot_taken = true;  // on the io thread, before any co_await: no other upgrade between
        co_await run_socket(std::move(stream), std::move(req));
        co_return;
      }
      if (req.method() != http::verb::get && req.method() != http::verb::head) {
        co_await refuse_with(stream, req, http::status::method_not_allowed, "GET only\n");
        co_return;
      }
      const Asset* asset = find_asset(path == "/" ? "/index.html" : path);
      if (!asset) {
        refuse(&ServerCounters::not_found, "no page file " + std::string(path));
        co_await http::async_write(stream, reply(req, http::status::not_found, "not found\n"),
                                   use_awaitable);
      } else {
        std::string body(asset->body);
        // The page asks for its script and socket with the same token.
        for (std::size_t at; (at = body.find("{{TOKEN}}")) != std::string::npos;)
          body.replace(at, 9, options.token);
        if (asset->path == "/index.html") {
          std::lock_guard<std::mutex> lock(mutex);
          ++counts.pages;
        }
        co_await http::async_write(
            stream, reply(req, http::status::ok, std::move(body), asset->type), use_awaitable);
      }
      if (!req.keep_alive()) co_return;
    }
  }

  asio::awaitable<void> run_socket(Stream stream, http::request<http::empty_body> req) {
    // The slot is given back however this ends: a failed handshake, a close, an error.
    struct Release {
      bool& taken;
      ~Release() { taken = false; }
    } release{slot_taken};
    auto sock = std::make_shared<Socket>(std::move(stream));
    beast::get_lowest_layer(*sock).expires_never();
    sock->set_option(ws::stream_base::timeout::suggested(beast::role_type::server));
    sock->read_message_max(kMaxMessageBytes);
    co_await sock->async_accept(req, use_awaitable);
    page = sock;
    connected = true;
    if (handlers.opened) handlers.opened();
    beast::flat_buffer buffer;
    std::string why;
    try {
      for (;;) {
        buffer.clear();
        co_await sock->async_read(buffer, use_awaitable);
        const std::int64_t at = mono_ns();
        if (!sock->got_text()) {
          refuse(&ServerCounters::bad_messages, "a binary message from the page");
          continue;
        }
        const auto data = buffer.cdata();
        const std::string_view text(static_cast<const char*>(data.data()), data.size());
        if (auto m = parse_page_message(text, why)) {
          if (handlers.message) handlers.message(*m, at);
        } else {
          refuse(&ServerCounters::bad_messages, "a page message turned away: " + why);
        }
      }
    } catch (const std::exception&) {
      // closed by the page, the network, or a message over the size limit: the session's
      // pose watchdog takes it from here
    }
    page.reset();
    queue.clear();
    writing = binary_queued = false;
    connected = false;
    if (handlers.closed) handlers.closed();
  }

  void write_next() {
    if (writing || queue.empty() || !page) return;
    writing = true;
    auto sock = page;
    const bool binary = queue.front().first;
    sock->binary(binary);
    sock->async_write(asio::buffer(queue.front().second),
                      [self = shared_from_this(), sock, binary](beast::error_code ec, std::size_t) {
                        self->writing = false;
                        if (binary) self->binary_queued = false;
                        if (self->page != sock) return;
                        if (!self->queue.empty()) self->queue.pop_front();
                        if (ec) return;  // the reader sees the close
                        self->write_next();
                      });
  }

  void enqueue(bool binary, std::string bytes) {
    asio::post(io, [self = shared_from_this(), binary, bytes = std::move(bytes)]() mutable {
      if (!self->page) return;
      if (binary) {
        if (self->binary_queued) return;  // the link is behind: skip this frame
        self->binary_queued = true;
      } else if (self->queue.size() > 512) {
        return;  // a page that reads nothing: the status it misses is superseded anyway
      }
      self->queue.emplace_back(binary, std::move(bytes));
      self->write_next();
    });
  }

  asio::awaitable<void> accept_loop() {
    auto self = shared_from_this();
    asio::steady_timer pause(io);
    for (;;) {
      boost::system::error_code ec;
      tcp::socket s = co_await acceptor.async_accept(asio::redirect_error(use_awaitable, ec));
      if (!acceptor.is_open() || ec == asio::error::operation_aborted) co_return;
      if (ec) {
        // Out of descriptors (EMFILE, ENFILE), of buffers, a connection reset before it was
        // taken: none of them ends the listener. The pending connection stays queued, so wait
        // a little instead of spinning on it, and try again.
        {
          std::lock_guard<std::mutex> lock(mutex);
          ++counts.accept_failures;
          refusal = "a connection not accepted (" + ec.message() + ")";
        }
        if (!accept_trouble)
          std::fprintf(stderr,
                       "avaloha teleop: the headset server cannot accept a connection (%s); it "
                       "tries again every 0.1 s (raise `ulimit -n` if this lasts)\n",
                       ec.message().c_str());
        accept_trouble = true;
        pause.expires_after(std::chrono::milliseconds(100));
        co_await pause.async_wait(asio::redirect_error(use_awaitable, ec));
        continue;
      }
      if (accept_trouble)
        std::fprintf(stderr, "avaloha teleop: the headset server accepts connections again\n");
      accept_trouble = false;
      asio::co_spawn(io, serve(std::move(s)), asio::detached);
    }
  }
};

Server::Server(ServerOptions options, Handlers handlers) : impl_(std::make_shared<Impl>()) {
  Impl& m = *impl_;
  m.options = std::move(options);
  m.handlers = std::move(handlers);
  if (m.options.token.size() < 16)
    throw ConfigError("teleop server: the session token must have at least 16 characters");
  try {
    m.tls.set_options(asio::ssl::context::default_workarounds | asio::ssl::context::no_sslv2 |
                      asio::ssl::context::no_sslv3 | asio::ssl::context::no_tlsv1 |
                      asio::ssl::context::no_tlsv1_1);
    m.tls.use_certificate_chain_file(m.options.cert_file);
    m.tls.use_private_key_file(m.options.key_file, asio::ssl::context::pem);
  } catch (const std::exception& e) {
    throw ConfigError("teleop server: the certificate " + m.options.cert_file + " or its key " +
                      m.options.key_file + " does not load (" + e.what() +
                      "); delete both to make a new pair");
  }
  boost::system::error_code ec;
  const auto address = asio::ip::make_address(m.options.listen, ec);
  if (ec)
    throw ConfigError("teleop server: --listen " + m.options.listen +
                      " is not an IP address (give 127.0.0.1, 0.0.0.0 or one of this machine's)");
  const tcp::endpoint at(address, static_cast<unsigned short>(m.options.port));
  m.acceptor.open(at.protocol(), ec);
  if (!ec) m.acceptor.set_option(asio::socket_base::reuse_address(true), ec);
  if (!ec) m.acceptor.bind(at, ec);
  if (!ec) m.acceptor.listen(asio::socket_base::max_listen_connections, ec);
  if (ec)
    throw ConfigError("teleop server: cannot listen on " + m.options.listen + ":" +
                      std::to_string(m.options.port) + " (" + ec.message() +
                      "): give another --port, or stop what uses it");
  asio::co_spawn(m.io, m.accept_loop(), asio::detached);
  m.thread = std::thread([impl = impl_] {
    for (;;) {
      try {
        impl->io.run();
        return;
      } catch (const std::exception&) {
        // one connection's failure (a TLS handshake a browser aborted) ends only that one
      }
    }
  });
}

Server::~Server() {
  impl_->io.stop();
  if (impl_->thread.joinable()) impl_->thread.join();
}

int Server::port() const noexcept {
  boost::system::error_code ec;
  return impl_->acceptor.local_endpoint(ec).port();
}

void Server::send_text(std::string text) {
  impl_->enqueue(false, std::move(text));
}
void Server::send_binary(std::string bytes) {
  impl_->enqueue(true, std::move(bytes));
}
bool Server::connected() const noexcept {
  return impl_->connected.load();
}
ServerCounters Server::counters() const {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  return impl_->counts;
}
std::string Server::last_refusal() const {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  return impl_->refusal;
}

}  // namespace avaloha::app::browser
