// ACK (scheduler -> worker): the scheduler is done with this attempt's RESULT,
// so the worker stops resending it and cleans up (docs/PROTOCOL.md). The body's
// one typed form: the scheduler encodes it, the worker decodes it, which is its
// one check (the codec leaves the body to it), and reads the decoded fields.
#pragma once

#include <string>

#include "common/protocol.h"
#include "common/status.h"

namespace fleetcal::protocol {

struct AckMessage {
  std::string job;
  int attempt = 0;

  // InvalidArgument naming the field when `m` is no well-formed ACK.
  static StatusOr<AckMessage> Decode(const Message& m);
  Message Encode() const;
};

}  // namespace fleetcal::protocol
