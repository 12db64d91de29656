#include "common/protocol.h"

#include <array>
#include <utility>

#include <zmq.hpp>

#include "common/protocol_fields.h"

namespace fleetcal::protocol {
namespace {

using fields::EachObject;
using fields::ExpectFrames;
using fields::IsHex64;
using fields::Fields;
using fields::Kind;

using nlohmann::json;

constexpr std::array<std::pair<Type, const char*>, 19> kTypeNames = {{
    {Type::kHello, "HELLO"},     {Type::kWelcome, "WELCOME"}, {Type::kHeartbeat, "HEARTBEAT"},
    {Type::kAssign, "ASSIGN"},   {Type::kCancel, "CANCEL"},   {Type::kResult, "RESULT"},
    {Type::kAck, "ACK"},         {Type::kCredit, "CREDIT"},   {Type::kChunk, "CHUNK"},
    {Type::kLog, "LOG"},         {Type::kBye, "BYE"},         {Type::kSubmit, "SUBMIT"},
    {Type::kStatus, "STATUS"},   {Type::kPull, "PULL"},       {Type::kRetry, "RETRY"},
    {Type::kLogs, "LOGS"},       {Type::kPromote, "PROMOTE"}, {Type::kAdapters, "ADAPTERS"},
    {Type::kError, "ERROR"},
}};

// PULL's alias, when given, is one the store keeps.
Status ValidateAliasName(const json& body, const std::string& where) {
  auto it = body.find("alias");
  if (it == body.end() || *it == "champion" || *it == "candidate") return Status::Ok();
  return InvalidArgument(where + ": field 'alias' must be \"champion\" or \"candidate\"");
}

// PULL's base, when given, is a SHA-256 as the store keeps it ('' is the
// unknown base of adapters without lineage).
Status ValidateBaseSha(const json& body, const std::string& where) {
  auto it = body.find("base");
  if (it == body.end() || it->get<std::string>().empty() || IsHex64(it->get<std::string>())) {
    return Status::Ok();
  }
  return InvalidArgument(where + ": field 'base' must be 64 lower-case hex digits (a SHA-256)");
}

Status ValidateToScheduler(const Message& m, const std::string& where) {
  const json& b = m.body;
  Fields f(b, where);
  switch (m.type) {
    // A type with a message struct: the scheduler's handler decodes the body
    // (HelloMessage::Decode, ...), which is its validation, once.
    case Type::kHello:
    case Type::kHeartbeat:
    case Type::kResult:
    case Type::kChunk:
    case Type::kLog:
    case Type::kError:
      return Status::Ok();
    case Type::kBye:
      return ExpectFrames(m, 0, 0, where);
    case Type::kSubmit:
      RETURN_IF_ERROR(ExpectFrames(m, 0, 0, where));
      RETURN_IF_ERROR(f.Need("segments", Kind::kArray));
      if (b["segments"].empty()) return InvalidArgument(where + ": no segments");
      // A request in parts: part < parts, and `first` (where this part's
      // segments start in the whole list) numbers the segments in errors.
      RETURN_IF_ERROR(f.May("parts", Kind::kInt));
      if (b.contains("parts")) {
        RETURN_IF_ERROR(f.Need("part", Kind::kInt));
        RETURN_IF_ERROR(f.Need("first", Kind::kInt));
        if (b["parts"].get<int64_t>() < 1) return InvalidArgument(where + ": parts must be at least 1");
        if (b["part"].get<int64_t>() < 0 || b["part"].get<int64_t>() >= b["parts"].get<int64_t>()) {
          return InvalidArgument(where + ": part must be in [0, parts)");
        }
        if (b["first"].get<int64_t>() < 0) return InvalidArgument(where + ": first must be >= 0");
      } else if (b.contains("part") || b.contains("first")) {
        return InvalidArgument(where + ": part and first need parts");
      }
      RETURN_IF_ERROR(EachObject(b, "segments", where,
                                 [](const Fields& g, const json&, const std::string&) {
        RETURN_IF_ERROR(g.Need("scene", Kind::kString));
        return g.Need("path", Kind::kString);
      }, b.contains("first") ? b["first"].get<int64_t>() : 0));
      RETURN_IF_ERROR(f.May("tag", Kind::kString));
      RETURN_IF_ERROR(f.May("priority", Kind::kInt));
      RETURN_IF_ERROR(f.May("config", Kind::kObject));
      RETURN_IF_ERROR(f.May("group_size", Kind::kInt));
      if (b.contains("group_size") && b["group_size"].get<int64_t>() < 1) {
        return InvalidArgument(where + ": group_size must be at least 1");
      }
      RETURN_IF_ERROR(f.May("max_attempts", Kind::kInt));
      if (b.contains("max_attempts") && b["max_attempts"].get<int64_t>() < 1) {
        return InvalidArgument(where + ": max_attempts must be at least 1");
      }
      RETURN_IF_ERROR(f.May("kinds", Kind::kObject));
      if (b.contains("kinds")) {
        Fields k(b["kinds"], where + ".kinds");
        RETURN_IF_ERROR(k.May("calibrate", Kind::kString));
        RETURN_IF_ERROR(k.May("evaluate", Kind::kString));
      }
      return Status::Ok();
    case Type::kStatus:
      RETURN_IF_ERROR(ExpectFrames(m, 0, 0, where));
      RETURN_IF_ERROR(f.May("run", Kind::kString));
      RETURN_IF_ERROR(f.May("tag", Kind::kString));       // run list: only runs with this tag
      RETURN_IF_ERROR(f.May("metrics", Kind::kBool));     // with a run: its metrics too
      // With a run: one page of its jobs (the scheduler checks state names).
      RETURN_IF_ERROR(f.May("jobs_limit", Kind::kInt));
      RETURN_IF_ERROR(f.NonNegative("jobs_limit"));
      RETURN_IF_ERROR(f.May("jobs_offset", Kind::kInt));
      RETURN_IF_ERROR(f.NonNegative("jobs_offset"));
      RETURN_IF_ERROR(f.Strings("states", false));
      RETURN_IF_ERROR(f.May("scene", Kind::kString));
      return f.May("limit", Kind::kInt);
    case Type::kPull:
      RETURN_IF_ERROR(ExpectFrames(m, 0, 0, where));
      RETURN_IF_ERROR(f.May("scene", Kind::kString));
      RETURN_IF_ERROR(f.May("job", Kind::kString));
      RETURN_IF_ERROR(f.May("artifact", Kind::kInt));
      RETURN_IF_ERROR(f.May("run", Kind::kString));
      RETURN_IF_ERROR(f.May("alias", Kind::kString));  // with scene: champion (default) or candidate
      RETURN_IF_ERROR(f.May("base", Kind::kString));   // with scene: the base model's SHA-256
      RETURN_IF_ERROR(ValidateAliasName(b, where));
      RETURN_IF_ERROR(ValidateBaseSha(b, where));
      RETURN_IF_ERROR(f.May("offset", Kind::kInt));
      RETURN_IF_ERROR(f.NonNegative("offset"));
      if (!b.contains("scene") && !b.contains("artifact") && !b.contains("job")) {
        return InvalidArgument(where + ": needs 'scene', 'job' or 'artifact'");
      }
      return Status::Ok();
    case Type::kPromote:
      RETURN_IF_ERROR(ExpectFrames(m, 0, 0, where));
      RETURN_IF_ERROR(f.Need("promotions", Kind::kArray));
      if (b["promotions"].empty()) return InvalidArgument(where + ": 'promotions' is empty");
      RETURN_IF_ERROR(f.May("by", Kind::kString));
      return EachObject(b, "promotions", where,
                        [](const Fields& g, const json& e, const std::string& w) -> Status {
        RETURN_IF_ERROR(g.Need("scene", Kind::kString));
        RETURN_IF_ERROR(g.May("artifact", Kind::kInt));
        RETURN_IF_ERROR(g.May("run", Kind::kString));
        if (e.contains("artifact") == e.contains("run")) {
          return InvalidArgument(w + ": needs exactly one of 'artifact' and 'run'");
        }
        return Status::Ok();
      });
    case Type::kAdapters:
      RETURN_IF_ERROR(ExpectFrames(m, 0, 0, where));
      return f.Need("scene", Kind::kString);
    case Type::kCancel:
    case Type::kRetry:
      RETURN_IF_ERROR(ExpectFrames(m, 0, 0, where));
      return f.Need("id", Kind::kString);
    case Type::kLogs:
      RETURN_IF_ERROR(ExpectFrames(m, 0, 0, where));
      RETURN_IF_ERROR(f.Need("job", Kind::kString));
      RETURN_IF_ERROR(f.May("attempt", Kind::kInt));
      return f.May("after", Kind::kInt);
    default:
      return InvalidArgument(where + ": " + TypeName(m.type) +
                             " is not a message the scheduler accepts");
  }
}

Status ValidateFromScheduler(const Message& m, const std::string& where) {
  const json& b = m.body;
  Fields f(b, where);
  switch (m.type) {
    // A type with a message struct: its receiver decodes the body
    // (AssignMessage::Decode, ...), which is its validation, once.
    case Type::kWelcome:
    case Type::kAssign:
    case Type::kAck:
    case Type::kCredit:
    case Type::kError:
      return Status::Ok();
    case Type::kHeartbeat:
    case Type::kSubmit:
    case Type::kStatus:
    case Type::kRetry:
    case Type::kLogs:
    case Type::kPromote:
    case Type::kAdapters:
      return ExpectFrames(m, 0, 0, where);
    case Type::kPull:
      return ExpectFrames(m, 0, 1, where);
    case Type::kCancel:
      // Two forms: to a worker, which decodes its own (WorkerCancelMessage),
      // and the client's reply {id, cancelled}, checked here.
      RETURN_IF_ERROR(ExpectFrames(m, 0, 0, where));
      RETURN_IF_ERROR(f.May("id", Kind::kString));
      return f.May("cancelled", Kind::kInt);
    default:
      return InvalidArgument(where + ": " + TypeName(m.type) +
                             " is not a message the scheduler sends");
  }
}

}  // namespace

const char* TypeName(Type type) {
  for (const auto& [t, n] : kTypeNames) {
    if (t == type) return n;
  }
  return "UNKNOWN";
}

StatusOr<Type> ParseType(const std::string& name) {
  for (const auto& [t, n] : kTypeNames) {
    if (name == n) return t;
  }
  std::string shown = name.size() > 32 ? name.substr(0, 32) + "..." : name;
  return InvalidArgument("unknown message type '" + shown + "'");
}

Status Validate(const Message& message, Direction direction) {
  std::string where = TypeName(message.type);
  if (!message.body.is_object()) return InvalidArgument(where + ": body must be a JSON object");
  if (message.frames.size() > kMaxFrames) return InvalidArgument(where + ": too many frames");
  for (const auto& fr : message.frames) {
    if (fr.size() > kMaxFrameBytes) return InvalidArgument(where + ": binary frame too large");
  }
  return direction == Direction::kToScheduler ? ValidateToScheduler(message, where)
                                              : ValidateFromScheduler(message, where);
}

StatusOr<Message> Decode(const std::vector<std::string>& frames, bool with_identity,
                         Direction direction) {
  size_t i = 0;
  Message m;
  if (with_identity) {
    if (frames.empty() || frames[0].empty()) return InvalidArgument("message without identity");
    m.identity = frames[0];
    i = 1;
  }
  if (frames.size() < i + 3) {
    return InvalidArgument("message has " + std::to_string(frames.size() - i) +
                           " frames; needs protocol, type and body");
  }
  if (frames[i] != kProtocol) {
    std::string shown = frames[i].size() > 32 ? frames[i].substr(0, 32) + "..." : frames[i];
    return InvalidArgument("wrong protocol version '" + shown + "', this build speaks " +
                           kProtocol);
  }
  ASSIGN_OR_RETURN(m.type, ParseType(frames[i + 1]));
  const std::string& body = frames[i + 2];
  if (body.size() > kMaxBodyBytes) {
    return InvalidArgument(std::string(TypeName(m.type)) + ": JSON body over " +
                           std::to_string(kMaxBodyBytes) + " bytes");
  }
  if (frames.size() - (i + 3) > kMaxFrames) {
    return InvalidArgument(std::string(TypeName(m.type)) + ": too many binary frames");
  }
  // Parse without exceptions: a malformed body yields a discarded value.
  m.body = nlohmann::json::parse(body, nullptr, /*allow_exceptions=*/false);
  if (m.body.is_discarded()) {
    return InvalidArgument(std::string(TypeName(m.type)) + ": body is not valid JSON");
  }
  m.frames.assign(frames.begin() + static_cast<std::ptrdiff_t>(i + 3), frames.end());
  RETURN_IF_ERROR(Validate(m, direction));
  return m;
}

std::vector<std::string> Encode(const Message& message, bool with_identity) {
  std::vector<std::string> out;
  out.reserve(message.frames.size() + 4);
  if (with_identity) out.push_back(message.identity);
  out.emplace_back(kProtocol);
  out.emplace_back(TypeName(message.type));
  // Invalid UTF-8 in strings is replaced rather than thrown about.
  out.push_back(message.body.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace));
  for (const auto& f : message.frames) out.push_back(f);
  return out;
}

