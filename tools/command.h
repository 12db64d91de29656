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

#include <atomic>
#include <functional>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

namespace fleetcal::tools {

using RunFn = std::function<int()>;
using SetupFn = std::function<RunFn(CLI::App*)>;

// What SIGINT and SIGTERM do while the command runs. main() catches both
// from its first line; a kDrain command polls StopRequested() and drains
// (finishes or hands back its work, exits 0); for a kDefault command main()
// restores the default action before running it (and re-raises a signal that
// came while the binary was starting).
enum class OnStopSignal { kDefault, kDrain };

struct CommandEntry {
  std::string name;
  std::string help;
  SetupFn setup;
  OnStopSignal on_signal = OnStopSignal::kDefault;
};

std::vector<CommandEntry>& CommandRegistry();

class Command {
 public:
  Command(std::string name, std::string help, SetupFn setup,
          OnStopSignal on_signal = OnStopSignal::kDefault) {
    CommandRegistry().push_back({std::move(name), std::move(help), std::move(setup), on_signal});
  }
};

// The command line main() was given, argv[0] included.
const std::vector<std::string>& ProcessArguments();

// Adds to the registry the subcommands this binary hands to another:
// `fleetcal` registers fleetcal-torch's (forward_to_torch.cc), which exec
// that binary with the same arguments; fleetcal-torch registers none.
void RegisterForwardedCommands();
// Before parsing: when the command line names a forwarded subcommand, execs
// it (so all its arguments, --help included, are that binary's) and returns
// only on failure, with the exit code; otherwise -1.
int ForwardToTorchBinary();

// "fleetcal <version> (<commit>[+dirty])" (build_info.cc, generated).
std::string BuildId();

// Set once SIGINT or SIGTERM arrived, also before the command started.
std::atomic<bool>& StopRequested();
// For a kDrain command that turns out not to drain (`chaos` as the driver,
// not as a worker child): the default actions back, an early signal re-raised.
void RestoreDefaultStopSignals();

// Exit codes of the binary.
constexpr int kExitOk = 0;
constexpr int kExitFailed = 1;
constexpr int kExitUsage = 2;

}  // namespace fleetcal::tools
