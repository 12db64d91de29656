// The message structs of the worker's upload path (HELLO, HEARTBEAT, RESULT,
// CHUNK, LOG; ACK and CREDIT back): each encodes what it decodes, and its
// receiver's decoding refuses a bad body naming the field.
#include <gtest/gtest.h>

#include "common/ack_message.h"
#include "common/chunk_message.h"
#include "common/credit_message.h"
#include "common/heartbeat_message.h"
#include "common/hello_message.h"
#include "common/log_message.h"
#include "common/message_test_support.h"
#include "common/protocol.h"
#include "common/result_message.h"

namespace fleetcal::protocol {
namespace {

using nlohmann::json;

const std::string kSha(64, 'a');

TEST(ResultMessageTest, EncodeThenDecodeGivesBackEveryFieldAndTheCodecAcceptsIt) {
  ResultMessage r;
  r.job = "j.calibrate.1";
  r.attempt = 3;
  r.ok = true;
  r.metrics = {{"ate_m", 0.25, "s1", "calibrated"}, {"afe_pct", 7, std::nullopt, ""}};
  r.artifacts = {{"a.bin", "adapter", kSha, 3, true, {"s1", "s2"}},
                 {"big.ply", "ply", std::string(64, 'b'), 1 << 20, false, {}}};
  Message m = OverTheWire(r.Encode({"xyz"}));
  EXPECT_EQ(m.type, Type::kResult);
  EXPECT_EQ(m.frames, std::vector<std::string>{"xyz"});
  auto back = ResultMessage::Decode(m);
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->job, r.job);
  EXPECT_EQ(back->attempt, 3);
  EXPECT_TRUE(back->ok);
  ASSERT_EQ(back->metrics.size(), 2u);
  EXPECT_EQ(back->metrics[0].name, "ate_m");
  EXPECT_EQ(back->metrics[0].value, 0.25);
  EXPECT_EQ(back->metrics[0].scene, std::optional<std::string>("s1"));
  EXPECT_EQ(back->metrics[0].variant, "calibrated");
  EXPECT_FALSE(back->metrics[1].scene);  // the scheduler files it under the job's first scene
  EXPECT_FALSE(m.body["metrics"][1].contains("variant"));
  ASSERT_EQ(back->artifacts.size(), 2u);
  EXPECT_EQ(back->artifacts[0].name, "a.bin");
  EXPECT_EQ(back->artifacts[0].kind, "adapter");
  EXPECT_EQ(back->artifacts[0].sha256, kSha);
  EXPECT_EQ(back->artifacts[0].bytes, 3);
  EXPECT_TRUE(back->artifacts[0].is_inline);
  EXPECT_EQ(back->artifacts[0].scenes, r.artifacts[0].scenes);
  EXPECT_FALSE(back->artifacts[1].is_inline);
  EXPECT_EQ(back->artifacts[1].bytes, 1 << 20);
  EXPECT_FALSE(m.body.contains("error"));

