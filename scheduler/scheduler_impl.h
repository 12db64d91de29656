// Internals of the Scheduler: the Impl's state and the types its source files
// (scheduler.cc for the loop and the workers, scheduler_*.cc each for the
// messages its first lines name) share.
#pragma once

#include <array>
#include <deque>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>
#include <zmq.hpp>

#include "common/protocol.h"
#include "common/result_message.h"
#include "scheduler/job_table.h"
#include "scheduler/ops.h"
#include "scheduler/request_budget.h"
#include "scheduler/scheduler.h"
#include "scheduler/security.h"
#include "scheduler/spool_finisher.h"
#include "scheduler/submit_parts.h"
#include "storage/blobs.h"
#include "storage/store.h"

namespace fleetcal::scheduler {

// The ERROR code a client request's failure gets ("not_found", "bad_request", ...).
const char* ErrorCodeFor(const Status& st);
nlohmann::json ArtifactJson(const storage::ArtifactRecord& a);

// One artifact of a result on its way in: inline (bytes came with RESULT) or
// chunked (arriving in CHUNK messages under credit).
// Chunked ones stream into a spool file under the blob folder, never into
// memory; once complete, input.bytes is empty and input.sha256 names the
// durable blob.
struct IncomingArtifact {
  storage::ArtifactInput input;
  int64_t expected_bytes = 0;
  bool chunked = false;
  bool complete = false;
  std::unique_ptr<storage::BlobSpool> spool;  // while a chunked one arrives
  int64_t received = 0;
  bool finishing = false;  // all bytes in; the SpoolFinisher makes them durable
};

// A successful RESULT whose artifacts are (being) received.
struct PendingResult {
  std::string worker;
  std::string job;
  int attempt = 0;
  std::vector<protocol::ResultMetric> metrics;
  std::vector<IncomingArtifact> artifacts;
  int64_t last_activity_ms = 0;
  bool credited = false;  // admitted: receiving chunks (see AdmitUploads)
  bool Complete() const {
    for (const auto& a : artifacts) {
      if (!a.complete) return false;
    }
    return true;
  }
  // Some artifact still has bytes to come.
  bool Receiving() const {
    for (const auto& a : artifacts) {
      if (!a.complete && !a.finishing) return true;
    }
    return false;
  }
};

struct Scheduler::Impl {
  Impl(const SchedulerOptions& o, const Clock* c, Policy p)
      : options(o),
        clock(c),
        table(c, p),
        router(context, zmq::socket_type::router),
        client_budget(o.client_requests_per_s, o.client_request_burst),
        pull_budget(o.client_pull_bytes_per_s, o.client_pull_burst_bytes) {}

  // scheduler.cc
  Status Recover();
  Status Bind();
  Status Loop(const std::atomic<bool>& stop);
  // Loop's stages, in the order of one iteration.
  StatusOr<bool> WaitForWork(zmq::pollitem_t* items);  // false: interrupted by a signal
  void ReceiveMessages();                              // at most kMessagesPerIteration, each handled
  Status CommitAndDispatch();                          // durable transitions, timers, new assignments
  void BackOffFailedWrites(const Status& st, const std::atomic<bool>& stop);
  void NoteWritesWorkAgain();
  void SendAssignments();
  void SweepClientBudgets();                           // once a second
  void Handle(protocol::Message& m);
  nlohmann::json WithInputs(const storage::JobRecord& job);
  void HandleHello(const protocol::Message& m);
  void HandleHeartbeat(const protocol::Message& m);
  void HandleResult(protocol::Message& m);
  void HandleChunk(protocol::Message& m);
  void HandleLog(const protocol::Message& m);
  void GrantCredit(PendingResult& p);
  // At most options.max_active_uploads chunked uploads receive credit at
  // once, the rest wait in arrival order: the chunks in flight are bounded
  // by max_active_uploads * credit_chunks * kChunkBytes, whatever the number
  // of results that finish together.
  void AdmitUploads();
  // A chunked artifact has all its bytes: the finisher makes it a blob.
  void FinishSpool(PendingResult& p, IncomingArtifact& a);
  // Outcomes of the finisher: the artifact is complete, or the job fails.
  void OnSpoolsFinished();
  Status Flush();
  void CommitReady();
  void DropStaleUploads();
  void Send(protocol::Message m);
  void SendNow(const protocol::Message& m);
  void SendOutbox();
  void Reply(const protocol::Message& request, protocol::Message reply);
  void ReplyError(const protocol::Message& request, const std::string& code,
                  const std::string& message);

