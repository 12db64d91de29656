#include "common/worker_cancel_message.h"

#include "common/protocol_fields.h"

namespace fleetcal::protocol {

StatusOr<WorkerCancelMessage> WorkerCancelMessage::Decode(const Message& m) {
  const std::string where = TypeName(Type::kCancel);
  RETURN_IF_ERROR(fields::ExpectMessage(m, Type::kCancel));
  using fields::Kind;
  const fields::Fields f(m.body, where);
  RETURN_IF_ERROR(fields::ExpectFrames(m, 0, 0, where));
  RETURN_IF_ERROR(f.Need("job", Kind::kString));
  RETURN_IF_ERROR(f.May("attempt", Kind::kInt));
  WorkerCancelMessage c;
  c.job = m.body["job"].get<std::string>();
  if (m.body.contains("attempt")) c.attempt = m.body["attempt"].get<int>();
  return c;
}

Message WorkerCancelMessage::Encode() const {
  nlohmann::json body = {{"job", job}};
  if (attempt) body["attempt"] = *attempt;
  return Make(Type::kCancel, std::move(body));
}

}  // namespace fleetcal::protocol
