// The SHA-256 of an episode's dataset as the recorder stores it and the reader checks it: hex.
#pragma once

#include <openssl/evp.h>

#include <string>

namespace avaloha::host::detail {

// Finishes `ctx` and returns its digest as lower-case hex.
inline std::string finish_hex(EVP_MD_CTX* ctx) {
  unsigned char md[EVP_MAX_MD_SIZE];
  unsigned int len = 0;
  EVP_DigestFinal_ex(ctx, md, &len);
  static constexpr char kHex[] = "0123456789abcdef";
  std::string out;
  for (unsigned int k = 0; k < len; ++k) {
    out += kHex[md[k] >> 4];
    out += kHex[md[k] & 15];
  }
  return out;
}

}  // namespace avaloha::host::detail
