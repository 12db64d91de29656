// fleetcal-torch runs every subcommand itself.
#include "tools/command.h"

namespace fleetcal::tools {
void RegisterForwardedCommands() {}
int ForwardToTorchBinary() { return -1; }
}  // namespace fleetcal::tools