  // scheduler_requests.cc (STATUS: scheduler_status.cc)
  void HandleSubmit(const protocol::Message& m);
  // One part of a SUBMIT in parts (submit_parts.h); the last one queues the run.
  void HandleSubmitPart(const protocol::Message& m, const std::string& run_id);
  // Validates a whole SUBMIT body, stores and queues its run, replies.
  void QueueSubmittedRun(const protocol::Message& m, nlohmann::json body, const std::string& run_id);
  void HandleStatus(const protocol::Message& m);
  void HandleLogs(const protocol::Message& m);
  void HandlePull(const protocol::Message& m);
  void HandleCancel(const protocol::Message& m);
  void HandleRetry(const protocol::Message& m);

  // scheduler_adapters.cc
  void HandleAdapters(const protocol::Message& m);
  void HandlePromote(const protocol::Message& m);
  // What a PULL by scene serves: the run's adapter with `run`, else the
  // champion (or `alias`) on `base` (any one base when absent).
  StatusOr<storage::ArtifactRecord> SceneAdapter(const nlohmann::json& body);
  // Loads the jobs of a finished run back into the table (for retry).
  Status AdoptRun(const std::string& run);
  nlohmann::json JobJson(const storage::JobRecord& j) const;
  nlohmann::json RunSummary(const storage::RunRecord& run);
  // A run's job counts by state (indexed by storage::JobState) and its state:
  // the table's counters for a run in memory, one aggregate query otherwise.
  std::array<int64_t, 6> RunCountsOf(const storage::RunRecord& run, std::string* state);

  SchedulerOptions options;
  const Clock* clock;
  JobTable table;
  std::unique_ptr<storage::Store> store;
  zmq::context_t context;
  // Declared before `router` so it is destroyed after it: the ZAP handler must
  // outlive every socket it guards (security.h).
  std::unique_ptr<CurveServer> curve;
  zmq::socket_t router;
  std::string endpoint;
  std::vector<protocol::Message> outbox;        // sent after the iteration's writes
  std::map<std::string, PendingResult> uploads;  // job -> result being received
  SubmitParts submit_parts;                      // SUBMITs in parts, until the last arrives
  std::vector<std::string> ready_to_commit;      // jobs in `uploads` now complete
  std::deque<std::string> upload_queue;          // chunked uploads waiting for credit
  std::unique_ptr<SpoolFinisher> finisher;
  std::vector<std::pair<storage::JobRecord, std::string>> unflushed;  // failed writes
  int flush_failures = 0;            // consecutive failed flushes
  std::vector<Assignment> unsent;    // this iteration's assignments, until their write is durable
  int64_t store_failing_since_ms = 0;
  // Finished runs whose status write failed: tried again at the next flush.
  std::vector<std::pair<std::string, std::string>> unfinished_runs;
  RequestBudget client_budget;
  RequestBudget pull_budget;         // PULL reply bytes per client
  int64_t rate_limited = 0;          // client requests refused by the budget
  int64_t budget_swept_ms = 0;       // when idle peers last left client_budget
  int64_t undelivered = 0;           // replies dropped (a peer's queue full or the peer gone)
  std::unique_ptr<Ops> ops;  // metrics, snapshots, HTTP; last member: destroyed (stopped) first
};

}  // namespace fleetcal::scheduler
