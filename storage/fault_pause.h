// A pause at a named fault point of the store's writes, for tests that kill a
// real process (the scheduler) in the middle of a transaction: with
// FLEETCAL_STORE_PAUSE_AT=<point> (a kFault* name of store.h) in its
// environment, the process prints "store: paused at <point>" to stderr and
// sleeps there until it is killed. Without the variable (production), nothing.
#pragma once

namespace fleetcal::storage {

inline constexpr const char* kPauseAtEnv = "FLEETCAL_STORE_PAUSE_AT";

void PauseIfAsked(const char* point);

}  // namespace fleetcal::storage
