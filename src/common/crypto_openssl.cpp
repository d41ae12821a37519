// librar_crypto.so: SHA-256 and base64 through OpenSSL's libcrypto (table in crypto_plugin.hpp).
#include <openssl/evp.h>

#include <climits>

#include "common/crypto_plugin.hpp"

namespace rar {
namespace {

bool sha256(const void* data, std::size_t size, unsigned char* out) {
  unsigned len = 0;
  return EVP_Digest(data, size, out, &len, EVP_sha256(), nullptr) == 1 && len == 32;
}

std::size_t base64(const unsigned char* data, std::size_t size, char* out) {
  // EVP_EncodeBlock takes an int length: encode in chunks of a multiple of 3 bytes.
  constexpr std::size_t kChunk = 3u << 28;
  std::size_t written = 0;
  for (std::size_t at = 0; at < size; at += kChunk) {
    const std::size_t n = size - at < kChunk ? size - at : kChunk;
    written += static_cast<std::size_t>(EVP_EncodeBlock(
        reinterpret_cast<unsigned char*>(out + written), data + at, static_cast<int>(n)));
  }
  return written;
}

const CryptoPlugin kTable{{CryptoPlugin::kAbi, sizeof(CryptoPlugin)}, sha256, base64};

}  // namespace
}  // namespace rar

extern "C" __attribute__((visibility("default"))) const rar::plugin::PluginHeader*
rar_crypto_plugin() {
  return &rar::kTable.header;
}
