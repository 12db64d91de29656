// A thin adapter over the SQLite C API: one connection, prepared statements
// cached per connection (the scheduler's hot path re-runs the same few
// statements thousands of times a second), bound parameters only, and every
// SQLite error turned into a Status here, so no other file sees an rc.
#pragma once

#include <sqlite3.h>

#include <cstdint>
#include <map>
#include <string>
#include <string_view>

#include "common/status.h"

namespace fleetcal::storage {

// Maps an SQLite result code to a Status naming `context` and what to do.
Status SqliteStatus(int rc, sqlite3* db, const std::string& context);

// A cached statement in use: bind, step, read columns. Resets itself (and
// clears its bindings) when it goes out of scope so it can be reused.
class Stmt {
 public:
  Stmt(sqlite3* db, sqlite3_stmt* stmt) : db_(db), stmt_(stmt) {}
  Stmt(Stmt&& other) noexcept : db_(other.db_), stmt_(other.stmt_) { other.stmt_ = nullptr; }
  Stmt(const Stmt&) = delete;
  Stmt& operator=(const Stmt&) = delete;
  ~Stmt();

  // Parameters are 1-based as in SQLite.
  Stmt& Bind(int index, int64_t value);
  Stmt& Bind(int index, int value) { return Bind(index, static_cast<int64_t>(value)); }
  Stmt& Bind(int index, double value);
  Stmt& Bind(int index, std::string_view text);
  Stmt& Bind(int index, const char* text) { return Bind(index, std::string_view(text)); }
  Stmt& Bind(int index, const std::string& text) { return Bind(index, std::string_view(text)); }
  Stmt& BindBlob(int index, std::string_view bytes);

  // Returns true with a row, false when done; a Status on error.
  StatusOr<bool> Step();
  // Steps to completion, for statements that return no rows.
  Status Run();

  int64_t Int(int col) const { return sqlite3_column_int64(stmt_, col); }
  double Double(int col) const { return sqlite3_column_double(stmt_, col); }
  std::string Text(int col) const;
  bool IsNull(int col) const { return sqlite3_column_type(stmt_, col) == SQLITE_NULL; }

 private:
  sqlite3* db_;
  sqlite3_stmt* stmt_;
  int bind_rc_ = SQLITE_OK;  // first bind failure, reported by Step()
};

class Db {
 public:
  Db() = default;
  ~Db();
  Db(const Db&) = delete;
  Db& operator=(const Db&) = delete;

  // flags: SQLITE_OPEN_READONLY or SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE.
  Status Open(const std::string& path, int flags);
  // Read-only with SQLite's immutable=1: no locks and no -shm/-wal files, for
  // a database on a read-only folder or file system that has no WAL content.
  // Never for a file a writer may change: such a reader would not see it.
  Status OpenImmutable(const std::string& path);
  // Closes the connection (a later Open starts afresh).
  void Close();
  sqlite3* raw() const { return db_; }
  const std::string& path() const { return path_; }

  // A statement from the per-connection cache, prepared on first use.
  StatusOr<Stmt> Prepare(const std::string& sql);
  // Runs SQL text with no parameters (schema, pragmas, BEGIN/COMMIT).
  Status Exec(const std::string& sql);
  // Runs a pragma or query whose first row's first column is text.
  StatusOr<std::string> QueryText(const std::string& sql);
  int64_t Changes() const { return sqlite3_changes64(db_); }
  int64_t LastInsertRowid() const { return sqlite3_last_insert_rowid(db_); }

 private:
  sqlite3* db_ = nullptr;
  std::string path_;
  std::map<std::string, sqlite3_stmt*> cache_;
};

// BEGIN IMMEDIATE ... COMMIT; rolls back when destroyed uncommitted, so every
// early `return status;` leaves the database as it was. IMMEDIATE takes the
// write lock up front: a deferred transaction that upgrades later can fail
// with SQLITE_BUSY without honouring the busy timeout.
class Transaction {
 public:
  explicit Transaction(Db* db) : db_(db) {}
  ~Transaction();
  Transaction(const Transaction&) = delete;
  Transaction& operator=(const Transaction&) = delete;
  Status Begin();
  Status Commit();

 private:
  Db* db_;
  bool open_ = false;
};

}  // namespace fleetcal::storage
