#include "jobs/run_config.h"

#include <gtest/gtest.h>

#include "common/sha256.h"

namespace fleetcal::jobs {
namespace {

using nlohmann::json;

TEST(RunConfigTest, DefaultsAreThePapers) {
  auto c = RunConfig::FromJson(json::object());
  ASSERT_TRUE(c.ok()) << c.status();
  EXPECT_EQ(c->calib_images, 10);
  // The aligner's schedule is the block solver's, in outer iterations.
  EXPECT_EQ(c->align.iterations, 200);
  EXPECT_EQ(c->align.reweight_every, 1);
  EXPECT_DOUBLE_EQ(c->align.mu, 0.04);
  EXPECT_DOUBLE_EQ(c->pseudo.cutoff, 1.5);
  EXPECT_EQ(c->lora.rank, 16);
  EXPECT_EQ(c->train.epochs, 10);
  EXPECT_EQ(c->train.batch, 2);
}

TEST(RunConfigTest, OverridesAndRoundTrips) {
  auto c = RunConfig::FromJson(json::parse(R"({"lora":{"rank":4},"align":{"robust":false},"image_size":128})"));
  ASSERT_TRUE(c.ok()) << c.status();
  EXPECT_EQ(c->lora.rank, 4);
  EXPECT_FALSE(c->align.robust);
  auto again = RunConfig::FromJson(c->ToJson());
  ASSERT_TRUE(again.ok()) << again.status();
  EXPECT_EQ(again->Hash(), c->Hash());
  auto def = RunConfig::FromJson(json::object());
  EXPECT_NE(def->Hash(), c->Hash());
}

TEST(RunConfigTest, CalibSamplingKeepsTheHashOfConfigsWithoutIt) {
  auto def = RunConfig::FromJson(json::object());
  ASSERT_TRUE(def.ok());
  EXPECT_EQ(def->calib_sampling, "random");
  EXPECT_FALSE(def->ToJson().contains("calib_sampling"));
  EXPECT_FALSE(def->ToJson()["pseudo"].contains("source"));
  auto gt = RunConfig::FromJson(json::parse(R"({"pseudo":{"source":"ground_truth"}})"));
  ASSERT_TRUE(gt.ok()) << gt.status();
  EXPECT_NE(gt->Hash(), def->Hash());
  EXPECT_EQ(RunConfig::FromJson(gt->ToJson())->pseudo.source, "ground_truth");
  auto gt_all = RunConfig::FromJson(json::parse(R"({"pseudo":{"source":"ground_truth_all"}})"));
  ASSERT_TRUE(gt_all.ok()) << gt_all.status();
  EXPECT_NE(gt_all->Hash(), gt->Hash());
  auto bad = RunConfig::FromJson(json::parse(R"({"pseudo":{"source":"truth"}})"));
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().message().find("pseudo.source"), std::string::npos) << bad.status();
  auto random = RunConfig::FromJson(json::parse(R"({"calib_sampling":"random"})"));
  ASSERT_TRUE(random.ok());
  EXPECT_EQ(random->Hash(), def->Hash());
  auto even = RunConfig::FromJson(json::parse(R"({"calib_sampling":"even"})"));
  ASSERT_TRUE(even.ok()) << even.status();
  EXPECT_NE(even->Hash(), def->Hash());
  auto again = RunConfig::FromJson(even->ToJson());
  ASSERT_TRUE(again.ok());
  EXPECT_EQ(again->calib_sampling, "even");
  EXPECT_EQ(again->Hash(), even->Hash());
  // pseudo.keep_by likewise: absent when "scene", kept when "view".
  EXPECT_FALSE(def->ToJson()["pseudo"].contains("keep_by"));
  auto scene = RunConfig::FromJson(json::parse(R"({"pseudo":{"keep_by":"scene"}})"));
  ASSERT_TRUE(scene.ok()) << scene.status();
  EXPECT_EQ(scene->Hash(), def->Hash());
  auto view = RunConfig::FromJson(json::parse(R"({"pseudo":{"keep_by":"view","keep_fraction":0.3}})"));
  ASSERT_TRUE(view.ok()) << view.status();
  EXPECT_EQ(RunConfig::FromJson(view->ToJson())->pseudo.keep_by, "view");
  EXPECT_EQ(RunConfig::FromJson(view->ToJson())->Hash(), view->Hash());
}

TEST(RunConfigTest, ConfigsOfTheAdamScheduleReadAsTheSolverDefaultsTheyRan) {
  // Hash version 1 wrote align.lr and the Adam-schedule defaults into every
  // canonical config; none of the three reached the solver.
  auto def = RunConfig::FromJson(json::object());
  ASSERT_TRUE(def.ok());
  json v1 = def->ToJson();
  v1["align"]["lr"] = 0.01;
  v1["align"]["iterations"] = 300;
  v1["align"]["reweight_every"] = 10;
  auto old = RunConfig::FromJson(v1);
  ASSERT_TRUE(old.ok()) << old.status();
  EXPECT_EQ(old->align.iterations, def->align.iterations);
  EXPECT_EQ(old->align.reweight_every, def->align.reweight_every);
  EXPECT_EQ(old->Hash(), def->Hash());
  EXPECT_FALSE(old->ToJson()["align"].contains("lr"));
  // Other values would now mean something else: refused, naming the key.
  for (const char* text : {R"({"align":{"lr":0.05}})", R"({"align":{"lr":0.01,"iterations":50}})",
                           R"({"align":{"lr":"fast"}})"}) {
    auto r = RunConfig::FromJson(json::parse(text));
    ASSERT_FALSE(r.ok()) << text;
    EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument);
    EXPECT_NE(r.status().message().find("align.lr"), std::string::npos) << r.status();
  }
  // Without lr the two keys count solver iterations.
  auto set = RunConfig::FromJson(json::parse(R"({"align":{"iterations":300,"reweight_every":10}})"));
  ASSERT_TRUE(set.ok()) << set.status();
  EXPECT_EQ(set->align.iterations, 300);
  EXPECT_NE(set->Hash(), def->Hash());
}

