// CHUNK (worker -> scheduler): one slice of a chunked artifact, sent under
// CREDIT (docs/PROTOCOL.md). The body's one typed form: the worker encodes it,
// the scheduler decodes it, which is its one check (the codec leaves the body
// to it), and reads the decoded fields. The bytes stay the message's one binary
// frame.
#pragma once

#include <cstdint>
#include <string>

#include "common/protocol.h"
#include "common/status.h"

namespace fleetcal::protocol {

struct ChunkMessage {
  std::string job;
  int attempt = 0;
  std::string name;    // the artifact's
  int64_t offset = 0;  // where the frame's bytes start in it

  // InvalidArgument naming the field when `m` is no well-formed CHUNK (which
  // has exactly one binary frame).
  static StatusOr<ChunkMessage> Decode(const Message& m);
  Message Encode(std::string data) const;
};

}  // namespace fleetcal::protocol
