// `fleetcal keygen --out DIR --name NAME`: a CURVE key pair as DIR/NAME.key
// (public, goes into the scheduler's allowlist or to the clients) and
// DIR/NAME.key_secret (0600, stays with its owner).
#include <iostream>

#include <nlohmann/json.hpp>

#include "common/curve.h"
#include "tools/command.h"

namespace fleetcal::tools {
namespace {

struct KeygenOptions {
  std::string out = ".";
  std::string name;
  bool force = false;
  bool json = false;
};

int RunKeygen(const KeygenOptions& o) {
  auto pair = curve::NewKeyPair();
  if (!pair.ok()) {
    std::cerr << "fleetcal keygen: " << pair.status().message() << "\n";
    return kExitFailed;
  }
  Status st = curve::WriteKeyPair(o.out, o.name, *pair, o.force);
  if (!st.ok()) {
    std::cerr << "fleetcal keygen: " << st.message() << "\n";
    return st.code() == StatusCode::kInvalidArgument || st.code() == StatusCode::kAlreadyExists
               ? kExitUsage
               : kExitFailed;
  }
  const std::string base = o.out + "/" + o.name;
  if (o.json) {
    std::cout << nlohmann::json{{"public_key", pair->public_key},
                                {"public_file", base + ".key"},
                                {"secret_file", base + ".key_secret"}}
                     .dump()
              << "\n";
  } else {
    std::cout << pair->public_key << "\n";
    std::cerr << "wrote " << base << ".key and " << base << ".key_secret (0600)\n";
  }
  return kExitOk;
}

Command kKeygen("keygen", "Write a CURVE key pair (NAME.key, NAME.key_secret) for the scheduler, "
                          "a worker or a client",
                [](CLI::App* app) -> RunFn {
  auto o = std::make_shared<KeygenOptions>();
  app->add_option("--out", o->out, "folder to write into")->capture_default_str();
  app->add_option("--name", o->name,
                  "key name: scheduler, worker, client (deploy/README.md) or any other")
      ->required();
  app->add_flag("--force", o->force, "replace an existing pair of that name");
  app->add_flag("--json", o->json, "print {public_key, public_file, secret_file}");
  return [o] { return RunKeygen(*o); };
});

}  // namespace
}  // namespace fleetcal::tools
