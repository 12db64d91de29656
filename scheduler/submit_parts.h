// A SUBMIT too large for one message arrives in parts: each part carries
// `part` (0-based), `parts`, `first` (the index of its first segment in the
// whole list) and its slice of `segments`; part 0 also carries the rest of the
// request (tag, config, ...). SubmitParts holds the parts of each run until
// the last one arrived, then hands back the whole SUBMIT body, which is
// validated and queued as one request. Nothing reaches the store before that.
#pragma once

#include <cstdint>
#include <map>
#include <string>

#include <nlohmann/json.hpp>

#include "common/status.h"

namespace fleetcal::scheduler {

struct SubmitPartsLimits {
  int64_t max_bytes = int64_t{512} << 20;  // segment text held, all uploads together
  int max_uploads = 16;                    // runs being uploaded at once
  int64_t idle_ms = 10 * 60 * 1000;        // an upload with no part for this long is dropped
};

struct SubmitPartOutcome {
  bool complete = false;
  nlohmann::json body;    // complete: the whole SUBMIT body, without part fields
  int64_t received = 0;   // segments held so far (all of them once complete)
};

class SubmitParts {
 public:
  explicit SubmitParts(SubmitPartsLimits limits = {}) : limits_(limits) {}

  // Adds one part of run `run_id`'s upload. Part 0 (re)starts it; a part
  // already received is acknowledged again and changes nothing (a resend).
  // NotFound: a later part without the upload (the scheduler restarted, or
  // it expired); InvalidArgument: a part that does not follow the ones held;
  // FailedPrecondition: over the limits. On any error but a resend the
  // upload is dropped, so a refused run holds nothing.
  StatusOr<SubmitPartOutcome> Add(const std::string& run_id, nlohmann::json part, int64_t now_ms);
  void Drop(const std::string& run_id);
  bool Holds(const std::string& run_id) const { return uploads_.count(run_id) > 0; }
  int64_t bytes() const { return bytes_; }

 private:
  struct Upload {
    nlohmann::json body;  // part 0's fields, segments appended as they come
    int64_t parts = 0;
    int64_t next_part = 0;
    int64_t bytes = 0;
    int64_t last_ms = 0;
  };
  void DropIdle(int64_t now_ms);
  StatusOr<SubmitPartOutcome> Append(const std::string& run_id, Upload& upload, nlohmann::json part,
                                     int64_t now_ms);

  SubmitPartsLimits limits_;
  std::map<std::string, Upload> uploads_;
  int64_t bytes_ = 0;
};

// Whether a SUBMIT body is one part of a larger request.
inline bool IsSubmitPart(const nlohmann::json& body) { return body.contains("parts"); }

}  // namespace fleetcal::scheduler
