// What a headset needs to trust the page: a self-signed certificate made once with this
// machine's addresses in subjectAltName, the session token, and the URL as a terminal QR code.
#pragma once

#include <string>
#include <vector>

namespace avaloha::app::browser {

struct Certificate {
  std::string cert_file, key_file;
  std::vector<std::string> names;  // subjectAltName: DNS names and IP addresses
  std::string sha256;              // fingerprint, AA:BB:..., what the headset's warning shows
  bool created = false;            // made now (the headset must accept it once)
};

// The machine's IPv4 / IPv6 addresses that a headset on the LAN could reach (not loopback, not
// link-local), in interface order.
std::vector<std::string> lan_addresses();

// Loads DIR/cert.pem + DIR/key.pem when they exist and cover every name in `names`; otherwise
// makes a new pair (P-256, 825 days: what Apple's and Meta's browsers accept for a self-signed
// server certificate) covering localhost, 127.0.0.1, ::1 and `names`. Throws ConfigError.
Certificate ensure_certificate(const std::string& dir, const std::vector<std::string>& names);

// 128 bits from the OS's generator as 32 hex digits. Not seeded: a session secret must not be
// reproducible (the simulation's seeds are the deterministic ones).
std::string random_token();

// The text as a QR code drawn with half blocks, two modules a character, quiet zone included.
std::string qr_code(const std::string& text);

// The default folder for the certificate: $XDG_CONFIG_HOME/avaloha/teleop or ~/.config/...
std::string default_certificate_dir();

}  // namespace avaloha::app::browser
