// What the scheduler's event loop shows to the HTTP thread. The loop owns the
// JobTable and must never be read from another thread, so a few times a second
// it copies the live part (workers, the running jobs with their stage and
// progress, each run's job counts) into an immutable Snapshot and swaps it
// into a SnapshotBoard; the HTTP thread takes the newest one under a mutex and
// never blocks the loop for longer than a shared_ptr copy. Everything durable
// (runs, jobs, metrics, artifacts) the HTTP thread reads from its own
// read-only Store connection, but the counts of a run in memory: those come
// from the tally, so that a page never counts a run of 200,000 jobs row by row.
#pragma once

#include <array>
#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

namespace fleetcal::scheduler {

class JobTable;

struct LiveJob {
  std::string id;
  std::string run;
  std::string kind;
  std::string worker;
  int attempt = 0;
  std::string stage;        // empty until the first heartbeat names one
  double progress = 0;      // [0, 1] within the stage
  int64_t started_ms = 0;   // when this attempt was assigned
  int64_t stage_updated_ms = 0;
};

struct LiveWorker {
  std::string id;
  std::string host;
  std::string device;
  int slots = 0;
  bool draining = false;
  int64_t last_seen_ms = 0;        // last HELLO or HEARTBEAT
  std::vector<std::string> jobs;   // running jobs it holds the lease of
};

// A run the loop holds in memory (unfinished, or finished but not yet
// evicted): its job counts as the loop's counters keep them.
struct RunTally {
  std::string state;  // active | succeeded | failed | cancelled
  std::map<std::string, std::array<int64_t, 6>> by_kind;  // kind -> counts by storage::JobState
};

struct Snapshot {
  int64_t time_ms = 0;              // scheduler clock when taken
  std::string endpoint;             // the ZeroMQ endpoint workers connect to
  std::vector<LiveWorker> workers;  // registered workers only
  std::map<std::string, LiveJob> running;  // job id -> live state
  int64_t ready = 0;                // queued jobs whose backoff has ended
  std::map<std::string, RunTally> runs;  // run id -> tally, every run in memory
  int64_t table_loads = 0;          // JobTable::loads(): when it moves, a run outside
                                    // `runs` may have been retried and changed
};

// Copies the live state out of `table`. Called on the loop thread only.
std::shared_ptr<const Snapshot> TakeSnapshot(const JobTable& table, int64_t now_ms,
                                             const std::string& endpoint);

// The one place both threads touch: a mutex-protected pointer swap.
class SnapshotBoard {
 public:
  void Publish(std::shared_ptr<const Snapshot> s) {
    std::lock_guard<std::mutex> l(mu_);
    current_ = std::move(s);
  }
  // Never null: an empty snapshot before the first Publish.
  std::shared_ptr<const Snapshot> Get() const {
    std::lock_guard<std::mutex> l(mu_);
    return current_ ? current_ : std::make_shared<const Snapshot>();
  }

 private:
  mutable std::mutex mu_;
  std::shared_ptr<const Snapshot> current_;  // GUARDED_BY(mu_)
};

}  // namespace fleetcal::scheduler
