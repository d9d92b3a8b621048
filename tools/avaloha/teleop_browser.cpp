// `avaloha teleop --browser`'s front end (avaloha-media): the headset page's server, its URL and
// QR code, the certificate the headset accepts once.
#include <iostream>

#include "app/browser/certificate.hpp"
#include "app/browser/headset.hpp"
#include "teleop_command.hpp"

namespace avaloha::cli {

namespace {

class Front final : public BrowserFrontEnd {
 public:
  Front(const app::BrowserConfig& b, const std::string& token, double stop_ms, bool to_stderr)
      : headset_({b, token, stop_ms}) {
    const auto urls = headset_.urls();
    std::ostream& out = to_stderr ? std::cerr : std::cout;
    out << "avaloha teleop: the headset page is served"
        << (b.listen == "127.0.0.1" || b.listen == "::1"
                ? " on loopback only (--listen 0.0.0.0 for a headset on the LAN; or adb "
                  "reverse tcp:" +
                      std::to_string(headset_.port()) + " tcp:" + std::to_string(headset_.port()) +
                      ")"
                : "")
        << "; open in the headset's browser:\n";
    for (const auto& u : urls)
      out << "  " << u << "\n";
    // The QR code of the address a headset can reach (a LAN one; localhost only over adb).
    std::string pick = urls.front();
    for (const auto& u : urls)
      if (u.find("://localhost") == std::string::npos) {
        pick = u;
        break;
      }
    out << app::browser::qr_code(pick);
    out << "  certificate " << headset_.certificate_file()
        << (headset_.certificate_created() ? " (new: accept it once in the headset)" : "")
        << "\n  SHA-256 " << headset_.certificate_fingerprint() << "\n"
        << std::flush;
  }
  host::teleop::Source& source() override { return headset_; }
  app::SessionHooks& hooks() override { return headset_; }
  void attach(app::Session* s, int episode) override { headset_.attach(s, episode); }
  bool page_gone() const override { return headset_.page_closed(); }
  nlohmann::json timings() const override { return headset_.timings(); }

 private:
  app::browser::Headset headset_;
};

}  // namespace

void register_browser_teleop() {
  set_browser_factory(
      [](const app::BrowserConfig& b, const std::string& token, double stop_ms, bool to_stderr) {
        return std::make_unique<Front>(b, token, stop_ms, to_stderr);
      });
}

}  // namespace avaloha::cli
