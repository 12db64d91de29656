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

// Each bad body is refused by the codec and by T::Decode with one message,
// which contains `error`.
template <typename T>
void ExpectRefusedNamingTheField(const char* type, const std::string& body, const std::string& error,
                                 std::vector<std::string> frames = {},
                                 Direction direction = Direction::kToScheduler) {
  std::vector<std::string> wire = {kProtocol, type, body};
  for (const auto& f : frames) wire.push_back(f);
  auto codec = Decode(wire, false, direction);
  ASSERT_FALSE(codec.ok()) << body;
  EXPECT_NE(codec.status().message().find(error), std::string::npos) << codec.status();
  Message m;
  m.type = *ParseType(type);
  m.body = nlohmann::json::parse(body);
  m.frames = std::move(frames);
  auto decoded = T::Decode(m);
  ASSERT_FALSE(decoded.ok()) << body;
  EXPECT_EQ(decoded.status().message(), codec.status().message());
}

}  // namespace fleetcal::protocol
