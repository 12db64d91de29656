// LOG (worker -> scheduler): a running attempt's new handler lines, sent on
// every loop turn before its RESULT (docs/PROTOCOL.md). The body's one typed
// form: the worker encodes it, the scheduler decodes it, which is its one check
// (the codec leaves the body to it), and reads the decoded fields.
#pragma once

#include <string>
#include <vector>

#include "common/protocol.h"
#include "common/status.h"

namespace fleetcal::protocol {

struct LogMessage {
  std::string job;
  int attempt = 0;
  std::vector<std::string> lines;

  // InvalidArgument naming the field when `m` is no well-formed LOG.
  static StatusOr<LogMessage> Decode(const Message& m);
  Message Encode() const;
};

}  // namespace fleetcal::protocol
