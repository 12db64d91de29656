#include "common/log_message.h"

#include "common/protocol_fields.h"

namespace fleetcal::protocol {

StatusOr<LogMessage> LogMessage::Decode(const Message& m) {
  const std::string where = TypeName(Type::kLog);
  RETURN_IF_ERROR(fields::ExpectMessage(m, Type::kLog));
  using fields::Kind;
  const fields::Fields f(m.body, where);
  RETURN_IF_ERROR(fields::ExpectFrames(m, 0, 0, where));
  RETURN_IF_ERROR(f.Need("job", Kind::kString));
  RETURN_IF_ERROR(f.Need("attempt", Kind::kInt));
  RETURN_IF_ERROR(f.Strings("lines", true));
  LogMessage l;
  l.job = m.body["job"].get<std::string>();
  l.attempt = m.body["attempt"].get<int>();
  l.lines = m.body["lines"].get<std::vector<std::string>>();
  return l;
}

Message LogMessage::Encode() const {
  return Make(Type::kLog, {{"job", job}, {"attempt", attempt}, {"lines", lines}});
}

}  // namespace fleetcal::protocol
