// The table of librar_crypto.so: OpenSSL's libcrypto does the hashing and the base64, but
// costs every process about 1 ms to map and relocate, and most commands (--version, score,
// report) never hash; so it is loaded by the first call that does.
#pragma once

#include <cstddef>

#include "rar/plugin.hpp"

namespace rar {

struct CryptoPlugin {
  static constexpr int kAbi = 1;
  plugin::PluginHeader header;
  // SHA-256 of `size` bytes into out[32]; false when libcrypto fails.
  bool (*sha256)(const void* data, std::size_t size, unsigned char* out);
  // Standard base64 (with padding) of `size` bytes into `out`, which holds 4 * ceil(size / 3)
  // bytes; returns how many it wrote.
  std::size_t (*base64)(const unsigned char* data, std::size_t size, char* out);
};

inline constexpr const char* kCryptoPluginFile = "librar_crypto.so";
inline constexpr const char* kCryptoPluginEntry = "rar_crypto_plugin";

}  // namespace rar
