// The wire codec of the job system (DESIGN.md, "Wire protocol"). A message is
// multipart: [identity] [protocol "fleetcal/1"] [type] [JSON body] [binary...].
// The identity frame exists only on the ROUTER side. Decoding is strict: every
// frame sequence that is not a well-formed message of a known type yields a
// Status, never an exception or a crash, because the scheduler must survive any
// peer (DESIGN.md: malformed messages are answered with ERROR). The body of a
// type with a message struct (HelloMessage, ...) is left to its receiver, whose
// decoding with that struct is the body's one check.
//
// The codec works on plain byte strings so that it is testable without sockets;
// SendMessage/RecvMessage adapt it to a ZeroMQ socket.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "common/status.h"

namespace zmq {
class socket_t;
}

namespace fleetcal::protocol {

inline constexpr const char* kProtocol = "fleetcal/1";

// Sizes. The JSON body is small by design (ids, metrics, progress); bytes
// travel in binary frames, and large artifacts in chunks of kChunkBytes so no
// single frame approaches the socket's MAXMSGSIZE.
inline constexpr size_t kMaxBodyBytes = 1 << 20;          // 1 MiB of JSON
inline constexpr size_t kMaxFrameBytes = 4 << 20;         // any binary frame
inline constexpr size_t kMaxFrames = 64;                  // binary frames per message
inline constexpr size_t kMaxInlineArtifactBytes = 256 << 10;  // larger ones are chunked
inline constexpr size_t kChunkBytes = 256 << 10;
// A PULL reply's slice. Smaller than an upload chunk: what a client that asks
// and never reads can make the scheduler hold is the high-water mark (1,000
// messages) times this, ~64 MiB, where an upload's chunks are paced by credit.
inline constexpr size_t kPullChunkBytes = 64 << 10;
inline constexpr int64_t kMaxSocketMessageBytes = 8 << 20;  // ZMQ_MAXMSGSIZE

// Message types. Worker -> scheduler: HELLO, HEARTBEAT, RESULT, CHUNK, LOG, BYE.
// Scheduler -> worker: WELCOME, ASSIGN, CANCEL, ACK, CREDIT, HEARTBEAT.
// Client <-> scheduler: SUBMIT, STATUS, PULL, CANCEL, RETRY, LOGS, PROMOTE,
// ADAPTERS, answered by the same type or ERROR.
enum class Type {
  kHello,
  kWelcome,
  kHeartbeat,
  kAssign,
  kCancel,
  kResult,
  kAck,
  kCredit,
  kChunk,
  kLog,
  kBye,
  kSubmit,
  kStatus,
  kPull,
  kRetry,
  kLogs,
  kPromote,
  kAdapters,
  kError,
};
const char* TypeName(Type type);
StatusOr<Type> ParseType(const std::string& name);

struct Message {
  std::string identity;  // ROUTER side only: the peer's routing id
  Type type = Type::kError;
  nlohmann::json body = nlohmann::json::object();
  std::vector<std::string> frames;  // binary frames after the body
};

// Which direction a message travels; it decides which schema applies to types
// that exist both ways (CANCEL from a client names a run or job; HEARTBEAT from
// the scheduler is an empty echo).
enum class Direction { kToScheduler, kFromScheduler };

// Checks that `message` is a type `direction` carries, within the size limits,
// and for a type without a message struct its body and binary frame count
// against the type's schema.
Status Validate(const Message& message, Direction direction);

// frames: what arrived on the socket. with_identity: the first frame is the
// routing id (ROUTER side). Validates protocol version, sizes, JSON and schema.
StatusOr<Message> Decode(const std::vector<std::string>& frames, bool with_identity,
                         Direction direction);
// The inverse; with_identity puts message.identity first.
std::vector<std::string> Encode(const Message& message, bool with_identity);

Message Make(Type type, nlohmann::json body = nlohmann::json::object(),
             std::vector<std::string> frames = {});

// --- sockets -----------------------------------------------------------------
// Sends every frame; Unavailable when the peer cannot be routed (ROUTER_MANDATORY)
// or the socket would block beyond its high-water mark (non-blocking send).
Status SendMessage(zmq::socket_t& socket, const Message& message, bool with_identity);
// Receives one whole multipart message without blocking (call after a poll).
// Returns NotFound when nothing is waiting; a decode failure carries the peer's
// identity in `identity_out` (when with_identity) so the caller can reply ERROR.
// `user_id_out` (may be null) receives the ZAP user id of the peer (libzmq's
// "User-Id" message property; empty without CURVE or when none was given).
StatusOr<Message> RecvMessage(zmq::socket_t& socket, bool with_identity, Direction direction,
                              std::string* identity_out = nullptr,
                              std::string* user_id_out = nullptr);

}  // namespace fleetcal::protocol
