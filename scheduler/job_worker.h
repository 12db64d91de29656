// Which worker a job ran on, for STATUS and the web views alike: the lease
// holder while it runs; once the lease is released, the worker of its last
// attempt, which the state machine keeps in timings.worker for that reason.
#pragma once

#include <string>

#include "storage/store.h"

namespace fleetcal::scheduler {

inline std::string WorkerOfJob(const storage::JobRecord& j) {
  if (!j.lease_owner.empty()) return j.lease_owner;
  if (j.timings.is_object() && j.timings.contains("worker") && j.timings["worker"].is_string()) {
    return j.timings["worker"].get<std::string>();
  }
  return "";
}

}  // namespace fleetcal::scheduler
