#include "storage/blobs.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <filesystem>
#include <system_error>

#include "common/fs.h"
#include "common/ids.h"
#include "common/sha256.h"

namespace fleetcal::storage {
namespace {

namespace fs = std::filesystem;

Status FsyncPath(const std::string& path, bool directory) {
  int fd = ::open(path.c_str(), (directory ? O_RDONLY | O_DIRECTORY : O_RDONLY) | O_CLOEXEC);
  if (fd < 0) return IoError("cannot open " + path + " to fsync it: " + std::strerror(errno));
  int rc = ::fsync(fd);
  int err = errno;
  ::close(fd);
  if (rc != 0) return IoError("cannot fsync " + path + ": " + std::strerror(err));
  return Status::Ok();
}

Status InvalidName(const std::string& sha256) {
  return InvalidArgument("'" + sha256 + "' is not a SHA-256 (64 lowercase hex characters)");
}

}  // namespace

bool IsSha256Hex(const std::string& text) {
  if (text.size() != 64) return false;
  for (char c : text) {
    if (!((c >= '0' && c <= '9') || (c >= 'a' && c <= 'f'))) return false;
  }
  return true;
}

std::string BlobStore::PathFor(const std::string& sha256) const {
  return root_ + "/" + sha256.substr(0, 2) + "/" + sha256;
}

Status BlobStore::EnsureFolder(const std::string& folder) {
  std::error_code ec;
  if (fs::is_directory(folder, ec)) return Status::Ok();
  RETURN_IF_ERROR(MakeDirs(folder));
  // A new folder's entry lives in its parent: fsync the parent, or a crash
  // could lose the folder together with the blob renamed into it.
  RETURN_IF_ERROR(FsyncPath(fs::path(folder).parent_path().string(), true));
  return Status::Ok();
}

StatusOr<std::string> BlobStore::Put(const std::string& bytes) {
  std::string sha = Sha256Hex(bytes);
  RETURN_IF_ERROR(PutHashed(bytes, sha));
  return sha;
}

Status BlobStore::PutHashed(const std::string& bytes, const std::string& sha) {
  if (!IsSha256Hex(sha)) return InvalidName(sha);
  std::string path = PathFor(sha);
  std::error_code ec;
  if (fs::exists(path, ec)) {
    // Same name means same content; a file of the wrong size is damaged (a
    // truncating crash of something else) and is rewritten. Hashing it here
    // would double the cost of every repeated put.
    auto size = fs::file_size(path, ec);
    if (!ec && size == bytes.size()) return Status::Ok();
  }
  RETURN_IF_ERROR(EnsureFolder(root_));
  RETURN_IF_ERROR(EnsureFolder(root_ + "/" + sha.substr(0, 2)));
  return WriteFileAtomic(path, bytes).WithContext("storing blob " + sha);
}

Status BlobStore::PutFile(const std::string& file, const std::string& sha256) {
  if (!IsSha256Hex(sha256)) return InvalidName(sha256);
  ASSIGN_OR_RETURN(std::string actual, Sha256File(file));
  if (actual != sha256) {
    return DataLoss("file " + file + " has sha256 " + actual + ", not the claimed " + sha256 +
                    ": the upload is corrupt, send it again");
  }
  std::string path = PathFor(sha256);
  std::error_code ec;
  if (fs::exists(path, ec) && Verify(sha256).ok()) {
    fs::remove(file, ec);
    return Status::Ok();
  }
  RETURN_IF_ERROR(FsyncPath(file, false));
  return Adopt(file, sha256);
}

Status BlobStore::Adopt(const std::string& file, const std::string& sha256) {
  std::string path = PathFor(sha256);
  std::error_code ec;
  RETURN_IF_ERROR(EnsureFolder(root_));
  RETURN_IF_ERROR(EnsureFolder(root_ + "/" + sha256.substr(0, 2)));
  if (::rename(file.c_str(), path.c_str()) != 0) {
    if (errno != EXDEV) {
      return IoError("cannot move " + file + " to " + path + ": " + std::strerror(errno));
    }
    // Another file system: copy through a durable temporary instead.
    ASSIGN_OR_RETURN(std::string bytes, ReadFile(file));
    RETURN_IF_ERROR(WriteFileAtomic(path, bytes).WithContext("storing blob " + sha256));
    fs::remove(file, ec);
    return Status::Ok();
  }
  return FsyncPath(root_ + "/" + sha256.substr(0, 2), true);
}

StatusOr<std::unique_ptr<BlobSpool>> BlobStore::StartSpool() {
  const std::string folder = root_ + "/spool";
  RETURN_IF_ERROR(EnsureFolder(root_));
  RETURN_IF_ERROR(EnsureFolder(folder));
  std::string path = folder + "/" + RandomHex(8) + ".part";
  int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0644);
  if (fd < 0) return IoError("cannot create spool file " + path + ": " + std::strerror(errno));
  return std::unique_ptr<BlobSpool>(new BlobSpool(this, path, fd));
}

