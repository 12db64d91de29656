// CANCEL (scheduler -> worker): stop one stale attempt of a job, or every
// attempt of it (docs/PROTOCOL.md). A client's CANCEL names a run or a job by
// `id` instead and is answered with a count; this is the worker's form. The
// body's one typed form: the scheduler encodes it, the worker decodes it.
#pragma once

#include <optional>
#include <string>

#include "common/protocol.h"
#include "common/status.h"

namespace fleetcal::protocol {

struct WorkerCancelMessage {
  std::string job;
  // Present: only that attempt stops (a newer attempt of the job on the same
  // worker keeps running). Absent: every attempt of the job (a user cancel).
  std::optional<int> attempt;

  // InvalidArgument naming the field when `m` is no well-formed CANCEL to a
  // worker.
  static StatusOr<WorkerCancelMessage> Decode(const Message& m);
  Message Encode() const;
};

}  // namespace fleetcal::protocol