  ResultMessage failed;
  failed.job = "j";
  failed.attempt = 1;
  failed.error = "Unavailable: gone";
  failed.retryable = true;
  Message f = OverTheWire(failed.Encode());
  EXPECT_FALSE(f.body.contains("metrics"));
  auto fb = ResultMessage::Decode(f);
  ASSERT_TRUE(fb.ok()) << fb.status();
  EXPECT_FALSE(fb->ok);
  EXPECT_EQ(fb->error, std::optional<std::string>("Unavailable: gone"));
  EXPECT_TRUE(fb->retryable);
}

TEST(ResultMessageTest, DecodingIsTheValidationAndNamesTheField) {
  const std::string art = R"({"name":"a.bin","kind":"adapter","sha256":")" + kSha + R"(","bytes":3})";
  const std::pair<std::string, std::string> bad[] = {
      {R"({"attempt":1,"ok":true})", "missing field 'job'"},
      {R"({"job":"j","attempt":"1","ok":true})", "field 'attempt' must be an integer"},
      {R"({"job":"j","attempt":1})", "missing field 'ok'"},
      {R"({"job":"j","attempt":1,"ok":false,"error":3})", "field 'error' must be a string"},
      {R"({"job":"j","attempt":1,"ok":false,"retryable":"yes"})", "field 'retryable' must be a boolean"},
      {R"({"job":"j","attempt":1,"ok":true,"metrics":{}})", "field 'metrics' must be an array"},
      {R"({"job":"j","attempt":1,"ok":true,"metrics":[{"name":"m","value":"high"}]})",
       "metrics[0]: field 'value' must be a number"},
      {R"({"job":"j","attempt":1,"ok":true,"metrics":[{"value":1}]})", "metrics[0]: missing field 'name'"},
      {R"({"job":"j","attempt":1,"ok":true,"metrics":[3]})", "metrics[0]: must be an object"},
      {R"({"job":"j","attempt":1,"ok":true,"artifacts":[{"name":"a","kind":"k","sha256":"XYZ","bytes":0}]})",
       "artifacts[0]: sha256 must be 64 lowercase hex characters"},
      {R"({"job":"j","attempt":1,"ok":true,"artifacts":[{"name":"../x","kind":"k","sha256":")" + kSha +
           R"(","bytes":0}]})",
       "artifacts[0]: artifact name must be a plain file name"},
      {R"({"job":"j","attempt":1,"ok":true,"artifacts":[{"name":"a","kind":"k","sha256":")" + kSha +
           R"(","bytes":-1}]})",
       "field 'bytes' must not be negative"},
      {R"({"job":"j","attempt":1,"ok":true,"artifacts":[{"name":"a","kind":"k","sha256":")" + kSha +
           R"(","bytes":0,"scenes":[1]}]})",
       "field 'scenes' must hold only strings"},
      {R"({"job":"j","attempt":1,"ok":true,"artifacts":[)" + art + "]}", "1 inline artifacts but 0 binary frames"},
  };
  for (const auto& [body, error] : bad) ExpectRefusedNamingTheField<ResultMessage>("RESULT", body, error);
  ExpectRefusedNamingTheField<ResultMessage>(
      "RESULT", R"({"job":"j","attempt":1,"ok":true,"artifacts":[)" + art + "]}",
      "binary frame 0 has 4 bytes, artifact says 3", {"abcd"});
}

TEST(HelloMessageTest, EncodeThenDecodeGivesBackEveryFieldAndTheCodecAcceptsIt) {
  HelloMessage h;
  h.worker = "w-1";
  h.slots = 2;
  h.prefetch = 1;
  h.host = "gpu7";
  h.device = "cuda:0";
  h.gpu_mem_mb = 81559.5;
  h.build = "fleetcal 1.2 abc";
  h.kinds = std::vector<std::string>{"calibrate", "evaluate"};
  h.draining = true;
  h.running = {{"j1", 2, "train", 0.5, false}, {"j2", 1, "queued", 0, true}};
  h.assigned_seq = 17;
  Message m = OverTheWire(h.Encode());
  auto back = HelloMessage::Decode(m);
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->worker, "w-1");
  EXPECT_EQ(back->slots, 2);
  EXPECT_EQ(back->prefetch, 1);
  EXPECT_EQ(back->host, "gpu7");
  EXPECT_EQ(back->device, "cuda:0");
  EXPECT_EQ(back->gpu_mem_mb, 81559.5);
  EXPECT_EQ(back->build, h.build);
  EXPECT_EQ(back->kinds, h.kinds);
  EXPECT_TRUE(back->draining);
  ASSERT_EQ(back->running.size(), 2u);
  EXPECT_EQ(back->running[0].job, "j1");
  EXPECT_EQ(back->running[0].attempt, 2);
  EXPECT_EQ(back->running[0].stage, "train");
  EXPECT_EQ(back->running[0].progress, 0.5);
  EXPECT_FALSE(back->running[0].queued);
  EXPECT_FALSE(m.body["running"][0].contains("queued"));
  EXPECT_TRUE(back->running[1].queued);
  EXPECT_EQ(back->assigned_seq, 17);

  // Absent kinds: any kind; absent assigned_seq: unknown (-1).
  auto minimal = HelloMessage::Decode(OverTheWire(Make(Type::kHello, {{"worker", "w"}, {"slots", 1}})));
  ASSERT_TRUE(minimal.ok()) << minimal.status();
  EXPECT_FALSE(minimal->kinds);
  EXPECT_EQ(minimal->assigned_seq, -1);
  EXPECT_EQ(minimal->prefetch, 0);
  EXPECT_TRUE(minimal->running.empty());
  HelloMessage unknown_seq;
  EXPECT_FALSE(unknown_seq.Encode().body.contains("assigned_seq"));
}

