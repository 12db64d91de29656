// Identifiers: short, sortable by creation time, unique across processes.
#pragma once

#include <string>

namespace fleetcal {

// "<prefix>-<yyyymmddHHMMSS>-<8 hex random>", e.g. "run-20261213034501-9f2c1a7b".
std::string NewId(const std::string& prefix);
// 16 random hex characters from the OS's random source.
std::string RandomHex(int bytes);

}  // namespace fleetcal
