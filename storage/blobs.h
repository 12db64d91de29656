// Content-addressed blob files beside the database: `<root>/ab/abcdef...`
// (the full lowercase SHA-256 as the name, its first two characters as the
// folder, so no folder holds more than 1/256 of the blobs). A blob is written
// to a temporary name, fsynced, renamed and its folder fsynced: once Put
// returns, the bytes survive a crash, and a reader never sees a partial file.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "common/status.h"

namespace fleetcal {
class Sha256;
}

namespace fleetcal::storage {

bool IsSha256Hex(const std::string& text);  // 64 lowercase hex characters

class BlobSpool;

class BlobStore {
 public:
  explicit BlobStore(std::string root) : root_(std::move(root)) {}
  const std::string& root() const { return root_; }
  std::string PathFor(const std::string& sha256) const;

  // Idempotent: a blob that exists already is not rewritten.
  StatusOr<std::string> Put(const std::string& bytes);
  // Put when the caller has hashed the bytes already (saves a second pass).
  Status PutHashed(const std::string& bytes, const std::string& sha256);
  // Moves `file` in after checking it hashes to `sha256` (DataLoss if not).
  Status PutFile(const std::string& file, const std::string& sha256);
  // A blob that arrives piece by piece (a chunked upload), spooled to disk
  // rather than held in memory.
  StatusOr<std::unique_ptr<BlobSpool>> StartSpool();
  // DataLoss when the bytes on disk do not hash to their name.
  StatusOr<std::string> Read(const std::string& sha256) const;
  // Streams the file through SHA-256 and checks its size when expected >= 0.
  Status Verify(const std::string& sha256, int64_t expected_bytes = -1) const;
  // Size of an existing blob; NotFound when absent.
  StatusOr<int64_t> Size(const std::string& sha256) const;
  // Every file under the root (blob names and leftover temporaries), relative
  // to the root, e.g. "ab/abcdef...".
  StatusOr<std::vector<std::string>> ListFiles() const;

 private:
  friend class BlobSpool;
  Status EnsureFolder(const std::string& folder);
  // Renames a durable file that hashes to `sha256` into place.
  Status Adopt(const std::string& file, const std::string& sha256);
  std::string root_;
};

// Bytes go to a temporary file under the blob root as they arrive and are
// hashed on the way, so a 20 MB adapter costs the scheduler a file descriptor,
// not 20 MB. Finish() makes the file durable under its content address; a
// spool destroyed unfinished removes its temporary.
class BlobSpool {
 public:
  ~BlobSpool();
  BlobSpool(const BlobSpool&) = delete;
  BlobSpool& operator=(const BlobSpool&) = delete;
  Status Append(std::string_view bytes);
  int64_t size() const { return size_; }
  // fsync, check the bytes hash to `expected_sha256` (DataLoss and nothing
  // stored if not), rename into place. Returns the blob's SHA-256.
  StatusOr<std::string> Finish(const std::string& expected_sha256);

 private:
  friend class BlobStore;
  BlobSpool(BlobStore* store, std::string path, int fd);
  BlobStore* store_;
  std::string path_;
  int fd_ = -1;
  int64_t size_ = 0;
  std::unique_ptr<Sha256> hash_;
  bool finished_ = false;
};

}  // namespace fleetcal::storage
