#include "common/protocol.h"

#include <random>

#include <gtest/gtest.h>

#include "common/assign_message.h"
#include "common/decode_with_its_struct.h"
#include "common/error_message.h"
#include "common/hello_message.h"
#include "common/result_message.h"

namespace fleetcal::protocol {
namespace {

using nlohmann::json;

std::vector<std::string> Frames(const std::string& type, const std::string& body,
                                std::vector<std::string> extra = {}) {
  std::vector<std::string> f = {"peer-1", kProtocol, type, body};
  for (auto& e : extra) f.push_back(e);
  return f;
}

std::string Sha(char c) { return std::string(64, c); }

json GoodResult() {
  return {{"job", "j1"}, {"attempt", 2}, {"ok", true},
          {"metrics", json::array({{{"name", "ate_m"}, {"value", 0.5}, {"scene", "s"}}})},
          {"artifacts", json::array({{{"name", "a.bin"}, {"kind", "adapter"},
                                      {"sha256", Sha('a')}, {"bytes", 3}}})}};
}

TEST(ProtocolTest, RoundTripsEveryFieldWithIdentity) {
  Message m = Make(Type::kResult, GoodResult(), {"xyz"});
  m.identity = "w-7";
  auto frames = Encode(m, true);
  ASSERT_EQ(frames.size(), 5u);
  EXPECT_EQ(frames[1], kProtocol);
  auto back = Decode(frames, true, Direction::kToScheduler);
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->identity, "w-7");
  EXPECT_EQ(back->type, Type::kResult);
  EXPECT_EQ(back->body, GoodResult());
  EXPECT_EQ(back->frames, std::vector<std::string>{"xyz"});
}

TEST(ProtocolTest, DealerSideHasNoIdentity) {
  Message m = Make(Type::kAck, {{"job", "j"}, {"attempt", 1}});
  auto frames = Encode(m, false);
  ASSERT_EQ(frames.size(), 3u);
  auto back = Decode(frames, false, Direction::kFromScheduler);
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->body["job"], "j");
}

TEST(ProtocolTest, MissingFramesAreErrors) {
  for (size_t n = 0; n < 4; ++n) {
    std::vector<std::string> f = Frames("HELLO", R"({"worker":"w","slots":1})");
    f.resize(n);
    auto r = Decode(f, true, Direction::kToScheduler);
    EXPECT_FALSE(r.ok()) << n;
  }
  EXPECT_FALSE(Decode({"", kProtocol, "BYE", "{}"}, true, Direction::kToScheduler).ok());
}

TEST(ProtocolTest, WrongProtocolVersionIsAnError) {
  auto f = Frames("BYE", "{}");
  f[1] = "fleetcal/2";
  auto r = Decode(f, true, Direction::kToScheduler);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("protocol"), std::string::npos);
}

TEST(ProtocolTest, UnknownTypeIsAnError) {
  EXPECT_FALSE(Decode(Frames("EXPLODE", "{}"), true, Direction::kToScheduler).ok());
  // A type the scheduler sends but never receives.
  EXPECT_FALSE(Decode(Frames("ASSIGN", R"({"job":"j","attempt":1,"kind":"k","spec":{}})"),
                      true, Direction::kToScheduler).ok());
}

TEST(ProtocolTest, BadJsonIsAnError) {
  for (const char* body : {"", "{", "not json", "[1,2]", "3", "null", "\"s\"", "{\"a\":}"}) {
    EXPECT_FALSE(Decode(Frames("BYE", body), true, Direction::kToScheduler).ok()) << body;
  }
}

