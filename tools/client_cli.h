// Shared bits of the client subcommands (submit, status, logs, pull, cancel,
// retry): the --connect option and turning a Status into an exit code.
#pragma once

#include <iostream>
#include <string>

#include <CLI/CLI.hpp>

#include "common/status.h"
#include "scheduler/client.h"
#include "tools/command.h"

namespace fleetcal::tools {

inline void AddConnectOption(CLI::App* app, std::string* connect) {
  app->add_option("--connect", *connect,
                  "scheduler endpoint (default: $FLEETCAL_SCHEDULER or tcp://127.0.0.1:5555)");
}

// Bad input -> 2, everything else (scheduler unreachable, work failed) -> 1.
inline int ExitFor(const Status& st, const std::string& what) {
  std::cerr << "fleetcal " << what << ": " << st.message() << "\n";
  return st.code() == StatusCode::kInvalidArgument || st.code() == StatusCode::kNotFound
             ? kExitUsage
             : kExitFailed;
}

// Connects and sends one request; on failure prints and sets *rc.
inline StatusOr<protocol::Message> Ask(const std::string& connect, const protocol::Message& m,
                                       int timeout_ms = 10'000) {
  auto client = scheduler::Client::Connect(scheduler::SchedulerEndpoint(connect), timeout_ms);
  if (!client.ok()) return client.status();
  return (*client)->Request(m);
}

}  // namespace fleetcal::tools
