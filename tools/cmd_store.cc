// fleetcal store check: PRAGMA integrity_check plus every blob's checksum.
// Opens the store read-only, so it is safe beside a running scheduler (WAL
// readers do not block the writer).
#include <iostream>
#include <memory>

#include <nlohmann/json.hpp>

#include "storage/store.h"
#include "tools/command.h"

namespace fleetcal::tools {
namespace {

struct StoreCheckOptions {
  std::string db = "fleetcal.db";
  bool json = false;
};

int RunStoreCheck(const StoreCheckOptions& o) {
  storage::StoreOptions options;
  options.path = o.db;
  options.read_only = true;
  auto store = storage::Store::Open(options);
  if (!store.ok()) {
    std::cerr << "store check: " << store.status().ToString() << "\n";
    StatusCode code = store.status().code();
    return code == StatusCode::kNotFound || code == StatusCode::kInvalidArgument ? kExitUsage
                                                                                 : kExitFailed;
  }
  auto report = (*store)->Check();
  if (!report.ok()) {
    std::cerr << "store check: " << report.status().ToString() << "\n";
    return kExitFailed;
  }
  if (o.json) {
    nlohmann::json out = {{"db", o.db},
                          {"ok", report->ok()},
                          {"schema_version", (*store)->SchemaVersion()},
                          {"integrity", report->integrity_message},
                          {"blobs_checked", report->blobs_checked},
                          {"orphan_blobs", report->orphan_blobs},
                          {"problems", report->problems}};
    std::cout << out.dump(2, ' ', false, nlohmann::json::error_handler_t::replace) << "\n";
  } else {
    std::cout << "store " << o.db << " (schema v" << (*store)->SchemaVersion() << ")\n"
              << "  integrity_check: " << report->integrity_message << "\n"
              << "  blobs verified:  " << report->blobs_checked << "\n"
              << "  orphan blobs:    " << report->orphan_blobs
              << " (bytes no row refers to, e.g. from a crash before a commit; harmless)\n";
    for (const std::string& problem : report->problems) std::cout << "  PROBLEM: " << problem << "\n";
    std::cout << (report->ok() ? "OK" : "NOT OK: " + std::to_string(report->problems.size()) +
                                            " problem(s)" +
                                            (report->integrity_ok ? "" : ", integrity check failed"))
              << "\n";
  }
  return report->ok() ? kExitOk : kExitFailed;
}

const Command kStoreCheck(
    "store check", "Check the store: SQLite integrity and every artifact blob's SHA-256",
    [](CLI::App* app) -> RunFn {
      auto o = std::make_shared<StoreCheckOptions>();
      app->add_option("--db", o->db, "the database file")->capture_default_str();
      app->add_flag("--json", o->json, "print one JSON object");
      return [o] { return RunStoreCheck(*o); };
    });

}  // namespace
}  // namespace fleetcal::tools
