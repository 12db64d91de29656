// The released DUSt3R configuration (ViT-L/16 encoder, ViT-B decoder, DPT head)
// through the calibrate and the evaluate job on the CPU, at the 512x384 input
// of a driving frame: seeded random weights (what runs does not depend on
// their values), a segment of six frames (three calibration images, three test
// frames, each frame paired with the next), one epoch. The golden tests cover the architecture at small sizes;
// this is the size that ships. Minutes of CPU and several GiB of memory, so it
// carries the ctest label `released`, outside the default set (scripts/test.sh
// excludes it); run it with `ctest -L released`. It prints each stage's time
// and the process's peak RSS after each job.
#include <gtest/gtest.h>

#include <sys/resource.h>

#include <chrono>
#include <cmath>
#include <fstream>
#include <iostream>
#include <map>

#include "jobs/data/segment.h"
#include "jobs/data/synth.h"
#include "jobs/handlers/handlers.h"
#include "jobs/handlers/handlers_test_util.h"
#include "jobs/model/dust3r.h"
#include "jobs/run_config.h"

namespace fleetcal::jobs {
namespace {

double PeakRssMib() {
  struct rusage u {};
  getrusage(RUSAGE_SELF, &u);
  return static_cast<double>(u.ru_maxrss) / 1024.0;
}

double SecondsSince(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

class ReleasedContext : public JobContext {
 public:
  explicit ReleasedContext(std::string dir) : dir_(std::move(dir)) { (void)MakeDirs(dir_); }
  // Each stage's first progress report, with the time since the job started
  // (a stage reports after its first chunk of work).
  void Progress(const std::string& stage, double) override {
    if (stage != last_stage_) std::cout << "  [" << SecondsSince(start_) << " s] " << stage << "\n" << std::flush;
    last_stage_ = stage;
  }
  void Log(const std::string& line) override { std::cout << "  " << line << "\n" << std::flush; }
  bool cancelled() const override { return false; }
  const std::string& scratch_dir() const override { return dir_; }

 private:
  std::string dir_;
  std::string last_stage_;
  std::chrono::steady_clock::time_point start_ = std::chrono::steady_clock::now();
};

const JobArtifact* Find(const JobResult& r, const std::string& name) {
  for (const auto& a : r.artifacts)
    if (a.name == name) return &a;
  return nullptr;
}

// Random weights predict points on both sides of the camera (the sign of
// each map's z is the sign of the head's raw output), which no aligner takes:
// "every point of view 0 is behind its camera". Both heads' last 1x1
// convolution is scaled down and its z bias set to 2, so every prediction
// lies about e^2 - 1 in front of its camera, with the random layers' detail
// on top, and the confidence stays near 2 (log 0.7, above the exclusion).
void PutPredictionsInFrontOfTheCamera(model::Dust3rImpl& net) {
  torch::NoGradGuard no_grad;
  for (auto& p : net.named_parameters()) {
    const std::string& name = p.key();
    if (name.find(".dpt.head.4.weight") != std::string::npos) p.value().mul_(0.01);
    if (name.find(".dpt.head.4.bias") != std::string::npos) p.value().copy_(torch::tensor({0.f, 0.f, 2.f, 0.f}));
  }
}

class ReleasedConfigTest : public testing::Test {
 protected:
  static void SetUpTestSuite() {
    root_ = testutil::MakeSuiteRoot("released_test");
    data::SynthOptions so;  // 512x384, the released model's landscape input
    so.frames = 6;
    so.moving_cars = 0;
    ASSERT_TRUE(data::WriteSynthSegment(root_ + "/seg", "seg", 3, so).ok());
    const auto t0 = std::chrono::steady_clock::now();
    const model::Dust3rConfig c = model::Dust3rConfig::ViTLarge512Dpt();
    ASSERT_TRUE(c.Check().ok());
    {
      torch::manual_seed(0);
      auto net = std::make_shared<model::Dust3rImpl>(c);
      PutPredictionsInFrontOfTheCamera(*net);
      ASSERT_TRUE(model::SaveCheckpoint(*net, root_ + "/released.safetensors", {{"dust3r_config", c.ToJson()}}).ok());
    }
    std::ofstream(root_ + "/released.json") << c.ToJson();
    std::cout << "released weights written in " << SecondsSince(t0) << " s, peak RSS " << PeakRssMib()
              << " MiB\n";
  }
  static void TearDownTestSuite() { testutil::RemoveSuiteRoot(root_); }

  // Six frames with calib_split 100 of 200: frames 0-2 calibrate, 3-5 test.
  static nlohmann::json Config() {
    return {{"model", root_ + "/released.safetensors"},
            {"model_config", root_ + "/released.json"},
            {"calib_images", 3},
            {"pair_graph", "seq-1"},  // each frame with the next: 2 pairs of 3 frames
            // Random weights predict no geometry, so Eq. 2's focal estimate
            // from their point maps is noise that can come out negative; the
            // synthetic segment's intrinsics stand in (DUSt3R's preset_focal).
            {"align", {{"focal", "known"}}},
            // Their confidence sits near 2 (log 0.7), under the absolute
            // cutoff 1.5; the top 30 % are labels, so training steps backward.
            {"pseudo", {{"keep_fraction", 0.3}}},
            {"device", "cpu"},
            {"threads", 2},
            {"train", {{"epochs", 1}}},
            {"eval", {{"every", 1}, {"max_frames", 3}}}};
  }
  static JobSpec Spec(const std::string& kind, const std::string& id) {
    JobSpec s;
    s.job = id;
    s.attempt = 1;
    s.kind = kind;
    s.scenes = {"seg"};
    s.spec = {{"run", "released"}, {"segments", {{{"scene", "seg"}, {"path", root_ + "/seg"}}}}, {"config", Config()}};
    return s;
  }

  static std::string root_;
};
std::string ReleasedConfigTest::root_;

TEST_F(ReleasedConfigTest, CalibrateAndEvaluateCompleteOnTheCpu) {
  ASSERT_TRUE(RunConfig::FromJson(Config()).ok());
  std::cout << "calibrate:\n";
  auto t0 = std::chrono::steady_clock::now();
  ReleasedContext cctx(root_ + "/scratch_cal");
  auto cal = RunCalibrate(Spec("calibrate", "released.c"), cctx);
  ASSERT_TRUE(cal.ok()) << cal.status();
  std::cout << "calibrate: " << SecondsSince(t0) << " s, peak RSS " << PeakRssMib() << " MiB\n";
  const JobArtifact* adapter = Find(*cal, "adapter.safetensors");
  ASSERT_NE(adapter, nullptr);
  const JobArtifact* cdiag = Find(*cal, "calibrate_diagnostics.json");
  ASSERT_NE(cdiag, nullptr);
  const auto d = nlohmann::json::parse(cdiag->bytes);
  // Every attention linear weight of the released model carries an adapter
  // (testdata/dust3r/README.md: 192), and one epoch of the two pairs in a
  // batch of two is one step.
  EXPECT_EQ(d["lora_layers"].get<int>(), 192);
  EXPECT_EQ(d["scenes"][0]["pairs"].get<int>(), 2);
  EXPECT_EQ(d["train_steps"].get<int>(), 1);
  EXPECT_EQ(d["scenes"][0]["frames"], nlohmann::json({0, 1, 2}));
  EXPECT_GT(d["scenes"][0]["pseudo_coverage"].get<double>(), 0.1);
  EXPECT_GT(d["train_first_loss"].get<double>(), 0.0);  // 0: no labelled pixel, no backward
  EXPECT_TRUE(std::isfinite(d["train_first_loss"].get<double>()));
  for (const char* k : {"seconds_load", "seconds_predict", "seconds_align"})
    std::cout << "  " << k << " " << d["scenes"][0][k].get<double>() << "\n";
  std::cout << "  seconds_train " << d["seconds_train"].get<double>() << ", adapter " << d["adapter_bytes"]
            << " bytes\n";

  std::cout << "evaluate:\n";
  t0 = std::chrono::steady_clock::now();
  JobSpec ev = Spec("evaluate", "released.e");
  ev.spec["calibrate_job"] = "released.c";
  ev.spec["inputs"] = {{"adapter", {{"path", adapter->path}}}};
  ReleasedContext ectx(root_ + "/scratch_ev");
  auto res = RunEvaluate(ev, ectx);
  ASSERT_TRUE(res.ok()) << res.status();
  std::cout << "evaluate: " << SecondsSince(t0) << " s, peak RSS " << PeakRssMib() << " MiB\n";
  std::map<std::string, std::map<std::string, double>> by_variant;
  for (const auto& m : res->metrics) by_variant[m.variant][m.name] = m.value;
  for (const char* variant : {"pretrained", "calibrated"}) {
    ASSERT_TRUE(by_variant[variant].count("ate_m")) << variant;
    EXPECT_TRUE(std::isfinite(by_variant[variant]["ate_m"])) << variant;
  }
  const JobArtifact* ediag = Find(*res, "evaluate_diagnostics.json");
  ASSERT_NE(ediag, nullptr);
  EXPECT_EQ(nlohmann::json::parse(ediag->bytes)["frames"], nlohmann::json({3, 4, 5}));
}

}  // namespace
}  // namespace fleetcal::jobs
