// HELLO (worker -> scheduler): a worker introduces itself, on connect, after
// each reconnect and when asked (docs/PROTOCOL.md). The body's one typed form:
// the worker encodes it, the scheduler decodes it, which is its one check (the
// codec leaves the body to it), and reads the decoded fields.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "common/protocol.h"
#include "common/running_entry.h"
#include "common/status.h"

namespace fleetcal::protocol {

struct HelloMessage {
  // The worker's id; the scheduler goes by the identity frame instead.
  std::string worker;
  int slots = 0;     // jobs run at once, 0..1024
  int prefetch = 0;  // jobs held unstarted beyond the slots, 0..64
  std::string host;
  std::string device;  // "cpu" or "cuda:N"
  double gpu_mem_mb = 0;
  std::string build;  // version and commit
  // The handler kinds it runs. Absent: any kind (an empty list gets none).
  std::optional<std::vector<std::string>> kinds;
  bool draining = false;
  std::vector<RunningEntry> running;
  // The highest ASSIGN seq received; -1 (sent as absent): unknown.
  int64_t assigned_seq = -1;

  // InvalidArgument naming the field when `m` is no well-formed HELLO.
  static StatusOr<HelloMessage> Decode(const Message& m);
  Message Encode() const;
};

}  // namespace fleetcal::protocol
