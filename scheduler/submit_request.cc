#include "scheduler/submit_request.h"

#include "common/ids.h"

namespace fleetcal::scheduler {

using nlohmann::json;
using protocol::Type;

namespace {

// Sends one SUBMIT message, again while no answer comes (up to `attempts`
// sends): only silence is worth a resend; an answer (even an error) is final.
StatusOr<protocol::Message> SendWithResend(Client& client, const protocol::Message& request,
                                           int attempts) {
  for (int i = 1;; ++i) {
    auto reply = client.Request(request);
    if (reply.ok() || reply.status().code() != StatusCode::kUnavailable || i >= attempts) {
      return reply;
    }
  }
}

// Sends the parts in order. A reply naming another part than the one sent
// is a late answer to an earlier resend and is asked again.
StatusOr<protocol::Message> SendParts(Client& client, const std::vector<json>& parts,
                                      int attempts) {
  StatusOr<protocol::Message> reply = Internal("submit: no parts");
  for (size_t i = 0; i < parts.size(); ++i) {
    const protocol::Message request = protocol::Make(Type::kSubmit, parts[i]);
    const int64_t expected = i + 1 < parts.size() ? static_cast<int64_t>(i) : -1;
    for (int tries = 0; tries < 3; ++tries) {
      reply = SendWithResend(client, request, attempts);
      if (!reply.ok() || reply->body.value("part", int64_t{-1}) == expected) break;
    }
    if (!reply.ok()) return reply;
    // The run was queued by an earlier send of this request.
    if (reply->body.value("repeated", false)) return reply;
  }
  return reply;
}

}  // namespace

std::vector<json> SplitSubmit(json body, size_t max_bytes) {
  json segments = std::move(body["segments"]);
  body.erase("segments");
  const size_t header = body.dump().size();
  std::vector<json> parts;
  json current = json::array();
  size_t size = header;
  for (auto& s : segments) {
    const size_t bytes = s.dump().size() + 1;
    if (!current.empty() && size + bytes > max_bytes) {
      parts.push_back(std::move(current));
      current = json::array();
      size = header;
    }
    size += bytes;
    current.push_back(std::move(s));
  }
  parts.push_back(std::move(current));
  std::vector<json> bodies;
  if (parts.size() == 1) {
    body["segments"] = std::move(parts[0]);
    bodies.push_back(std::move(body));
    return bodies;
  }
  int64_t first = 0;
  for (size_t i = 0; i < parts.size(); ++i) {
    json b = i == 0 ? body : json{{"idempotency_key", body["idempotency_key"]}};
    b["part"] = i;
    b["parts"] = parts.size();
    b["first"] = first;
    first += static_cast<int64_t>(parts[i].size());
    b["segments"] = std::move(parts[i]);
    bodies.push_back(std::move(b));
  }
  return bodies;
}

StatusOr<protocol::Message> SendSubmit(Client& client, json body, int attempts, size_t part_bytes) {
  if (!body.contains("idempotency_key")) body["idempotency_key"] = RandomHex(16);
  const std::vector<json> parts = SplitSubmit(std::move(body), part_bytes);
  auto reply = SendParts(client, parts, attempts);
  // A scheduler that restarted mid-upload lost the parts it held: once more from part 0.
  if (parts.size() > 1 && !reply.ok() && reply.status().code() == StatusCode::kNotFound) {
    reply = SendParts(client, parts, attempts);
  }
  return reply;
}

}  // namespace fleetcal::scheduler