TEST(HelloMessageTest, DecodingIsTheValidationAndNamesTheField) {
  const std::pair<const char*, const char*> bad[] = {
      {R"({"slots":1})", "missing field 'worker'"},
      {R"({"worker":1,"slots":1})", "field 'worker' must be a string"},
      {R"({"worker":"w","slots":1.5})", "field 'slots' must be an integer"},
      {R"({"worker":"w","slots":-1})", "field 'slots' must not be negative"},
      {R"({"worker":"w","slots":100000})", "slots > 1024"},
      {R"({"worker":"w","slots":1,"prefetch":65})", "prefetch > 64"},
      {R"({"worker":"w","slots":1,"gpu_mem_mb":"80G"})", "field 'gpu_mem_mb' must be a number"},
      {R"({"worker":"w","slots":1,"build":7})", "field 'build' must be a string"},
      {R"({"worker":"w","slots":1,"draining":"yes"})", "field 'draining' must be a boolean"},
      {R"({"worker":"w","slots":1,"assigned_seq":-2})", "field 'assigned_seq' must not be negative"},
      {R"({"worker":"w","slots":1,"kinds":[1]})", "field 'kinds' must hold only strings"},
      {R"({"worker":"w","slots":1,"running":{}})", "field 'running' must be an array"},
      {R"({"worker":"w","slots":1,"running":[{"job":"j"}]})", "running[0]: missing field 'attempt'"},
      {R"({"worker":"w","slots":1,"running":[{"job":"j","attempt":1,"progress":"half"}]})",
       "running[0]: field 'progress' must be a number"},
  };
  for (const auto& [body, error] : bad) ExpectRefusedNamingTheField<HelloMessage>("HELLO", body, error);
}

TEST(HeartbeatMessageTest, EncodeThenDecodeGivesBackEveryFieldAndTheCodecAcceptsIt) {
  HeartbeatMessage h;
  h.running = {{"j1", 4, "upload", 1.0, false}};
  h.draining = true;
  h.beat = 12;
  auto back = HeartbeatMessage::Decode(OverTheWire(h.Encode()));
  ASSERT_TRUE(back.ok()) << back.status();
  ASSERT_EQ(back->running.size(), 1u);
  EXPECT_EQ(back->running[0].job, "j1");
  EXPECT_EQ(back->running[0].attempt, 4);
  EXPECT_EQ(back->running[0].stage, "upload");
  EXPECT_TRUE(back->draining);
  EXPECT_EQ(back->beat, std::optional<int64_t>(12));
  auto minimal = HeartbeatMessage::Decode(OverTheWire(Make(Type::kHeartbeat, {{"running", json::array()}})));
  ASSERT_TRUE(minimal.ok()) << minimal.status();
  EXPECT_FALSE(minimal->beat);
  EXPECT_FALSE(minimal->draining);
}

TEST(HeartbeatMessageTest, DecodingIsTheValidationAndNamesTheField) {
  const std::pair<const char*, const char*> bad[] = {
      {R"({})", "missing field 'running'"},
      {R"({"running":[],"draining":1})", "field 'draining' must be a boolean"},
      {R"({"running":[],"beat":-1})", "field 'beat' must not be negative"},
      {R"({"running":[],"beat":"7"})", "field 'beat' must be an integer"},
      {R"({"running":[{"attempt":1}]})", "running[0]: missing field 'job'"},
      {R"({"running":[{"job":"j","attempt":1,"queued":"no"}]})", "running[0]: field 'queued' must be a boolean"},
  };
  for (const auto& [body, error] : bad) ExpectRefusedNamingTheField<HeartbeatMessage>("HEARTBEAT", body, error);
}

TEST(ChunkMessageTest, EncodeThenDecodeGivesBackEveryFieldAndTheCodecAcceptsIt) {
  Message m = OverTheWire(ChunkMessage{"j1", 2, "big.ply", 262144}.Encode("bytes"));
  EXPECT_EQ(m.frames, std::vector<std::string>{"bytes"});
  auto back = ChunkMessage::Decode(m);
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->job, "j1");
  EXPECT_EQ(back->attempt, 2);
  EXPECT_EQ(back->name, "big.ply");
  EXPECT_EQ(back->offset, 262144);
}

