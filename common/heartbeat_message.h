// HEARTBEAT (worker -> scheduler): the jobs a worker holds, every heartbeat
// period (docs/PROTOCOL.md). The body's one typed form: the worker encodes it,
// the scheduler decodes it, which is its one check (the codec leaves the body
// to it), and reads the decoded fields. The scheduler's HEARTBEAT back is an
// empty echo, with no struct.
#pragma once

#include <cstdint>
#include <optional>
#include <vector>

#include "common/protocol.h"
#include "common/running_entry.h"
#include "common/status.h"

namespace fleetcal::protocol {

struct HeartbeatMessage {
  std::vector<RunningEntry> running;
  bool draining = false;
  // The worker's count of beats, 1, 2, ...: a refusal (ERROR hello_required)
  // echoes it, so the worker can ignore refusals of beats sent before its
  // latest HELLO.
  std::optional<int64_t> beat;

  // InvalidArgument naming the field when `m` is no well-formed HEARTBEAT.
  static StatusOr<HeartbeatMessage> Decode(const Message& m);
  Message Encode() const;
};

}  // namespace fleetcal::protocol
