// ASSIGN (scheduler -> worker): run this attempt of a job in a slot
// (docs/PROTOCOL.md). The body's one typed form: the scheduler encodes it, the
// worker decodes it, which is its one check (the codec leaves the body to it),
// and reads the decoded fields.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "common/protocol.h"
#include "common/status.h"

namespace fleetcal::protocol {

struct AssignMessage {
  std::string job;
  int attempt = 0;
  std::string kind;                 // the handler that runs it ("calibrate", ...)
  std::vector<std::string> scenes;
  // Grows across all assignments of one scheduler process; a worker's HELLO
  // reports the highest it received (JobTable::Hello). 0: absent.
  int64_t seq = 0;
  nlohmann::json spec = nlohmann::json::object();  // run, segments, config, inputs

  // InvalidArgument naming the field when `m` is no well-formed ASSIGN.
  static StatusOr<AssignMessage> Decode(const Message& m);
  Message Encode() const;
};

}  // namespace fleetcal::protocol