BlobSpool::BlobSpool(BlobStore* store, std::string path, int fd)
    : store_(store), path_(std::move(path)), fd_(fd), hash_(std::make_unique<Sha256>()) {}

BlobSpool::~BlobSpool() {
  if (fd_ >= 0) ::close(fd_);
  if (!finished_) {
    std::error_code ec;
    fs::remove(path_, ec);
  }
}

Status BlobSpool::Append(std::string_view bytes) {
  if (fd_ < 0) return FailedPrecondition("spool " + path_ + " is finished");
  size_t done = 0;
  while (done < bytes.size()) {
    ssize_t n = ::write(fd_, bytes.data() + done, bytes.size() - done);
    if (n < 0) {
      if (errno == EINTR) continue;
      return IoError("cannot write spool file " + path_ + ": " + std::strerror(errno));
    }
    done += static_cast<size_t>(n);
  }
  hash_->Update(bytes);
  size_ += static_cast<int64_t>(bytes.size());
  return Status::Ok();
}

StatusOr<std::string> BlobSpool::Finish(const std::string& expected_sha256) {
  if (fd_ < 0) return FailedPrecondition("spool " + path_ + " is finished");
  std::string actual = hash_->HexDigest();
  int rc = ::fsync(fd_);
  int err = errno;
  ::close(fd_);
  fd_ = -1;
  if (rc != 0) return IoError("cannot fsync spool file " + path_ + ": " + std::strerror(err));
  if (actual != expected_sha256) {
    return DataLoss("upload hashes to " + actual + ", not the claimed " + expected_sha256 +
                    ": corrupt in transit, nothing stored");
  }
  std::error_code ec;
  auto existing = fs::file_size(store_->PathFor(actual), ec);
  if (!ec && static_cast<int64_t>(existing) == size_) return actual;  // same content stored
  RETURN_IF_ERROR(store_->Adopt(path_, actual));
  finished_ = true;
  return actual;
}

StatusOr<std::string> BlobStore::Read(const std::string& sha256) const {
  if (!IsSha256Hex(sha256)) return InvalidName(sha256);
  std::string path = PathFor(sha256);
  if (!FileExists(path)) {
    return NotFound("blob " + sha256 + " is missing (" + path + ")");
  }
  ASSIGN_OR_RETURN(std::string bytes, ReadFile(path));
  std::string actual = Sha256Hex(bytes);
  if (actual != sha256) {
    return DataLoss("blob " + path + " is corrupt: its bytes hash to " + actual +
                    "; restore it from a backup or re-run the job that made it");
  }
  return bytes;
}

Status BlobStore::Verify(const std::string& sha256, int64_t expected_bytes) const {
  if (!IsSha256Hex(sha256)) return InvalidName(sha256);
  std::string path = PathFor(sha256);
  std::error_code ec;
  auto size = fs::file_size(path, ec);
  if (ec) return NotFound("blob " + sha256 + " is missing (" + path + ")");
  if (expected_bytes >= 0 && static_cast<int64_t>(size) != expected_bytes) {
    return DataLoss("blob " + path + " has " + std::to_string(size) + " bytes, its row says " +
                    std::to_string(expected_bytes));
  }
  ASSIGN_OR_RETURN(std::string actual, Sha256File(path));
  if (actual != sha256) {
    return DataLoss("blob " + path + " is corrupt: its bytes hash to " + actual);
  }
  return Status::Ok();
}

StatusOr<int64_t> BlobStore::Size(const std::string& sha256) const {
  if (!IsSha256Hex(sha256)) return InvalidName(sha256);
  std::error_code ec;
  auto size = fs::file_size(PathFor(sha256), ec);
  if (ec) return NotFound("blob " + sha256 + " is missing");
  return static_cast<int64_t>(size);
}

StatusOr<std::vector<std::string>> BlobStore::ListFiles() const {
  std::vector<std::string> files;
  std::error_code ec;
  if (!fs::exists(root_, ec)) return files;
  fs::recursive_directory_iterator it(root_, ec), end;
  if (ec) return IoError("cannot list " + root_ + ": " + ec.message());
  for (; it != end; it.increment(ec)) {
    if (ec) return IoError("cannot list " + root_ + ": " + ec.message());
    if (it->is_regular_file(ec)) {
      files.push_back(fs::relative(it->path(), root_, ec).string());
    }
  }
  return files;
}

}  // namespace fleetcal::storage
