#include "storage/fault_pause.h"

#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <cstring>

namespace fleetcal::storage {

void PauseIfAsked(const char* point) {
  const char* at = std::getenv(kPauseAtEnv);
  if (!at || std::strcmp(at, point) != 0) return;
  std::fprintf(stderr, "store: paused at %s (%s)\n", point, kPauseAtEnv);
  std::fflush(stderr);
  // Inside the open transaction, holding the database's write lock, until a
  // signal ends the process: what a crash at this point leaves is what the
  // test then reads.
  for (;;) ::pause();
}

}  // namespace fleetcal::storage
