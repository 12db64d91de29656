// The schema, as numbered migrations. PRAGMA user_version holds the version a
// database is at; each migration runs in its own transaction together with the
// version bump, so a crash mid-migration leaves the previous version intact.
// Never edit a migration that has shipped: add the next one.
#pragma once

#include "common/status.h"
#include "storage/sqlite_db.h"

namespace fleetcal::storage {

int LatestMigrationVersion();
StatusOr<int> ReadSchemaVersion(Db& db);
// Applies migrations (version, target]; target <= 0 means the latest. Refuses
// a database newer than this binary knows (it could hold columns we'd lose).
Status MigrateTo(Db& db, int target = 0);

}  // namespace fleetcal::storage
