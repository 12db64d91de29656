// Logging through spdlog. InitLogging once in main(); then spdlog::info(...) etc.
#pragma once

#include <string>

#include "common/status.h"

namespace fleetcal {

// level: trace, debug, info, warn, error, off. json: one JSON object per line
// {"time","level","msg", "process"} on stderr, for log shippers.
Status InitLogging(const std::string& level, bool json, const std::string& process_name);

}  // namespace fleetcal
