// A scheduler and workers on loopback as child processes of this binary, for
// `fleetcal demo` (and anyone who wants the whole system on one machine).
#pragma once

#include <sys/types.h>

#include <string>
#include <vector>

#include "common/status.h"

namespace fleetcal::tools {

struct LocalClusterOptions {
  std::string dir;          // database, logs
  int workers = 2;
  int slots = 1;
  std::string device = "auto";
  std::string http;         // empty: no web page
  std::vector<std::string> extra_scheduler_args;
};

class LocalCluster {
 public:
  explicit LocalCluster(LocalClusterOptions options) : options_(std::move(options)) {}
  ~LocalCluster();  // stops everything still running
  Status Start();
  // SIGTERM to workers then scheduler (graceful drain), SIGKILL after a grace period.
  void Stop();
  const std::string& endpoint() const { return endpoint_; }
  pid_t scheduler_pid() const { return scheduler_; }
  std::string db_path() const { return options_.dir + "/fleetcal.db"; }

 private:
  StatusOr<pid_t> Spawn(const std::vector<std::string>& args, const std::string& log);
  LocalClusterOptions options_;
  std::string endpoint_;
  pid_t scheduler_ = -1;
  std::vector<pid_t> workers_;
};

// A TCP port on 127.0.0.1 that was free a moment ago.
int FreeLoopbackPort();
// Starts `args` (args[0]: the executable) with stdin from /dev/null and
// stdout and stderr appended to `log`; returns its pid.
StatusOr<pid_t> SpawnWithLog(const std::vector<std::string>& args, const std::string& log);
// This executable's path.
std::string SelfExe();

}  // namespace fleetcal::tools
