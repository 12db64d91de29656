#include "common/chunk_message.h"

#include "common/protocol_fields.h"

namespace fleetcal::protocol {

StatusOr<ChunkMessage> ChunkMessage::Decode(const Message& m) {
  const std::string where = TypeName(Type::kChunk);
  RETURN_IF_ERROR(fields::ExpectMessage(m, Type::kChunk));
  using fields::Kind;
  const fields::Fields f(m.body, where);
  RETURN_IF_ERROR(fields::ExpectFrames(m, 1, 1, where));
  RETURN_IF_ERROR(f.Need("job", Kind::kString));
  RETURN_IF_ERROR(f.Need("attempt", Kind::kInt));
  RETURN_IF_ERROR(f.Need("name", Kind::kString));
  RETURN_IF_ERROR(f.Need("offset", Kind::kInt));
  RETURN_IF_ERROR(f.NonNegative("offset"));
  return ChunkMessage{m.body["job"].get<std::string>(), m.body["attempt"].get<int>(),
                      m.body["name"].get<std::string>(), m.body["offset"].get<int64_t>()};
}

Message ChunkMessage::Encode(std::string data) const {
  return Make(Type::kChunk, {{"job", job}, {"attempt", attempt}, {"name", name}, {"offset", offset}},
              {std::move(data)});
}

}  // namespace fleetcal::protocol
