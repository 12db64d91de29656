// The message structs of the scheduler's control replies (WELCOME, a worker's
// CANCEL, ERROR): each encodes what it decodes, and a bad body is refused with
// an error naming the field.
#include <gtest/gtest.h>

#include "common/error_message.h"
#include "common/message_test_support.h"
#include "common/protocol.h"
#include "common/welcome_message.h"
#include "common/worker_cancel_message.h"

namespace fleetcal::protocol {
namespace {

using nlohmann::json;

TEST(WelcomeMessageTest, EncodeThenDecodeGivesBackEveryFieldAndTheCodecAcceptsIt) {
  Message m = OverTheWire(WelcomeMessage{1500, 12000}.Encode(), Direction::kFromScheduler);
  auto back = WelcomeMessage::Decode(m);
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->heartbeat_ms, 1500);
  EXPECT_EQ(back->lease_ms, 12000);
  // Both are optional on the wire: absent reads as 0.
  auto minimal = WelcomeMessage::Decode(OverTheWire(Make(Type::kWelcome), Direction::kFromScheduler));
  ASSERT_TRUE(minimal.ok()) << minimal.status();
  EXPECT_EQ(minimal->heartbeat_ms, 0);
  EXPECT_EQ(minimal->lease_ms, 0);
}

TEST(WelcomeMessageTest, DecodingIsTheValidationAndNamesTheField) {
  const std::pair<const char*, const char*> bad[] = {
      {R"({"heartbeat_ms":"1000"})", "field 'heartbeat_ms' must be an integer"},
      {R"({"heartbeat_ms":1000,"lease_ms":1.5})", "field 'lease_ms' must be an integer"},
  };
  for (const auto& [body, error] : bad) {
    ExpectRefusedNamingTheField<WelcomeMessage>("WELCOME", body, error, {}, Direction::kFromScheduler);
  }
  ExpectRefusedNamingTheField<WelcomeMessage>("WELCOME", "{}", "unexpected number of binary frames (1)", {"x"},
                                              Direction::kFromScheduler);
}

TEST(WorkerCancelMessageTest, EncodeThenDecodeGivesBackEveryFieldAndTheCodecAcceptsIt) {
  Message stale = OverTheWire(WorkerCancelMessage{"j1", 3}.Encode(), Direction::kFromScheduler);
  EXPECT_EQ(stale.type, Type::kCancel);
  auto back = WorkerCancelMessage::Decode(stale);
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->job, "j1");
  EXPECT_EQ(back->attempt, std::optional<int>(3));
  // Without an attempt (a user cancel: every attempt) none is sent.
  Message every = OverTheWire(WorkerCancelMessage{"j2"}.Encode(), Direction::kFromScheduler);
  EXPECT_FALSE(every.body.contains("attempt"));
  auto all = WorkerCancelMessage::Decode(every);
  ASSERT_TRUE(all.ok()) << all.status();
  EXPECT_EQ(all->job, "j2");
  EXPECT_FALSE(all->attempt);
}

TEST(WorkerCancelMessageTest, DecodingIsTheValidationAndNamesTheField) {
  // The codec lets a CANCEL from the scheduler through in either of its
  // forms (to a worker, or a client's reply); the worker's decoding is what
  // refuses one that is not the worker's form.
  const std::pair<const char*, const char*> bad[] = {
      {R"({"attempt":1})", "CANCEL: missing field 'job'"},
      {R"({"id":"run-1","cancelled":2})", "CANCEL: missing field 'job'"},
      {R"({"job":7})", "CANCEL: field 'job' must be a string"},
      {R"({"job":"j","attempt":"2"})", "CANCEL: field 'attempt' must be an integer"},
  };
  for (const auto& [body, error] : bad) {
    ExpectRefusedNamingTheField<WorkerCancelMessage>("CANCEL", body, error, {}, Direction::kFromScheduler);
  }
  Message framed = Make(Type::kCancel, {{"job", "j"}}, {"x"});
  auto decoded = WorkerCancelMessage::Decode(framed);
  ASSERT_FALSE(decoded.ok());
  EXPECT_NE(decoded.status().message().find("unexpected number of binary frames (1)"), std::string::npos);
  EXPECT_FALSE(WorkerCancelMessage::Decode(Make(Type::kAck, {{"job", "j"}})).ok());
}

TEST(ErrorMessageTest, EncodeThenDecodeGivesBackEveryFieldAndTheCodecAcceptsIt) {
  for (auto direction : {Direction::kFromScheduler, Direction::kToScheduler}) {
    Message m = OverTheWire(ErrorMessage{"hello_required", "send HELLO", 41}.Encode(), direction);
    auto back = ErrorMessage::Decode(m);
    ASSERT_TRUE(back.ok()) << back.status();
    EXPECT_EQ(back->code, "hello_required");
    EXPECT_EQ(back->message, "send HELLO");
    EXPECT_EQ(back->beat, std::optional<int64_t>(41));
  }
  // Only hello_required carries a beat; absent, it is none (not 0, which a
  // worker would read as a beat from before its first HELLO).
  Message plain = OverTheWire(ErrorMessage{"not_found", "no run r"}.Encode(), Direction::kFromScheduler);
  EXPECT_FALSE(plain.body.contains("beat"));
  auto back = ErrorMessage::Decode(plain);
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->code, "not_found");
  EXPECT_EQ(back->message, "no run r");
  EXPECT_FALSE(back->beat);
}

TEST(ErrorMessageTest, DecodingIsTheValidationAndNamesTheField) {
  const std::pair<const char*, const char*> bad[] = {
      {R"({"message":"m"})", "missing field 'code'"},
      {R"({"code":1,"message":"m"})", "field 'code' must be a string"},
      {R"({"code":"c"})", "missing field 'message'"},
      {R"({"code":"c","message":["m"]})", "field 'message' must be a string"},
      {R"({"code":"hello_required","message":"m","beat":"3"})", "field 'beat' must be an integer"},
  };
  for (auto direction : {Direction::kFromScheduler, Direction::kToScheduler}) {
    for (const auto& [body, error] : bad) {
      ExpectRefusedNamingTheField<ErrorMessage>("ERROR", body, error, {}, direction);
    }
    ExpectRefusedNamingTheField<ErrorMessage>("ERROR", R"({"code":"c","message":"m"})",
                                              "unexpected number of binary frames (1)", {"x"}, direction);
  }
}

}  // namespace
}  // namespace fleetcal::protocol
