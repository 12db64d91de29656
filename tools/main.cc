// The fleetcal binary: one executable, subcommands registered by tools/cmd_*.cc.
#include <algorithm>
#include <csignal>
#include <iostream>
#include <map>
#include <memory>

#include "common/logging.h"
#include "tools/child_process.h"
#include "tools/command.h"

namespace fleetcal::tools {
std::vector<CommandEntry>& CommandRegistry() {
  static std::vector<CommandEntry> registry;
  return registry;
}

namespace {
std::atomic<bool> g_stop{false};
volatile std::sig_atomic_t g_stop_signal = 0;
void RecordStopSignal(int sig) {
  g_stop_signal = sig;
  g_stop = true;
}
}  // namespace

std::atomic<bool>& StopRequested() { return g_stop; }

void RestoreDefaultStopSignals() {
  std::signal(SIGINT, SIG_DFL);
  std::signal(SIGTERM, SIG_DFL);
  if (g_stop_signal != 0) std::raise(g_stop_signal);
}
}  // namespace fleetcal::tools

int main(int argc, char** argv) {
  using namespace fleetcal::tools;
  CatchStopSignals(RecordStopSignal);
  CLI::App app{"fleetcal: self-calibrates DUSt3R to every driving segment of a fleet (LoRA3D)"};
  app.require_subcommand(1);
  // --log-level and --log-json may also follow the subcommand
  // (`fleetcal scheduler --log-level debug`); subcommands inherit this.
  app.fallthrough();
  std::string log_level = "info";
  bool log_json = false;
  app.add_option("--log-level", log_level, "trace, debug, info, warn, error, off")
      ->capture_default_str();
  app.add_flag("--log-json", log_json, "log one JSON object per line on stderr");
  app.set_version_flag("--version", BuildId());

  auto entries = CommandRegistry();
  std::sort(entries.begin(), entries.end(),
            [](const CommandEntry& a, const CommandEntry& b) { return a.name < b.name; });
  std::map<std::string, CLI::App*> parents;
  std::vector<std::pair<CLI::App*, RunFn>> runs;
  for (const auto& e : entries) {
    CLI::App* parent = &app;
    std::string leaf = e.name;
    auto space = e.name.find(' ');
    if (space != std::string::npos) {
      std::string head = e.name.substr(0, space);
      leaf = e.name.substr(space + 1);
      auto it = parents.find(head);
      if (it == parents.end()) {
        CLI::App* p = app.add_subcommand(head, head + " subcommands");
        p->require_subcommand(1);
        it = parents.emplace(head, p).first;
      }
      parent = it->second;
    }
    CLI::App* sub = parent->add_subcommand(leaf, e.help);
    runs.emplace_back(sub, e.setup(sub));
  }
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    int rc = app.exit(e);
    return rc == 0 ? kExitOk : kExitUsage;
  }
  if (auto st = fleetcal::InitLogging(log_level, log_json, "fleetcal"); !st.ok()) {
    std::cerr << "fleetcal: " << st.message() << "\n";
    return kExitUsage;
  }
  for (size_t k = 0; k < runs.size(); ++k) {
    if (!runs[k].first->parsed()) continue;
    if (entries[k].on_signal == OnStopSignal::kDefault) RestoreDefaultStopSignals();
    return runs[k].second();
  }
  return kExitUsage;
}
