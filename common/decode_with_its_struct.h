// Decodes a message's body with its type's struct, as its receiver does, for
// the checks that feed the codec arbitrary frames (the fuzz target, the random
// frames test): the codec leaves these bodies to their receivers, so their
// decoding is where a malformed one must give a Status and never throw.
#pragma once

#include "common/ack_message.h"
#include "common/assign_message.h"
#include "common/chunk_message.h"
#include "common/credit_message.h"
#include "common/error_message.h"
#include "common/heartbeat_message.h"
#include "common/hello_message.h"
#include "common/log_message.h"
#include "common/protocol.h"
#include "common/result_message.h"
#include "common/welcome_message.h"
#include "common/worker_cancel_message.h"

namespace fleetcal::protocol {

// Ok for a type without a struct (the codec checked its body already).
inline Status DecodeWithItsStruct(const Message& m, Direction direction) {
  const bool to_scheduler = direction == Direction::kToScheduler;
  switch (m.type) {
    case Type::kHello: return HelloMessage::Decode(m).status();
    case Type::kHeartbeat: return to_scheduler ? HeartbeatMessage::Decode(m).status() : Status::Ok();
    case Type::kResult: return ResultMessage::Decode(m).status();
    case Type::kChunk: return ChunkMessage::Decode(m).status();
    case Type::kLog: return LogMessage::Decode(m).status();
    case Type::kWelcome: return WelcomeMessage::Decode(m).status();
    case Type::kAssign: return AssignMessage::Decode(m).status();
    case Type::kCancel: return to_scheduler ? Status::Ok() : WorkerCancelMessage::Decode(m).status();
    case Type::kAck: return AckMessage::Decode(m).status();
    case Type::kCredit: return CreditMessage::Decode(m).status();
    case Type::kError: return ErrorMessage::Decode(m).status();
    default: return Status::Ok();
  }
}

}  // namespace fleetcal::protocol
