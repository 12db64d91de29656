#include "common/welcome_message.h"

#include "common/protocol_fields.h"

namespace fleetcal::protocol {

StatusOr<WelcomeMessage> WelcomeMessage::Decode(const Message& m) {
  const std::string where = TypeName(Type::kWelcome);
  RETURN_IF_ERROR(fields::ExpectMessage(m, Type::kWelcome));
  using fields::Kind;
  const fields::Fields f(m.body, where);
  RETURN_IF_ERROR(fields::ExpectFrames(m, 0, 0, where));
  RETURN_IF_ERROR(f.May("heartbeat_ms", Kind::kInt));
  RETURN_IF_ERROR(f.May("lease_ms", Kind::kInt));
  return WelcomeMessage{m.body.value("heartbeat_ms", int64_t{0}), m.body.value("lease_ms", int64_t{0})};
}

Message WelcomeMessage::Encode() const {
  return Make(Type::kWelcome, {{"heartbeat_ms", heartbeat_ms}, {"lease_ms", lease_ms}});
}

}  // namespace fleetcal::protocol