Message Make(Type type, nlohmann::json body, std::vector<std::string> frames) {
  Message m;
  m.type = type;
  m.body = std::move(body);
  m.frames = std::move(frames);
  return m;
}

Status SendMessage(zmq::socket_t& socket, const Message& message, bool with_identity) {
  std::vector<std::string> frames = Encode(message, with_identity);
  try {
    for (size_t i = 0; i < frames.size(); ++i) {
      zmq::send_flags flags = zmq::send_flags::dontwait;
      if (i + 1 < frames.size()) flags = flags | zmq::send_flags::sndmore;
      auto sent = socket.send(zmq::buffer(frames[i]), flags);
      if (!sent) {
        // Only the first frame can fail with EAGAIN; later frames of a started
        // message are queued atomically by libzmq.
        return Unavailable(std::string("send ") + TypeName(message.type) +
                           ": peer queue full (high-water mark)");
      }
    }
  } catch (const zmq::error_t& e) {
    return Unavailable(std::string("send ") + TypeName(message.type) + ": " + e.what());
  }
  return Status::Ok();
}

StatusOr<Message> RecvMessage(zmq::socket_t& socket, bool with_identity, Direction direction,
                              std::string* identity_out, std::string* user_id_out) {
  std::vector<std::string> frames;
  if (user_id_out) user_id_out->clear();
  try {
    while (true) {
      zmq::message_t part;
      auto got = socket.recv(part, frames.empty() ? zmq::recv_flags::dontwait
                                                  : zmq::recv_flags::none);
      if (!got) {
        if (frames.empty()) return NotFound("no message waiting");
        return Unavailable("message ended early");
      }
      // Keep reading to the end of an oversized message so the next one starts
      // at a frame boundary, but do not keep its bytes.
      if (frames.size() <= kMaxFrames + 4) frames.emplace_back(part.data<char>(), part.size());
      // The ROUTER makes the identity frame itself, without the peer's
      // metadata: take the property from the first frame that has it.
      if (user_id_out && user_id_out->empty()) {
        const char* user = zmq_msg_gets(part.handle(), "User-Id");
        if (user) *user_id_out = user;
      }
      if (!part.more()) break;
    }
  } catch (const zmq::error_t& e) {
    return Unavailable(std::string("recv: ") + e.what());
  }
  if (identity_out && with_identity && !frames.empty()) *identity_out = frames[0];
  return Decode(frames, with_identity, direction);
}

}  // namespace fleetcal::protocol
