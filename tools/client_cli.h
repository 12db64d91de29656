// Shared bits of the client subcommands (submit, status, logs, pull, cancel,
// retry, artifacts, nightly): the --connect and key options and turning a
// Status into an exit code.
#pragma once

#include <iostream>
#include <string>

#include <CLI/CLI.hpp>

#include "common/status.h"
#include "scheduler/client.h"
#include "tools/command.h"

namespace fleetcal::tools {

// The CURVE key options of a worker or client (deploy/README.md "Keys") into
// `files`; `role` names the secret key that --keys DIR holds (role.key_secret).
inline void AddKeyOptions(CLI::App* app, curve::KeyFiles* files, const std::string& role) {
  app->add_option("--keys", files->dir,
                  "CURVE key folder holding scheduler.key and " + role +
                      ".key_secret (default: $FLEETCAL_KEYS_DIR; none: no CURVE)");
  app->add_option("--server-key", files->server_key,
                  "the scheduler's CURVE public key file (overrides --keys)");
  app->add_option("--secret-key", files->secret_key,
                  "this " + role + "'s CURVE secret key file (overrides --keys)");
}

// --connect and the client's CURVE key options (process-wide:
// scheduler::ClientKeyFlags, read by every Client::Connect of the command).
inline void AddConnectOption(CLI::App* app, std::string* connect) {
  app->add_option("--connect", *connect,
                  "scheduler endpoint (default: $FLEETCAL_SCHEDULER or tcp://127.0.0.1:5555)");
  AddKeyOptions(app, &scheduler::ClientKeyFlags(), "client");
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
