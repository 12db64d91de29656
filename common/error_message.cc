#include "common/error_message.h"

#include "common/protocol_fields.h"

namespace fleetcal::protocol {

StatusOr<ErrorMessage> ErrorMessage::Decode(const Message& m) {
  const std::string where = TypeName(Type::kError);
  RETURN_IF_ERROR(fields::ExpectMessage(m, Type::kError));
  using fields::Kind;
  const fields::Fields f(m.body, where);
  RETURN_IF_ERROR(fields::ExpectFrames(m, 0, 0, where));
  RETURN_IF_ERROR(f.Need("code", Kind::kString));
  RETURN_IF_ERROR(f.May("beat", Kind::kInt));
  RETURN_IF_ERROR(f.Need("message", Kind::kString));
  ErrorMessage e;
  e.code = m.body["code"].get<std::string>();
  e.message = m.body["message"].get<std::string>();
  if (m.body.contains("beat")) e.beat = m.body["beat"].get<int64_t>();
  return e;
}

Message ErrorMessage::Encode() const {
  nlohmann::json body = {{"code", code}, {"message", message}};
  if (beat) body["beat"] = *beat;
  return Make(Type::kError, std::move(body));
}

}  // namespace fleetcal::protocol
