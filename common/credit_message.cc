#include "common/credit_message.h"

#include "common/protocol_fields.h"

namespace fleetcal::protocol {

StatusOr<CreditMessage> CreditMessage::Decode(const Message& m) {
  const std::string where = TypeName(Type::kCredit);
  RETURN_IF_ERROR(fields::ExpectMessage(m, Type::kCredit));
  using fields::Kind;
  const fields::Fields f(m.body, where);
  RETURN_IF_ERROR(fields::ExpectFrames(m, 0, 0, where));
  RETURN_IF_ERROR(f.Need("job", Kind::kString));
  RETURN_IF_ERROR(f.Need("attempt", Kind::kInt));
  RETURN_IF_ERROR(f.Need("name", Kind::kString));
  RETURN_IF_ERROR(f.Need("offset", Kind::kInt));
  RETURN_IF_ERROR(f.NonNegative("offset"));
  RETURN_IF_ERROR(f.Need("chunks", Kind::kInt));
  RETURN_IF_ERROR(f.NonNegative("chunks"));
  return CreditMessage{m.body["job"].get<std::string>(), m.body["attempt"].get<int>(),
                       m.body["name"].get<std::string>(), m.body["offset"].get<int64_t>(),
                       m.body["chunks"].get<int64_t>()};
}

Message CreditMessage::Encode() const {
  return Make(Type::kCredit,
              {{"job", job}, {"attempt", attempt}, {"name", name}, {"offset", offset}, {"chunks", chunks}});
}

}  // namespace fleetcal::protocol
