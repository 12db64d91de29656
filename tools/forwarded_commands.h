// The subcommands of fleetcal-torch, by name and help: a table that binary
// writes at build time (torch_commands.cc), compiled into `fleetcal`.
#pragma once

#include <string>
#include <vector>

namespace fleetcal::tools {

struct ForwardedCommand {
  std::string name;
  std::string help;
};

const std::vector<ForwardedCommand>& TorchCommands();

}  // namespace fleetcal::tools
