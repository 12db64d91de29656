#include "common/assign_message.h"

#include "common/protocol_fields.h"

namespace fleetcal::protocol {

StatusOr<AssignMessage> AssignMessage::Decode(const Message& m) {
  const std::string where = TypeName(Type::kAssign);
  RETURN_IF_ERROR(fields::ExpectMessage(m, Type::kAssign));
  using fields::Kind;
  const fields::Fields f(m.body, where);
  RETURN_IF_ERROR(fields::ExpectFrames(m, 0, 0, where));
  RETURN_IF_ERROR(f.Need("job", Kind::kString));
  RETURN_IF_ERROR(f.Need("attempt", Kind::kInt));
  RETURN_IF_ERROR(f.Need("kind", Kind::kString));
  RETURN_IF_ERROR(f.Need("spec", Kind::kObject));
  RETURN_IF_ERROR(f.May("seq", Kind::kInt));
  RETURN_IF_ERROR(f.Strings("scenes", false));
  AssignMessage a;
  a.job = m.body["job"].get<std::string>();
  a.attempt = m.body["attempt"].get<int>();
  a.kind = m.body["kind"].get<std::string>();
  a.spec = m.body["spec"];
  a.seq = m.body.value("seq", int64_t{0});
  a.scenes = m.body.value("scenes", std::vector<std::string>{});
  return a;
}

Message AssignMessage::Encode() const {
  return Make(Type::kAssign,
              {{"job", job}, {"attempt", attempt}, {"kind", kind}, {"scenes", scenes}, {"seq", seq}, {"spec", spec}});
}

}  // namespace fleetcal::protocol
