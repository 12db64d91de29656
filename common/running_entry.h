// One job a worker holds, as HELLO and HEARTBEAT list them in `running`
// (docs/PROTOCOL.md): the scheduler renews its lease, or cancels it when it is
// no longer the current attempt.
#pragma once

#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "common/status.h"

namespace fleetcal::protocol {

struct RunningEntry {
  std::string job;
  int attempt = 0;
  std::string stage;  // the handler's; "upload" once it returned, "queued" when prefetched
  double progress = 0;
  bool queued = false;  // prefetched on the worker, not started
};

// body["running"], an array of entries; InvalidArgument naming the field
// (`where` names the message). Absent: none, or an error when `required`.
StatusOr<std::vector<RunningEntry>> DecodeRunning(const nlohmann::json& body, const std::string& where,
                                                  bool required);
nlohmann::json EncodeRunning(const std::vector<RunningEntry>& running);

}  // namespace fleetcal::protocol
