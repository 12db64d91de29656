#include "common/ids.h"

#include <sys/random.h>

#include <chrono>
#include <ctime>
#include <random>

namespace fleetcal {

std::string RandomHex(int bytes) {
  std::string raw(static_cast<size_t>(bytes), '\0');
  ssize_t got = getrandom(raw.data(), raw.size(), 0);
  if (got != static_cast<ssize_t>(raw.size())) {
    // getrandom only fails on ancient kernels; fall back to a seeded engine.
    static thread_local std::mt19937_64 gen(std::random_device{}());
    for (auto& c : raw) c = static_cast<char>(gen());
  }
  static const char* kHex = "0123456789abcdef";
  std::string out;
  out.reserve(raw.size() * 2);
  for (unsigned char c : raw) {
    out.push_back(kHex[c >> 4]);
    out.push_back(kHex[c & 15]);
  }
  return out;
}

std::string NewId(const std::string& prefix) {
  std::time_t now = std::chrono::system_clock::to_time_t(std::chrono::system_clock::now());
  std::tm tm{};
  gmtime_r(&now, &tm);
  char stamp[32];
  std::strftime(stamp, sizeof(stamp), "%Y%m%d%H%M%S", &tm);
  return prefix + "-" + stamp + "-" + RandomHex(4);
}

}  // namespace fleetcal