TEST(ChunkMessageTest, DecodingIsTheValidationAndNamesTheField) {
  const std::pair<const char*, const char*> bad[] = {
      {R"({"attempt":1,"name":"a","offset":0})", "missing field 'job'"},
      {R"({"job":"j","attempt":1,"name":3,"offset":0})", "field 'name' must be a string"},
      {R"({"job":"j","attempt":1,"name":"a"})", "missing field 'offset'"},
      {R"({"job":"j","attempt":1,"name":"a","offset":-1})", "field 'offset' must not be negative"},
  };
  for (const auto& [body, error] : bad) ExpectRefusedNamingTheField<ChunkMessage>("CHUNK", body, error, {"x"});
  ExpectRefusedNamingTheField<ChunkMessage>("CHUNK", R"({"job":"j","attempt":1,"name":"a","offset":0})",
                                            "unexpected number of binary frames (0)");
}

TEST(LogMessageTest, EncodeThenDecodeGivesBackEveryFieldAndTheCodecAcceptsIt) {
  auto back = LogMessage::Decode(OverTheWire(LogMessage{"j1", 3, {"step 1", "step 2"}}.Encode()));
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->job, "j1");
  EXPECT_EQ(back->attempt, 3);
  EXPECT_EQ(back->lines, (std::vector<std::string>{"step 1", "step 2"}));
}

TEST(LogMessageTest, DecodingIsTheValidationAndNamesTheField) {
  const std::pair<const char*, const char*> bad[] = {
      {R"({"attempt":1,"lines":[]})", "missing field 'job'"},
      {R"({"job":"j","lines":[]})", "missing field 'attempt'"},
      {R"({"job":"j","attempt":1})", "missing field 'lines'"},
      {R"({"job":"j","attempt":1,"lines":["a",2]})", "field 'lines' must hold only strings"},
  };
  for (const auto& [body, error] : bad) ExpectRefusedNamingTheField<LogMessage>("LOG", body, error);
}

TEST(AckMessageTest, EncodeThenDecodeGivesBackEveryFieldAndTheCodecAcceptsIt) {
  auto back = AckMessage::Decode(OverTheWire(AckMessage{"j1", 4}.Encode(), Direction::kFromScheduler));
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->job, "j1");
  EXPECT_EQ(back->attempt, 4);
}

TEST(AckMessageTest, DecodingIsTheValidationAndNamesTheField) {
  const std::pair<const char*, const char*> bad[] = {
      {R"({"attempt":1})", "missing field 'job'"},
      {R"({"job":"j","attempt":true})", "field 'attempt' must be an integer"},
  };
  for (const auto& [body, error] : bad) {
    ExpectRefusedNamingTheField<AckMessage>("ACK", body, error, {}, Direction::kFromScheduler);
  }
}

TEST(CreditMessageTest, EncodeThenDecodeGivesBackEveryFieldAndTheCodecAcceptsIt) {
  CreditMessage c{"j1", 2, "big.ply", 524288, 4};
  auto back = CreditMessage::Decode(OverTheWire(c.Encode(), Direction::kFromScheduler));
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->job, "j1");
  EXPECT_EQ(back->attempt, 2);
  EXPECT_EQ(back->name, "big.ply");
  EXPECT_EQ(back->offset, 524288);
  EXPECT_EQ(back->chunks, 4);
}

TEST(CreditMessageTest, DecodingIsTheValidationAndNamesTheField) {
  const std::pair<const char*, const char*> bad[] = {
      {R"({"job":"j","attempt":1,"offset":0,"chunks":4})", "missing field 'name'"},
      {R"({"job":"j","attempt":1,"name":"a","offset":-5,"chunks":4})", "field 'offset' must not be negative"},
      {R"({"job":"j","attempt":1,"name":"a","offset":0})", "missing field 'chunks'"},
      {R"({"job":"j","attempt":1,"name":"a","offset":0,"chunks":-1})", "field 'chunks' must not be negative"},
  };
  for (const auto& [body, error] : bad) {
    ExpectRefusedNamingTheField<CreditMessage>("CREDIT", body, error, {}, Direction::kFromScheduler);
  }
}

}  // namespace
}  // namespace fleetcal::protocol
