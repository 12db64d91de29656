#include "common/ack_message.h"

#include "common/protocol_fields.h"

namespace fleetcal::protocol {

StatusOr<AckMessage> AckMessage::Decode(const Message& m) {
  const std::string where = TypeName(Type::kAck);
  RETURN_IF_ERROR(fields::ExpectMessage(m, Type::kAck));
  using fields::Kind;
  const fields::Fields f(m.body, where);
  RETURN_IF_ERROR(fields::ExpectFrames(m, 0, 0, where));
  RETURN_IF_ERROR(f.Need("job", Kind::kString));
  RETURN_IF_ERROR(f.Need("attempt", Kind::kInt));
  return AckMessage{m.body["job"].get<std::string>(), m.body["attempt"].get<int>()};
}

Message AckMessage::Encode() const { return Make(Type::kAck, {{"job", job}, {"attempt", attempt}}); }

}  // namespace fleetcal::protocol
