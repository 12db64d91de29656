// Makes finished upload spools durable off the scheduler's loop: fsync of a
// 20 MB file takes tens of milliseconds, which the loop (dispatch, leases,
// every other upload) must not wait for. One thread takes spools in order,
// finishes each (fsync, hash check, rename into the blob folder) and queues
// the outcome; an eventfd in the loop's poll set says when outcomes wait.
#pragma once

#include <condition_variable>
#include <deque>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "common/status.h"
#include "storage/blobs.h"

namespace fleetcal::scheduler {

class SpoolFinisher {
 public:
  struct Task {
    std::string job;
    int attempt = 0;
    std::string name;  // the artifact
    std::string expected_sha256;
    std::unique_ptr<storage::BlobSpool> spool;
  };
  struct Done {
    std::string job;
    int attempt = 0;
    std::string name;
    Status status;  // DataLoss: the bytes do not hash to what was claimed
  };

  static StatusOr<std::unique_ptr<SpoolFinisher>> Start();
  ~SpoolFinisher();  // finishes what was submitted, then stops
  void Submit(Task task);
  // Readable (POLLIN) while outcomes wait; TakeDone() clears it.
  int wake_fd() const { return wake_fd_; }
  std::vector<Done> TakeDone();

 private:
  SpoolFinisher() = default;
  void Run();
  int wake_fd_ = -1;
  std::mutex mu_;
  std::condition_variable cv_;
  std::deque<Task> tasks_;
  std::vector<Done> done_;
  bool stop_ = false;
  std::thread thread_;
};

}  // namespace fleetcal::scheduler
