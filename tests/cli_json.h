// What the tests that drive the CLI share: a command's `--json` output as
// JSON, and polling a run's status until it is no longer active.
#pragma once

#include <chrono>
#include <functional>
#include <string>
#include <thread>

#include <nlohmann/json.hpp>

namespace fleetcal::testing {

// `out` parsed when the command exited 0 or 1 (`status` exits 1 for a failed
// run); null otherwise or when it is not JSON.
inline nlohmann::json CliJsonOutput(int rc, const std::string& out) {
  if (rc != 0 && rc != 1) return nlohmann::json();
  auto j = nlohmann::json::parse(out, nullptr, false);
  return j.is_discarded() ? nlohmann::json() : j;
}

// Polls `status` until the run leaves "active" or `timeout_s` passes; the
// last status seen.
inline nlohmann::json WaitForRunEnd(const std::function<nlohmann::json()>& status, int timeout_s) {
  auto end = std::chrono::steady_clock::now() + std::chrono::seconds(timeout_s);
  nlohmann::json s;
  while (std::chrono::steady_clock::now() < end) {
    s = status();
    if (s.is_object() && s["state"] != "active") return s;
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
  }
  return s;
}

}  // namespace fleetcal::testing
