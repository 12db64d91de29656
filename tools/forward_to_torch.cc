// `fleetcal` links no libtorch: the subcommands that need it (worker, demo,
// study, infer, ...) run in fleetcal-torch, which this binary execs with its
// own command line, so the process (pid, signals, exit code, output) is the
// one the user started. fleetcal-torch lies next to this binary (a build
// folder, /usr/local/bin) or in ../libexec/fleetcal/ (an install prefix).
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <iostream>
#include <set>

#include "tools/command.h"
#include "tools/forwarded_commands.h"

namespace fleetcal::tools {
namespace {

std::string SelfDir() {
  char buf[4096];
  ssize_t n = ::readlink("/proc/self/exe", buf, sizeof(buf) - 1);
  if (n <= 0) return ".";
  std::string path(buf, static_cast<size_t>(n));
  auto slash = path.rfind('/');
  return slash == std::string::npos ? "." : path.substr(0, slash);
}

std::vector<std::string> TorchBinaryCandidates() {
  const std::string dir = SelfDir();
  return {dir + "/fleetcal-torch", dir + "/../libexec/fleetcal/fleetcal-torch"};
}

int ExecTorchBinary(const std::string& name) {
  std::vector<char*> argv;
  for (const auto& a : ProcessArguments()) argv.push_back(const_cast<char*>(a.c_str()));
  argv.push_back(nullptr);
  std::string tried;
  for (const auto& path : TorchBinaryCandidates()) {
    if (::access(path.c_str(), X_OK) != 0) {
      tried += (tried.empty() ? "" : ", ") + path;
      continue;
    }
    ::execv(path.c_str(), argv.data());
    std::cerr << "fleetcal: cannot run " << path << " for `" << name << "`: " << std::strerror(errno)
              << "\n";
    return kExitFailed;
  }
  std::cerr << "fleetcal: `" << name << "` runs in fleetcal-torch (it needs libtorch), which is not "
            << "installed: looked for " << tried << "\n";
  return kExitFailed;
}

// The names RegisterForwardedCommands added.
std::set<std::string>& ForwardedNames() {
  static std::set<std::string> names;
  return names;
}

}  // namespace

void RegisterForwardedCommands() {
  std::set<std::string> own;
  for (const auto& e : CommandRegistry()) own.insert(e.name);
  for (const auto& c : TorchCommands()) {
    if (own.count(c.name)) continue;
    ForwardedNames().insert(c.name);
    std::string name = c.name;
    CommandRegistry().push_back(
        {c.name, c.help,
         [name](CLI::App* app) -> RunFn {
           // ForwardToTorchBinary execs before parsing; this entry is for the help.
           app->prefix_command();
           app->allow_extras();
           return [name] { return ExecTorchBinary(name); };
         },
         OnStopSignal::kDefault});
  }
}

int ForwardToTorchBinary() {
  const auto& args = ProcessArguments();
  // The subcommand's words: the first two arguments that are not main()'s
  // own options (--log-level takes a value).
  std::vector<std::string> words;
  for (size_t i = 1; i < args.size() && words.size() < 2; ++i) {
    if (args[i] == "--log-level") {
      ++i;
    } else if (args[i].empty() || args[i][0] != '-') {
      words.push_back(args[i]);
    } else if (words.empty() && args[i] != "--log-json" && args[i].rfind("--log-level=", 0) != 0) {
      return -1;  // --help, --version, or a typo for main() to report
    }
  }
  if (words.empty()) return -1;
  std::vector<std::string> names = {words[0]};
  if (words.size() > 1) names.push_back(words[0] + " " + words[1]);
  for (const auto& n : names) {
    if (ForwardedNames().count(n)) return ExecTorchBinary(n);
  }
  return -1;
}

}  // namespace fleetcal::tools
