// What the message struct tests share: a message through the codec as its
// receiver gets it, and the check that a bad body is refused naming the field.
#pragma once

#include <string>
#include <utility>
#include <vector>

#include <gtest/gtest.h>

#include "common/protocol.h"

namespace fleetcal::protocol {

// Through the wire and back, as its receiver gets it.
inline Message OverTheWire(const Message& m, Direction direction = Direction::kToScheduler) {
  auto wire = Decode(Encode(m, false), false, direction);
  EXPECT_TRUE(wire.ok()) << wire.status();
  return wire.ok() ? *wire : Message{};
}

// Each bad body passes the codec, which leaves it to its receiver, and is
// refused by the receiver's T::Decode with an InvalidArgument containing
// `error`.
template <typename T>
void ExpectRefusedNamingTheField(const char* type, const std::string& body, const std::string& error,
                                 std::vector<std::string> frames = {},
                                 Direction direction = Direction::kToScheduler) {
  std::vector<std::string> wire = {kProtocol, type, body};
  for (const auto& f : frames) wire.push_back(f);
  auto codec = Decode(wire, false, direction);
  ASSERT_TRUE(codec.ok()) << body << ": " << codec.status();
  auto decoded = T::Decode(*codec);
  ASSERT_FALSE(decoded.ok()) << body;
  EXPECT_EQ(decoded.status().code(), StatusCode::kInvalidArgument) << decoded.status();
  EXPECT_NE(decoded.status().message().find(error), std::string::npos) << decoded.status();
}

}  // namespace fleetcal::protocol