TEST(ProtocolTest, WrongTypesAreErrors) {
  const char* bad[] = {
      R"({"worker":1,"slots":1})",
      R"({"worker":"w","slots":"1"})",
      R"({"worker":"w","slots":1.5})",
      R"({"worker":"w","slots":-1})",
      R"({"worker":"w","slots":100000})",
      R"({"worker":"w"})",
      R"({"worker":"w","slots":1,"running":{}})",
      R"({"worker":"w","slots":1,"running":[{"job":"j"}]})",
      R"({"worker":"w","slots":1,"running":[3]})",
      R"({"worker":"w","slots":1,"draining":"yes"})",
      R"({"worker":"w","slots":1,"gpu_mem_mb":"80G"})",
      R"({"worker":"w","slots":1,"build":7})",
  };
  // The codec leaves a HELLO's body to the scheduler's handler, whose
  // decoding refuses these.
  for (const char* body : bad) {
    auto m = Decode(Frames("HELLO", body), true, Direction::kToScheduler);
    ASSERT_TRUE(m.ok()) << body << ": " << m.status();
    EXPECT_FALSE(HelloMessage::Decode(*m).ok()) << body;
  }
  auto good = Decode(Frames("HELLO", R"({"worker":"w","slots":2,"device":"cpu"})"), true,
                     Direction::kToScheduler);
  ASSERT_TRUE(good.ok()) << good.status();
  EXPECT_TRUE(HelloMessage::Decode(*good).ok());
}

TEST(AssignMessageTest, EncodeThenDecodeGivesBackEveryFieldAndTheCodecAcceptsIt) {
  AssignMessage a{"j.calibrate.1", 2, "calibrate", {"s1", "s2"}, 41, {{"run", "r"}, {"segments", json::array()}}};
  Message m = a.Encode();
  EXPECT_EQ(m.type, Type::kAssign);
  auto wire = Decode(Encode(m, false), false, Direction::kFromScheduler);
  ASSERT_TRUE(wire.ok()) << wire.status();
  auto back = AssignMessage::Decode(*wire);
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->job, a.job);
  EXPECT_EQ(back->attempt, 2);
  EXPECT_EQ(back->kind, "calibrate");
  EXPECT_EQ(back->scenes, a.scenes);
  EXPECT_EQ(back->seq, 41);
  EXPECT_EQ(back->spec, a.spec);
}

TEST(AssignMessageTest, DecodingIsTheValidationAndNamesTheField) {
  // The codec lets a bad ASSIGN through to the worker, whose decoding
  // refuses it naming the field.
  const std::pair<const char*, const char*> bad[] = {
      {R"({"attempt":1,"kind":"k","spec":{}})", "missing field 'job'"},
      {R"({"job":"j","attempt":"1","kind":"k","spec":{}})", "field 'attempt' must be an integer"},
      {R"({"job":"j","attempt":1,"kind":"k","spec":[]})", "field 'spec' must be an object"},
      {R"({"job":"j","attempt":1,"kind":"k","spec":{},"scenes":[1]})", "field 'scenes' must hold only strings"},
      {R"({"job":"j","attempt":1,"kind":"k","spec":{},"seq":1.5})", "field 'seq' must be an integer"},
  };
  for (const auto& [body, error] : bad) {
    auto wire = Decode({kProtocol, "ASSIGN", body}, false, Direction::kFromScheduler);
    ASSERT_TRUE(wire.ok()) << body << ": " << wire.status();
    auto decoded = AssignMessage::Decode(*wire);
    ASSERT_FALSE(decoded.ok()) << body;
    EXPECT_NE(decoded.status().message().find(error), std::string::npos) << decoded.status();
  }
  // Absent seq and scenes read as 0 and none.
  Message m;
  m.type = Type::kAssign;
  m.body = json::parse(R"({"job":"j","attempt":1,"kind":"k","spec":{}})");
  auto minimal = AssignMessage::Decode(m);
  ASSERT_TRUE(minimal.ok()) << minimal.status();
  EXPECT_EQ(minimal->seq, 0);
  EXPECT_TRUE(minimal->scenes.empty());
}

