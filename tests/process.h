// Child processes for integration tests (tools::ChildProcess: always killed
// and reaped by the destructor, so a failing test leaves no scheduler or
// worker behind), a command run to completion, a free loopback port.
#pragma once

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <signal.h>
#include <spawn.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <fstream>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "tools/child_process.h"

namespace fleetcal::testing {

// tools::ChildProcess with a bool Start, as the tests use it.
class Process : public tools::ChildProcess {
 public:
  // Starts `argv`; stdout goes to `log`, stderr to `err_log` (default: `log`).
  bool Start(const std::vector<std::string>& argv, const std::string& log,
             const std::string& err_log = "") {
    return tools::ChildProcess::Start(argv, log, err_log).ok();
  }
};

// Runs a command to completion; returns its exit code, stdout in *out.
inline int RunCommand(const std::vector<std::string>& argv, const std::string& out_file,
                      std::string* out, int timeout_ms = 60'000) {
  ::unlink(out_file.c_str());
  Process p;
  if (!p.Start(argv, out_file, out_file + ".err")) return -1;
  int rc = p.Wait(timeout_ms);
  std::ifstream in(out_file);
  std::stringstream ss;
  ss << in.rdbuf();
  *out = ss.str();
  return rc;
}

// A loopback port that was free a moment ago.
inline int FreePort() {
  int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  addr.sin_port = 0;
  ::bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr));
  socklen_t len = sizeof(addr);
  ::getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len);
  int port = ntohs(addr.sin_port);
  ::close(fd);
  return port;
}

}  // namespace fleetcal::testing
