// ERROR: a refusal, in answer to any message (docs/PROTOCOL.md, "ERROR codes
// the scheduler sends"); a peer may send one to the scheduler, which logs it.
// The body's one typed form: the sender encodes it, the receiver decodes it.
#pragma once

#include <cstdint>
#include <optional>
#include <string>

#include "common/protocol.h"
#include "common/status.h"

namespace fleetcal::protocol {

struct ErrorMessage {
  std::string code;  // a short machine word: "bad_request", "not_found", ...
  std::string message;
  // hello_required only: the refused HEARTBEAT's beat, so the worker can
  // ignore refusals of beats it sent before its latest HELLO.
  std::optional<int64_t> beat;

  // InvalidArgument naming the field when `m` is no well-formed ERROR.
  static StatusOr<ErrorMessage> Decode(const Message& m);
  Message Encode() const;
};

}  // namespace fleetcal::protocol
