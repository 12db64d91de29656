// Sending a SUBMIT: with an idempotency key, resent while no answer comes,
// and in parts when its segment list is too large for one message
// (docs/PROTOCOL.md, "SUBMIT in parts").
#pragma once

#include <nlohmann/json.hpp>

#include "common/protocol.h"
#include "common/status.h"
#include "scheduler/client.h"

namespace fleetcal::scheduler {

// The JSON of one SUBMIT part at most (about), well under the body limit.
constexpr size_t kSubmitPartBytes = protocol::kMaxBodyBytes / 4 * 3;

// Sends a SUBMIT body and returns the reply. The body gets an idempotency key
// (random, unless it has one), so the request can be resent when its reply is
// slow or lost: up to `attempts` sends in all, and the scheduler answers a
// repeat with the same run, queuing nothing. A segment list over
// `part_bytes` of JSON goes in parts; the reply is then the last part's, the
// run's.
StatusOr<protocol::Message> SendSubmit(Client& client, nlohmann::json body, int attempts = 2,
                                       size_t part_bytes = kSubmitPartBytes);

// The body's segments cut into parts of at most about `max_bytes` of JSON
// each (the body itself when they fit); part 0 carries the other fields.
std::vector<nlohmann::json> SplitSubmit(nlohmann::json body, size_t max_bytes);

}  // namespace fleetcal::scheduler