TEST(RunConfigTest, TheHashIsOfItsVersionAndTheCanonicalJson) {
  // Version 1 hashed the bare dump; version 2 tags it, so no hash of one
  // scheme can stand for a config of the other.
  auto def = RunConfig::FromJson(json::object());
  ASSERT_TRUE(def.ok());
  EXPECT_EQ(def->Hash(), Sha256Hex("fleetcal run config v2\n" + def->ToJson().dump()));
  EXPECT_NE(def->Hash(), Sha256Hex(def->ToJson().dump()));
}

TEST(RunConfigTest, BadValuesNameTheKey) {
  struct Case {
    const char* text;
    const char* key;
  } cases[] = {
      {R"({"align":{"iteratons":3}})", "align.iteratons"},
      {R"({"align":{"iterations":0}})", "align.iterations"},
      {R"({"align":{"reweight_every":0}})", "align.reweight_every"},
      {R"({"lora":{"rank":"16"}})", "lora.rank"},
      {R"({"lora":{"rank":0}})", "lora.rank"},
      {R"({"train":{"lr":-1}})", "train.lr"},
      {R"({"pair_graph":"star"})", "pair_graph"},
      {R"({"pair_graph":"seq-0"})", "pair_graph"},
      {R"({"pair_graph":"seq-2x"})", "pair_graph"},
      {R"({"pseudo":{"select":"best"}})", "pseudo.select"},
      {R"({"image_size":100})", "image_size"},
      {R"({"align":3})", "align"},
      {R"({"bogus":1})", "bogus"},
      {R"({"calib_sampling":"every"})", "calib_sampling"},
      {R"({"pseudo":{"source":"oracle"}})", "pseudo.source"},
      {R"({"pseudo":{"keep_by":"pair"}})", "pseudo.keep_by"},
  };
  for (const auto& c : cases) {
    auto r = RunConfig::FromJson(json::parse(c.text));
    ASSERT_FALSE(r.ok()) << c.text;
    EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument);
    EXPECT_NE(r.status().message().find(c.key), std::string::npos) << r.status();
  }
  for (const char* graph : {"complete", "swin-2", "seq-3"})
    EXPECT_TRUE(RunConfig::FromJson({{"pair_graph", graph}}).ok()) << graph;
  EXPECT_FALSE(RunConfig::FromJson(json::array()).ok());
  EXPECT_EQ(RunConfig::FromFile("no/such/run.json").status().code(), StatusCode::kNotFound);
}

