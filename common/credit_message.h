// CREDIT (scheduler -> worker): leave to send `chunks` more CHUNKs of one
// artifact from `offset` (docs/PROTOCOL.md, upload flow control). The body's
// one typed form: the scheduler encodes it, the worker decodes it, which is its
// one check (the codec leaves the body to it), and reads the decoded fields.
#pragma once

#include <cstdint>
#include <string>

#include "common/protocol.h"
#include "common/status.h"

namespace fleetcal::protocol {

struct CreditMessage {
  std::string job;
  int attempt = 0;
  std::string name;    // the artifact's
  int64_t offset = 0;  // the bytes the scheduler has of it
  int64_t chunks = 0;  // how many chunks may be in flight beyond `offset`

  // InvalidArgument naming the field when `m` is no well-formed CREDIT.
  static StatusOr<CreditMessage> Decode(const Message& m);
  Message Encode() const;
};

}  // namespace fleetcal::protocol