// A RESULT through the codec and the scheduler's decoding of it.
Status ReceiveResult(const std::string& body, std::vector<std::string> frames = {}) {
  ASSIGN_OR_RETURN(Message m, Decode(Frames("RESULT", body, std::move(frames)), true,
                                     Direction::kToScheduler));
  return ResultMessage::Decode(m).status();
}

TEST(ProtocolTest, ResultFramesMustMatchArtifacts) {
  std::string body = GoodResult().dump();
  EXPECT_TRUE(ReceiveResult(body, {"abc"}).ok());
  EXPECT_FALSE(ReceiveResult(body).ok());
  EXPECT_FALSE(ReceiveResult(body, {"abc", "d"}).ok());
  EXPECT_FALSE(ReceiveResult(body, {"abcd"}).ok());
  json chunked = GoodResult();
  chunked["artifacts"][0]["inline"] = false;
  EXPECT_TRUE(ReceiveResult(chunked.dump()).ok());
  json bad_sha = GoodResult();
  bad_sha["artifacts"][0]["sha256"] = "XYZ";
  EXPECT_FALSE(ReceiveResult(bad_sha.dump(), {"abc"}).ok());
  json bad_name = GoodResult();
  bad_name["artifacts"][0]["name"] = "../../etc/passwd";
  EXPECT_FALSE(ReceiveResult(bad_name.dump(), {"abc"}).ok());
  json bad_metric = GoodResult();
  bad_metric["metrics"][0]["value"] = "high";
  EXPECT_FALSE(ReceiveResult(bad_metric.dump(), {"abc"}).ok());
}

TEST(ProtocolTest, OversizeIsAnError) {
  std::string big_body = "{\"pad\":\"" + std::string(kMaxBodyBytes, 'x') + "\"}";
  EXPECT_FALSE(Decode(Frames("BYE", big_body), true, Direction::kToScheduler).ok());
  std::string big_frame(kMaxFrameBytes + 1, 'z');
  EXPECT_FALSE(Decode(Frames("CHUNK", R"({"job":"j","attempt":1,"name":"a","offset":0})",
                             {big_frame}),
                      true, Direction::kToScheduler).ok());
  std::vector<std::string> many(kMaxFrames + 1, "x");
  EXPECT_FALSE(Decode(Frames("BYE", "{}", many), true, Direction::kToScheduler).ok());
}

TEST(ProtocolTest, ClientRequestsAreChecked) {
  EXPECT_TRUE(Decode(Frames("SUBMIT", R"({"segments":[{"scene":"a","path":"/a"}]})"), true,
                     Direction::kToScheduler).ok());
  EXPECT_FALSE(Decode(Frames("SUBMIT", R"({"segments":[]})"), true,
                      Direction::kToScheduler).ok());
  EXPECT_FALSE(Decode(Frames("SUBMIT", R"({"segments":[{"scene":"a"}]})"), true,
                      Direction::kToScheduler).ok());
  EXPECT_FALSE(Decode(Frames("SUBMIT", R"({"segments":[{"scene":"a","path":"/a"}],
                                          "group_size":0})"),
                      true, Direction::kToScheduler).ok());
  EXPECT_FALSE(Decode(Frames("CANCEL", R"({})"), true, Direction::kToScheduler).ok());
  EXPECT_FALSE(Decode(Frames("PULL", R"({"run":"r"})"), true, Direction::kToScheduler).ok());
  EXPECT_TRUE(Decode(Frames("PULL", R"({"scene":"s"})"), true, Direction::kToScheduler).ok());
}