// Values that read as numbers of the right range but that a job refuses on
// the worker: validation refuses them, naming the field, and the smallest
// value the job takes still reads.
TEST(RunConfigTest, TrainEpochsZeroIsRefusedAsTheFineTuningLoopWould) {
  auto zero = RunConfig::FromJson(json::parse(R"({"train":{"epochs":0}})"));
  ASSERT_FALSE(zero.ok());
  EXPECT_EQ(zero.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(zero.status().message().find("train.epochs"), std::string::npos) << zero.status();
  auto one = RunConfig::FromJson(json::parse(R"({"train":{"epochs":1}})"));
  ASSERT_TRUE(one.ok()) << one.status();
  EXPECT_EQ(one->train.epochs, 1);
}

TEST(RunConfigTest, EvalMaxFramesBelowTheThreeAnAteNeedsIsRefused) {
  for (int frames : {1, 2}) {
    auto r = RunConfig::FromJson({{"eval", {{"max_frames", frames}}}});
    ASSERT_FALSE(r.ok()) << frames;
    EXPECT_NE(r.status().message().find("eval.max_frames"), std::string::npos) << r.status();
  }
  for (int frames : {0, 3}) {
    auto r = RunConfig::FromJson({{"eval", {{"max_frames", frames}}}});
    ASSERT_TRUE(r.ok()) << r.status();
    EXPECT_EQ(r->eval.max_frames, frames);
  }
}

TEST(RunConfigTest, DeviceIsCpuAutoOrACudaDeviceTorchParses) {
  for (const char* device : {"cudax", "cuda:", "cuda:-1", "cuda:1x", "cuda:0:1", "gpu", "CPU"}) {
    auto r = RunConfig::FromJson({{"device", device}});
    ASSERT_FALSE(r.ok()) << device;
    EXPECT_NE(r.status().message().find("device"), std::string::npos) << r.status();
  }
  for (const char* device : {"auto", "cpu", "cuda", "cuda:0", "cuda:12"}) {
    auto r = RunConfig::FromJson({{"device", device}});
    ASSERT_TRUE(r.ok()) << device << ": " << r.status();
    EXPECT_EQ(r->device, device);
  }
}

TEST(RunConfigTest, AlignFocalIsFitOrKnownAndKnownChangesTheLineage) {
  auto def = RunConfig::FromJson(json::object());
  ASSERT_TRUE(def.ok());
  EXPECT_EQ(def->align.focal, "fit");
  EXPECT_FALSE(def->ToJson()["align"].contains("focal")) << "the hash of configs without it stays";
  auto fit = RunConfig::FromJson(json::parse(R"({"align":{"focal":"fit"}})"));
  ASSERT_TRUE(fit.ok()) << fit.status();
  EXPECT_EQ(fit->Hash(), def->Hash());
  auto known = RunConfig::FromJson(json::parse(R"({"align":{"focal":"known"}})"));
  ASSERT_TRUE(known.ok()) << known.status();
  EXPECT_NE(known->Hash(), def->Hash());
  auto again = RunConfig::FromJson(known->ToJson());
  ASSERT_TRUE(again.ok()) << again.status();
  EXPECT_EQ(again->align.focal, "known");
  EXPECT_EQ(again->Hash(), known->Hash());
  for (const char* text : {R"({"align":{"focal":"preset"}})", R"({"align":{"focal":true}})",
                           R"({"align":{"focal":500}})", R"({"align":{"focals":"known"}})"}) {
    auto r = RunConfig::FromJson(json::parse(text));
    ASSERT_FALSE(r.ok()) << text;
    EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument);
    EXPECT_NE(r.status().message().find("align.focal"), std::string::npos) << r.status();
  }
}

}  // namespace
}  // namespace fleetcal::jobs
