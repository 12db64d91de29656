// `fleetcal adapters SCENE [--json]`: the scene's adapters, newest first, each
// with its run, base model and config hashes, evaluation metrics, alias and
// when and by what it became champion.
#include <cstdio>
#include <ctime>

#include "tools/client_cli.h"

namespace fleetcal::tools {
namespace {

using nlohmann::json;

struct AdaptersOptions {
  std::string scene;
  bool json = false;
  std::string connect;
};

std::string Short(const json& sha) {
  const std::string s = sha.get<std::string>();
  return s.empty() ? "-" : s.substr(0, 12);
}

std::string LocalTime(int64_t ms) {
  if (ms <= 0) return "-";
  std::time_t t = static_cast<std::time_t>(ms / 1000);
  char text[32];
  std::strftime(text, sizeof text, "%Y-%m-%d %H:%M:%S", std::localtime(&t));
  return text;
}

// "ate_m 0.123/0.101" per metric: pretrained/calibrated.
std::string MetricsText(const json& metrics) {
  std::string out;
  const json pre = metrics.value("pretrained", json::object());
  const json cal = metrics.value("calibrated", json::object());
  for (const char* name : {"ate_m", "afe_pct", "point_err"}) {
    if (!cal.contains(name)) continue;
    char cell[64];
    std::snprintf(cell, sizeof cell, "%s %.4g/%.4g", name, pre.value(name, NAN),
                  cal[name].get<double>());
    out += (out.empty() ? "" : "  ") + std::string(cell);
  }
  return out.empty() ? "(not evaluated)" : out + " (pretrained/calibrated)";
}

void PrintAdapters(const json& reply) {
  for (const auto& a : reply["adapters"]) {
    std::string aliases;
    for (const auto& alias : a["aliases"]) aliases += (aliases.empty() ? "" : ",") + alias.get<std::string>();
    std::printf("artifact %-5lld %-10s run %s  base %s  config %s  %s\n",
                static_cast<long long>(a["artifact"].get<int64_t>()),
                aliases.empty() ? "-" : aliases.c_str(), a["run"].get<std::string>().c_str(),
                Short(a["base_sha256"]).c_str(), Short(a["config_sha256"]).c_str(),
                LocalTime(a["created"].get<int64_t>()).c_str());
    std::printf("    %s\n", MetricsText(a["metrics"]).c_str());
    if (a["promoted"].get<int64_t>() > 0) {
      std::printf("    champion since %s, by %s\n", LocalTime(a["promoted"].get<int64_t>()).c_str(),
                  a["promoted_by"].get<std::string>().c_str());
    }
  }
}

Command kAdapters("adapters", "List a scene's adapters: lineage, metrics, champion and candidate",
                  [](CLI::App* app) -> RunFn {
  auto o = std::make_shared<AdaptersOptions>();
  app->add_option("scene", o->scene, "scene id")->required();
  app->add_flag("--json", o->json, "print JSON");
  AddConnectOption(app, &o->connect);
  return [o] {
    auto reply = Ask(o->connect, protocol::Make(protocol::Type::kAdapters, {{"scene", o->scene}}));
    if (!reply.ok()) return ExitFor(reply.status(), "adapters");
    if (o->json) {
      std::cout << reply->body.dump() << "\n";
    } else {
      PrintAdapters(reply->body);
    }
    return kExitOk;
  };
});

}  // namespace
}  // namespace fleetcal::tools
