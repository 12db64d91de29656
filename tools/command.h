// Subcommands of the fleetcal binary register themselves: each tools/cmd_*.cc
// defines one static Command, so adding a subcommand touches no shared file.
//
//   static fleetcal::tools::Command kInfer("infer", "Run DUSt3R on one image pair",
//       [](CLI::App* app) -> fleetcal::tools::RunFn {
//         auto o = std::make_shared<InferOptions>();
//         app->add_option("--model", o->model, "weights")->required();
//         return [o] { return RunInfer(*o); };
//       });
//
// A name with a space ("bench align") is a subcommand of a subcommand. RunFn
// returns the process exit code: 0 ok, 1 the work failed, 2 bad usage or input.
#pragma once

#include <functional>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

namespace fleetcal::tools {

using RunFn = std::function<int()>;
using SetupFn = std::function<RunFn(CLI::App*)>;

struct CommandEntry {
  std::string name;
  std::string help;
  SetupFn setup;
};

std::vector<CommandEntry>& CommandRegistry();

class Command {
 public:
  Command(std::string name, std::string help, SetupFn setup) {
    CommandRegistry().push_back({std::move(name), std::move(help), std::move(setup)});
  }
};

// Exit codes of the binary.
constexpr int kExitOk = 0;
constexpr int kExitFailed = 1;
constexpr int kExitUsage = 2;

}  // namespace fleetcal::tools
