#include "common/hello_message.h"

#include "common/protocol_fields.h"

namespace fleetcal::protocol {

StatusOr<HelloMessage> HelloMessage::Decode(const Message& m) {
  const std::string where = TypeName(Type::kHello);
  RETURN_IF_ERROR(fields::ExpectMessage(m, Type::kHello));
  using fields::Kind;
  const nlohmann::json& b = m.body;
  const fields::Fields f(b, where);
  RETURN_IF_ERROR(fields::ExpectFrames(m, 0, 0, where));
  RETURN_IF_ERROR(f.Need("worker", Kind::kString));
  RETURN_IF_ERROR(f.Need("slots", Kind::kInt));
  RETURN_IF_ERROR(f.NonNegative("slots"));
  if (b["slots"].get<int64_t>() > 1024) return InvalidArgument(where + ": slots > 1024");
  RETURN_IF_ERROR(f.May("prefetch", Kind::kInt));
  if (b.contains("prefetch")) {
    RETURN_IF_ERROR(f.NonNegative("prefetch"));
    if (b["prefetch"].get<int64_t>() > 64) return InvalidArgument(where + ": prefetch > 64");
  }
  RETURN_IF_ERROR(f.May("host", Kind::kString));
  RETURN_IF_ERROR(f.May("device", Kind::kString));
  RETURN_IF_ERROR(f.May("gpu_mem_mb", Kind::kNumber));
  RETURN_IF_ERROR(f.May("build", Kind::kString));
  RETURN_IF_ERROR(f.May("draining", Kind::kBool));
  RETURN_IF_ERROR(f.May("assigned_seq", Kind::kInt));
  RETURN_IF_ERROR(f.NonNegative("assigned_seq"));
  RETURN_IF_ERROR(f.Strings("kinds", false));
  HelloMessage h;
  ASSIGN_OR_RETURN(h.running, DecodeRunning(b, where, false));
  h.worker = b["worker"].get<std::string>();
  h.slots = b["slots"].get<int>();
  h.prefetch = b.value("prefetch", 0);
  h.host = b.value("host", "");
  h.device = b.value("device", "");
  h.gpu_mem_mb = b.value("gpu_mem_mb", 0.0);
  h.build = b.value("build", "");
  if (b.contains("kinds")) h.kinds = b["kinds"].get<std::vector<std::string>>();
  h.draining = b.value("draining", false);
  h.assigned_seq = b.value("assigned_seq", int64_t{-1});
  return h;
}

Message HelloMessage::Encode() const {
  nlohmann::json body = {{"worker", worker}, {"slots", slots},       {"prefetch", prefetch},
                         {"host", host},     {"device", device},     {"gpu_mem_mb", gpu_mem_mb},
                         {"build", build},   {"draining", draining}, {"running", EncodeRunning(running)}};
  if (kinds) body["kinds"] = *kinds;
  if (assigned_seq >= 0) body["assigned_seq"] = assigned_seq;
  return Make(Type::kHello, std::move(body));
}

}  // namespace fleetcal::protocol
