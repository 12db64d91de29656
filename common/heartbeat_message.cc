#include "common/heartbeat_message.h"

#include "common/protocol_fields.h"

namespace fleetcal::protocol {

StatusOr<HeartbeatMessage> HeartbeatMessage::Decode(const Message& m) {
  const std::string where = TypeName(Type::kHeartbeat);
  RETURN_IF_ERROR(fields::ExpectMessage(m, Type::kHeartbeat));
  using fields::Kind;
  const nlohmann::json& b = m.body;
  const fields::Fields f(b, where);
  RETURN_IF_ERROR(fields::ExpectFrames(m, 0, 0, where));
  RETURN_IF_ERROR(f.May("draining", Kind::kBool));
  RETURN_IF_ERROR(f.May("beat", Kind::kInt));
  RETURN_IF_ERROR(f.NonNegative("beat"));
  HeartbeatMessage h;
  ASSIGN_OR_RETURN(h.running, DecodeRunning(b, where, true));
  h.draining = b.value("draining", false);
  if (b.contains("beat")) h.beat = b["beat"].get<int64_t>();
  return h;
}

Message HeartbeatMessage::Encode() const {
  nlohmann::json body = {{"running", EncodeRunning(running)}, {"draining", draining}};
  if (beat) body["beat"] = *beat;
  return Make(Type::kHeartbeat, std::move(body));
}

}  // namespace fleetcal::protocol