// Each bad PROMOTE, ADAPTERS and aliased PULL is refused naming its field.
TEST(ProtocolTest, AliasRequestsAreCheckedNamingTheField) {
  const std::string sha(64, 'a');
  for (const char* good : {R"({"promotions":[{"scene":"s","artifact":3}]})",
                           R"({"promotions":[{"scene":"s","run":"r"}],"by":"nightly r"})"}) {
    EXPECT_TRUE(Decode(Frames("PROMOTE", good), true, Direction::kToScheduler).ok()) << good;
  }
  const std::vector<std::pair<std::string, std::string>> bad = {
      {R"({})", "'promotions'"},
      {R"({"promotions":[]})", "'promotions' is empty"},
      {R"({"promotions":{"scene":"s"}})", "'promotions'"},
      {R"({"promotions":[{"artifact":3}]})", "promotions[0]: missing field 'scene'"},
      {R"({"promotions":[{"scene":"s"}]})", "promotions[0]: needs exactly one"},
      {R"({"promotions":[{"scene":"s","artifact":3,"run":"r"}]})", "needs exactly one"},
      {R"({"promotions":[{"scene":"s","artifact":"3"}]})", "'artifact' must be an integer"},
      {R"({"promotions":[{"scene":"s","run":"r"}],"by":1})", "'by'"},
  };
  for (const auto& [body, says] : bad) {
    auto m = Decode(Frames("PROMOTE", body), true, Direction::kToScheduler);
    ASSERT_FALSE(m.ok()) << body;
    EXPECT_NE(m.status().message().find(says), std::string::npos) << m.status();
  }
  EXPECT_TRUE(Decode(Frames("ADAPTERS", R"({"scene":"s"})"), true, Direction::kToScheduler).ok());
  auto adapters = Decode(Frames("ADAPTERS", R"({"scene":7})"), true, Direction::kToScheduler);
  EXPECT_NE(adapters.status().message().find("'scene'"), std::string::npos) << adapters.status();
  EXPECT_TRUE(Decode(Frames("PULL", R"({"scene":"s","alias":"candidate","base":")" + sha + R"("})"),
                     true, Direction::kToScheduler).ok());
  auto alias = Decode(Frames("PULL", R"({"scene":"s","alias":"best"})"), true,
                      Direction::kToScheduler);
  EXPECT_NE(alias.status().message().find("'alias'"), std::string::npos) << alias.status();
  auto base = Decode(Frames("PULL", R"({"scene":"s","base":"abc"})"), true,
                     Direction::kToScheduler);
  EXPECT_NE(base.status().message().find("'base'"), std::string::npos) << base.status();
}

// Fuzz: random frame sequences built from plausible pieces never crash, in
// the codec or in their receiver's decoding of the body, and some decode.
TEST(ProtocolTest, RandomFrameSequencesNeverCrash) {
  std::mt19937 rng(7);
  const std::vector<std::string> pieces = {
      "", kProtocol, "fleetcal/0", "HELLO", "RESULT", "CHUNK", "HEARTBEAT", "{}", "[]",
      R"({"worker":"w","slots":1})", R"({"running":[]})", R"({"job":"j","attempt":1,"ok":false})",
      "\xff\xfe", "{\"a\":\"\xc3\x28\"}", GoodResult().dump(), "abc", std::string(300, '{')};
  int decoded = 0;
  for (int iter = 0; iter < 20000; ++iter) {
    std::vector<std::string> f;
    int n = static_cast<int>(rng() % 7);
    for (int i = 0; i < n; ++i) f.push_back(pieces[rng() % pieces.size()]);
    const bool with_identity = rng() % 2 == 0;
    const Direction direction = rng() % 2 == 0 ? Direction::kToScheduler : Direction::kFromScheduler;
    auto r = Decode(f, with_identity, direction);
    if (r.ok()) {
      EXPECT_TRUE(r->body.is_object());
      decoded += DecodeWithItsStruct(*r, direction).ok();
    }
  }
  EXPECT_GT(decoded, 0);  // the generator does produce valid messages too
}

TEST(ProtocolTest, EncodeReplacesInvalidUtf8InsteadOfThrowing) {
  Message m = ErrorMessage{"bad", std::string("bytes \xff\xfe here")}.Encode();
  auto frames = Encode(m, false);
  auto back = Decode(frames, false, Direction::kFromScheduler);
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->type, Type::kError);
}

}  // namespace
}  // namespace fleetcal::protocol
