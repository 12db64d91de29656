// A process's memory as the kernel reports it in /proc/PID/status, for the
// benchmarks that watch a scheduler child (bench memory, bench scale).
#pragma once

#include <sys/types.h>

#include <cstdint>
#include <fstream>
#include <string>

namespace fleetcal::tools {

// kB from a /proc/PID/status line ("VmRSS:", "VmHWM:"); -1 when unreadable.
inline int64_t ProcStatusKb(pid_t pid, const std::string& key) {
  std::ifstream in("/proc/" + std::to_string(pid) + "/status");
  std::string line;
  while (std::getline(in, line)) {
    if (line.rfind(key, 0) == 0) return std::stoll(line.substr(key.size()));
  }
  return -1;
}

}  // namespace fleetcal::tools
