// The self-signed certificate (OpenSSL 3), the token (RAND_bytes) and the QR code (libqrencode).
#include "app/browser/certificate.hpp"

#include <arpa/inet.h>
#include <ifaddrs.h>
#include <net/if.h>
#include <openssl/evp.h>
#include <openssl/pem.h>
#include <openssl/rand.h>
#include <openssl/x509.h>
#include <openssl/x509v3.h>
#include <qrencode.h>
#include <sys/stat.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <memory>

#include "app/run_config.hpp"

namespace avaloha::app::browser {

namespace fs = std::filesystem;

namespace {

template <class T, void (*F)(T*)>
struct Deleter {
  void operator()(T* p) const { F(p); }
};
using X509Ptr = std::unique_ptr<X509, Deleter<X509, X509_free>>;
using KeyPtr = std::unique_ptr<EVP_PKEY, Deleter<EVP_PKEY, EVP_PKEY_free>>;

bool is_ip(const std::string& n) {
  unsigned char buf[16];
  return inet_pton(AF_INET, n.c_str(), buf) == 1 || inet_pton(AF_INET6, n.c_str(), buf) == 1;
}

std::string fingerprint(X509* cert) {
  unsigned char md[EVP_MAX_MD_SIZE];
  unsigned int len = 0;
  X509_digest(cert, EVP_sha256(), md, &len);
  std::string out;
  char hex[4];
  for (unsigned i = 0; i < len; ++i) {
    std::snprintf(hex, sizeof hex, i ? ":%02X" : "%02X", md[i]);
    out += hex;
  }
  return out;
}

std::vector<std::string> san_names(X509* cert) {
  std::vector<std::string> names;
  auto* sans =
      static_cast<GENERAL_NAMES*>(X509_get_ext_d2i(cert, NID_subject_alt_name, nullptr, nullptr));
  if (!sans) return names;
  for (int i = 0; i < sk_GENERAL_NAME_num(sans); ++i) {
    const GENERAL_NAME* g = sk_GENERAL_NAME_value(sans, i);
    if (g->type == GEN_DNS) {
      names.emplace_back(reinterpret_cast<const char*>(ASN1_STRING_get0_data(g->d.dNSName)),
                         static_cast<std::size_t>(ASN1_STRING_length(g->d.dNSName)));
    } else if (g->type == GEN_IPADD) {
      const int len = ASN1_STRING_length(g->d.iPAddress);
      char text[INET6_ADDRSTRLEN] = {};
      inet_ntop(len == 4 ? AF_INET : AF_INET6, ASN1_STRING_get0_data(g->d.iPAddress), text,
                sizeof text);
      names.emplace_back(text);
    }
  }
  GENERAL_NAMES_free(sans);
  return names;
}

X509Ptr read_cert(const fs::path& p) {
  FILE* f = std::fopen(p.c_str(), "r");
  if (!f) return nullptr;
  X509Ptr c(PEM_read_X509(f, nullptr, nullptr, nullptr));
  std::fclose(f);
  return c;
}

[[noreturn]] void fail(const std::string& what) {
  throw ConfigError("teleop certificate: " + what);
}

}  // namespace

std::vector<std::string> lan_addresses() {
  std::vector<std::string> out;
  ifaddrs* list = nullptr;
  if (getifaddrs(&list) != 0) return out;
  for (ifaddrs* a = list; a; a = a->ifa_next) {
    if (!a->ifa_addr || (a->ifa_flags & IFF_LOOPBACK) || !(a->ifa_flags & IFF_UP)) continue;
    char text[INET6_ADDRSTRLEN] = {};
    if (a->ifa_addr->sa_family == AF_INET) {
      inet_ntop(AF_INET, &reinterpret_cast<sockaddr_in*>(a->ifa_addr)->sin_addr, text, sizeof text);
    } else if (a->ifa_addr->sa_family == AF_INET6) {
      const auto* in6 = reinterpret_cast<sockaddr_in6*>(a->ifa_addr);
      if (IN6_IS_ADDR_LINKLOCAL(&in6->sin6_addr)) continue;
      inet_ntop(AF_INET6, &in6->sin6_addr, text, sizeof text);
    } else {
      continue;
    }
    if (std::find(out.begin(), out.end(), text) == out.end()) out.emplace_back(text);
  }
  freeifaddrs(list);
  return out;
}

Certificate ensure_certificate(const std::string& dir, const std::vector<std::string>& wanted) {
  Certificate c;
  const fs::path folder(dir);
  c.cert_file = (folder / "cert.pem").string();
  c.key_file = (folder / "key.pem").string();
  std::vector<std::string> names = {"localhost", "127.0.0.1", "::1"};
  for (const auto& n : wanted)
    if (std::find(names.begin(), names.end(), n) == names.end()) names.push_back(n);
  if (X509Ptr old = read_cert(c.cert_file); old && fs::exists(c.key_file)) {
    // A private key others can read is not private: refused, as ssh refuses one, not reused.
    std::error_code pec;
    const auto perms = fs::status(c.key_file, pec).permissions();
    if (!pec && (perms & (fs::perms::group_all | fs::perms::others_all)) != fs::perms::none) {
      char mode[8];
      std::snprintf(mode, sizeof mode, "%04o", static_cast<unsigned>(perms) & 07777u);
      fail("the headset's private key " + c.key_file + " can be read by others (mode " + mode +
           "): chmod 600 it, or delete it and cert.pem to make a new pair");
    }
    const auto have = san_names(old.get());
    const bool covers = std::all_of(names.begin(), names.end(), [&](const std::string& n) {
      return std::find(have.begin(), have.end(), n) != have.end();
    });
    const bool current = X509_cmp_current_time(X509_get0_notAfter(old.get())) > 0;
    if (covers && current) {
      c.names = have;
      c.sha256 = fingerprint(old.get());
      return c;
    }
  }
  std::error_code ec;
  fs::create_directories(folder, ec);
  if (ec) fail("cannot make " + dir + " (" + ec.message() + "): give --cert-dir");
  KeyPtr key(EVP_EC_gen("P-256"));
  if (!key) fail("OpenSSL could not make a P-256 key");
  X509Ptr cert(X509_new());
  X509_set_version(cert.get(), 2);
  unsigned char serial[16];
  RAND_bytes(serial, sizeof serial);
  serial[0] &= 0x7f;
  BIGNUM* bn = BN_bin2bn(serial, sizeof serial, nullptr);
  BN_to_ASN1_INTEGER(bn, X509_get_serialNumber(cert.get()));
  BN_free(bn);
  X509_gmtime_adj(X509_getm_notBefore(cert.get()), -3600);
  X509_gmtime_adj(X509_getm_notAfter(cert.get()), 825L * 24 * 3600);
  X509_set_pubkey(cert.get(), key.get());
  X509_NAME* subject = X509_get_subject_name(cert.get());
  X509_NAME_add_entry_by_txt(subject, "O", MBSTRING_ASC,
                             reinterpret_cast<const unsigned char*>("AV-ALOHA teleop"), -1, -1, 0);
  X509_NAME_add_entry_by_txt(subject, "CN", MBSTRING_ASC,
                             reinterpret_cast<const unsigned char*>("avaloha teleop (self-signed)"),
                             -1, -1, 0);
  X509_set_issuer_name(cert.get(), subject);
  std::string san;
  for (const auto& n : names)
    san += (san.empty() ? "" : ",") + std::string(is_ip(n) ? "IP:" : "DNS:") + n;
  X509V3_CTX ctx;
  X509V3_set_ctx_nodb(&ctx);
  X509V3_set_ctx(&ctx, cert.get(), cert.get(), nullptr, nullptr, 0);
  for (const auto& [nid, value] :
       std::vector<std::pair<int, std::string>>{{NID_subject_alt_name, san},
                                                {NID_basic_constraints, "critical,CA:FALSE"},
                                                {NID_key_usage, "critical,digitalSignature"},
                                                {NID_ext_key_usage, "serverAuth"}}) {
    X509_EXTENSION* ext = X509V3_EXT_conf_nid(nullptr, &ctx, nid, value.c_str());
    if (!ext) fail("could not write the extension " + value);
    X509_add_ext(cert.get(), ext, -1);
    X509_EXTENSION_free(ext);
  }
  if (X509_sign(cert.get(), key.get(), EVP_sha256()) == 0) fail("could not sign");
  // Key first, readable by its owner only; both renamed into place so a crash leaves no half.
  const std::string key_tmp = c.key_file + ".tmp", cert_tmp = c.cert_file + ".tmp";
  {
    const mode_t old = umask(077);
    FILE* f = std::fopen(key_tmp.c_str(), "w");
    umask(old);
    if (!f) fail("cannot write " + key_tmp + ": give --cert-dir a folder you can write");
    const bool ok = PEM_write_PrivateKey(f, key.get(), nullptr, nullptr, 0, nullptr, nullptr);
    if (std::fclose(f) != 0 || !ok) fail("cannot write " + key_tmp + " (disk full?)");
  }
  {
    FILE* f = std::fopen(cert_tmp.c_str(), "w");
    if (!f) fail("cannot write " + cert_tmp);
    const bool ok = PEM_write_X509(f, cert.get());
    if (std::fclose(f) != 0 || !ok) fail("cannot write " + cert_tmp + " (disk full?)");
  }
  fs::rename(key_tmp, c.key_file, ec);
  if (!ec) fs::rename(cert_tmp, c.cert_file, ec);
  if (ec) fail("cannot put the certificate in " + dir + " (" + ec.message() + ")");
  c.names = names;
  c.sha256 = fingerprint(cert.get());
  c.created = true;
  return c;
}

std::string random_token() {
  unsigned char bytes[16];
  if (RAND_bytes(bytes, sizeof bytes) != 1) fail("the OS gave no random bytes for the token");
  std::string out;
  char hex[3];
  for (unsigned char b : bytes) {
    std::snprintf(hex, sizeof hex, "%02x", b);
    out += hex;
  }
  return out;
}

std::string qr_code(const std::string& text) {
  QRcode* q = QRcode_encodeString(text.c_str(), 0, QR_ECLEVEL_L, QR_MODE_8, 1);
  if (!q) return {};
  const int w = q->width, quiet = 2, n = w + 2 * quiet;
  auto dark = [&](int x, int y) {
    x -= quiet;
    y -= quiet;
    return x >= 0 && y >= 0 && x < w && y < w && (q->data[y * w + x] & 1);
  };
  // Light modules drawn as blocks, so the code reads on a dark terminal (inverted codes confuse
  // some scanners; this is the common convention for terminal QR codes).
  std::string out;
  for (int y = 0; y < n; y += 2) {
    for (int x = 0; x < n; ++x) {
      const bool top = !dark(x, y), bottom = y + 1 < n ? !dark(x, y + 1) : true;
      out += top && bottom ? "\u2588" : top ? "\u2580" : bottom ? "\u2584" : " ";
    }
    out += "\n";
  }
  QRcode_free(q);
  return out;
}

std::string default_certificate_dir() {
  if (const char* x = std::getenv("XDG_CONFIG_HOME"); x && *x)
    return (fs::path(x) / "avaloha" / "teleop").string();
  if (const char* h = std::getenv("HOME"); h && *h)
    return (fs::path(h) / ".config" / "avaloha" / "teleop").string();
  return ".avaloha-teleop";
}

}  // namespace avaloha::app::browser
