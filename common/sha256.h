// SHA-256 through OpenSSL's EVP interface.
#pragma once

#include <memory>
#include <string>
#include <string_view>

#include "common/status.h"

namespace fleetcal {

// Incremental hashing: Update() any number of times, then HexDigest().
class Sha256 {
 public:
  Sha256();
  ~Sha256();
  Sha256(const Sha256&) = delete;
  Sha256& operator=(const Sha256&) = delete;
  void Update(const void* data, size_t bytes);
  void Update(std::string_view bytes) { Update(bytes.data(), bytes.size()); }
  std::string HexDigest();  // 64 lowercase hex characters; ends this hash

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

std::string Sha256Hex(std::string_view bytes);
StatusOr<std::string> Sha256File(const std::string& path);

}  // namespace fleetcal
