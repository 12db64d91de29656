// WELCOME (scheduler -> worker): the reply to HELLO, with the scheduler's
// timing (docs/PROTOCOL.md). The body's one typed form: the scheduler encodes
// it, the worker decodes it, which is its one check (the codec leaves the body
// to it), and reads the decoded fields.
#pragma once

#include <cstdint>

#include "common/protocol.h"
#include "common/status.h"

namespace fleetcal::protocol {

struct WelcomeMessage {
  // The scheduler's heartbeat period and lease timeout. Both are optional on
  // the wire (0 when absent); the scheduler always sends them and the worker
  // keeps its own timing.
  int64_t heartbeat_ms = 0;
  int64_t lease_ms = 0;

  // InvalidArgument naming the field when `m` is no well-formed WELCOME.
  static StatusOr<WelcomeMessage> Decode(const Message& m);
  Message Encode() const;
};

}  // namespace fleetcal::protocol
