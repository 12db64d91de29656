// The calibrate and evaluate handlers end to end in-process, on a synthetic
// segment with a tiny randomly initialised model of the official architecture:
// what they produce must be consistent (adapter loads on its base, stored ATE
// equals the ATE recomputed from the stored trajectory), and bad input fails
// with a clear, permanent error.
#include <gtest/gtest.h>

#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <mutex>
#include <thread>

#include "common/fs.h"
#include "common/safetensors.h"
#include "jobs/data/synth.h"
#include "jobs/eval/export.h"
#include "jobs/eval/metrics.h"
#include "jobs/eval/reconstruction.h"
#include "jobs/handlers/handlers.h"
#include "jobs/handlers/handlers_test_util.h"
#include "jobs/run_config.h"
#include "jobs/model/dust3r.h"
#include "jobs/model/lora.h"
#include "jobs/handlers/pipeline.h"
#include "jobs/train/finetune.h"
#include "jobs/data/segment.h"

namespace fleetcal::jobs {
namespace {

namespace fs = std::filesystem;

class TestContext : public JobContext {
 public:
  explicit TestContext(std::string dir) : dir_(std::move(dir)) { (void)MakeDirs(dir_); }
  void Progress(const std::string& stage, double f) override {
    std::lock_guard<std::mutex> l(mu_);
    stages.push_back(stage);
    last_fraction = f;
  }
  void Log(const std::string& line) override {
    std::lock_guard<std::mutex> l(mu_);
    logs.push_back(line);
  }
  bool cancelled() const override { return cancel; }
  const std::string& scratch_dir() const override { return dir_; }
  std::vector<std::string> stages, logs;
  double last_fraction = 0;
  bool cancel = false;

 private:
  std::mutex mu_;
  std::string dir_;
};

class HandlersTest : public testing::Test {
 protected:
  static void TearDownTestSuite() { testutil::RemoveSuiteRoot(root_); }
  static void SetUpTestSuite() {
    root_ = testutil::MakeSuiteRoot("handlers_test");
    data::SynthOptions so = testutil::SmallSynthOptions();
    ASSERT_TRUE(data::WriteSynthSegment(root_ + "/seg", "seg", 7, so).ok());
    // A tiny model of the official architecture (linear head), random weights.
    model::Dust3rConfig c = testutil::TinyModelConfig();
    ASSERT_TRUE(c.Check().ok());
    torch::manual_seed(0);
    auto net = std::make_shared<model::Dust3rImpl>(c);
    // A few hundred steps of full training on ground-truth point maps of the
    // segment, so the model predicts geometry (a random one does not: its
    // points do not even spread with the pixel position).
    auto seg = data::ReadSegment(root_ + "/seg");
    ASSERT_TRUE(seg.ok()) << seg.status();
    std::vector<int> frames;
    for (int k = 0; k < 40; k += 2) frames.push_back(k);
    auto views = LoadViews(*seg, frames, 64, 16);
    ASSERT_TRUE(views.ok()) << views.status();
    auto gt_points = [&](int i, int j) {  // view j's true points in view i's frame
      std::vector<float> pts;
      std::vector<uint8_t> valid;
      GtPointsInCam(*views, i, j, &pts, &valid);
      const int64_t h = views->height, w = views->width;
      return std::make_pair(torch::from_blob(pts.data(), {h, w, 3}, torch::kFloat).clone(),
                            torch::from_blob(valid.data(), {h, w}, torch::kUInt8).to(torch::kBool));
    };
    std::vector<train::PairSample> samples;
    for (size_t k = 0; k + 1 < frames.size(); ++k) {
      for (auto [i, j] : {std::pair<int, int>(k, k + 1), std::pair<int, int>(k + 1, k)}) {
        train::PairSample s;
        s.img1 = views->images[i];
        s.img2 = views->images[j];
        std::tie(s.pts1, s.mask1) = gt_points(i, i);
        std::tie(s.pts2, s.mask2) = gt_points(i, j);
        samples.push_back(s);
      }
    }
    train::FinetuneOptions fo;
    fo.trainable = train::Trainable::kAll;
    fo.epochs = 12;
    fo.batch_size = 4;
    fo.lr = 2e-3;
    fo.lr_min = 1e-4;
    auto trained = train::Finetune(*net, samples, fo);
    ASSERT_TRUE(trained.ok()) << trained.status();
    net->eval();
    ASSERT_TRUE(model::SaveCheckpoint(*net, root_ + "/tiny.safetensors", {{"dust3r_config", c.ToJson()}}).ok());
    std::ofstream(root_ + "/tiny.json") << c.ToJson();
  }

  nlohmann::json Config() const {
    return {{"model", root_ + "/tiny.safetensors"},
            {"model_config", root_ + "/tiny.json"},
            {"calib_split", 20},
            {"calib_images", 4},
            {"threads", 2},
            {"device", "cpu"},
            {"lora", {{"rank", 2}, {"alpha", 2}}},
            // The tiny model's log-confidence sits far below the paper's
            // absolute cutoff (which keeps no pixel of it, and the job fails):
            // keep the top 30 % instead.
            {"pseudo", {{"keep_fraction", 0.3}}},
            {"train", {{"epochs", 1}}},
            {"eval", {{"every", 4}, {"max_frames", 4}}}};
  }

  JobSpec Spec(const std::string& kind, const std::string& id) const {
    JobSpec s;
    s.job = id;
    s.attempt = 1;
    s.kind = kind;
    s.scenes = {"seg"};
    s.spec = {{"run", "r1"}, {"segments", {{{"scene", "seg"}, {"path", root_ + "/seg"}}}}, {"config", Config()}};
    return s;
  }

  // Spec(kind, id) with `config` merged into its run config.
  JobSpec SpecWith(const std::string& kind, const std::string& id, const nlohmann::json& config) const {
    JobSpec s = Spec(kind, id);
    s.spec["config"].merge_patch(config);
    return s;
  }

  // `spec` on another segment.
  static JobSpec OnSegment(JobSpec spec, const std::string& scene, const std::string& path) {
    spec.spec["segments"] = {{{"scene", scene}, {"path", path}}};
    spec.scenes = {scene};
    return spec;
  }

  static std::string root_;
};
std::string HandlersTest::root_;

const JobArtifact* Find(const JobResult& r, const std::string& name) {
  for (const auto& a : r.artifacts)
    if (a.name == name) return &a;
  return nullptr;
}

TEST_F(HandlersTest, CalibrateThenEvaluateAreConsistent) {
  TestContext cctx(root_ + "/scratch_cal");
  auto cal = RunCalibrate(Spec("calibrate", "j.c"), cctx);
  ASSERT_TRUE(cal.ok()) << cal.status();
  const JobArtifact* adapter = Find(*cal, "adapter.safetensors");
  ASSERT_NE(adapter, nullptr);
  EXPECT_EQ(adapter->scenes, std::vector<std::string>{"seg"});
  // The adapter carries its lineage and loads on its own base model only.
  auto file = SafetensorsFile::Open(adapter->path);
  ASSERT_TRUE(file.ok()) << file.status();
  auto cfg = RunConfig::FromJson(Config());
  EXPECT_EQ((*file)->metadata().at("run_config_sha256"), cfg->Hash());
  EXPECT_NE(std::find(cctx.stages.begin(), cctx.stages.end(), "train"), cctx.stages.end());
  bool has_coverage = false;
  for (const auto& m : cal->metrics)
    if (m.name == "pseudo_coverage") {
      has_coverage = true;
      EXPECT_GE(m.value, 0.0);
      EXPECT_LE(m.value, 1.0);
    }
  EXPECT_TRUE(has_coverage);
  // The segment has poses: the calibration frames' alignment is scored
  // against them (the geometry behind the pseudo-labels), in the metrics and
  // in the diagnostics alike.
  const JobArtifact* diag = Find(*cal, "calibrate_diagnostics.json");
  ASSERT_NE(diag, nullptr);
  const auto diag_json = nlohmann::json::parse(diag->bytes);
  ASSERT_TRUE(diag_json["scenes"][0].contains("align_ate_m")) << diag->bytes;
  int align_ates = 0;
  for (const auto& m : cal->metrics)
    if (m.name == "align_ate_m") {
      ++align_ates;
      EXPECT_EQ(m.variant, "calibration");
      EXPECT_DOUBLE_EQ(m.value, diag_json["scenes"][0]["align_ate_m"].get<double>());
      EXPECT_GE(m.value, 0.0);
    }
  EXPECT_EQ(align_ates, 1);
  EXPECT_GT(diag_json["scenes"][0]["align_ate_collapsed_m"].get<double>(), 0.0);

  JobSpec ev = Spec("evaluate", "j.e");
  ev.spec["calibrate_job"] = "j.c";
  ev.spec["inputs"] = {{"adapter", {{"path", adapter->path}}}};
  TestContext ectx(root_ + "/scratch_ev");
  auto res = RunEvaluate(ev, ectx);
  ASSERT_TRUE(res.ok()) << res.status();
  std::map<std::string, double> pre, calib;
  for (const auto& m : res->metrics) (m.variant == "pretrained" ? pre : calib)[m.name] = m.value;
  ASSERT_TRUE(calib.count("ate_m") && pre.count("ate_m") && calib.count("afe_pct") && calib.count("point_err"));
  // The stored ATE equals the one recomputed from the stored trajectory and GT.
  const JobArtifact* traj = Find(*res, "trajectory_calibrated.txt");
  const JobArtifact* gt = Find(*res, "trajectory_gt.txt");
  ASSERT_TRUE(traj && gt);
  auto est = eval::ParseTumTrajectory(traj->bytes);
  auto truth = eval::ParseTumTrajectory(gt->bytes);
  ASSERT_TRUE(est.ok() && truth.ok());
  std::vector<Eigen::Matrix4d> a, b;
  for (const auto& p : *est) a.push_back(p.world_from_cam);
  for (const auto& p : *truth) b.push_back(p.world_from_cam);
  auto ate = eval::ComputeAteFromPoses(a, b);
  ASSERT_TRUE(ate.ok());
  EXPECT_NEAR(ate->rmse, calib["ate_m"], 1e-6 + 1e-6 * calib["ate_m"]);
  // So do its split along and across the travel, and the step-length error.
  ASSERT_TRUE(calib.count("ate_along_m") && calib.count("ate_cross_m") && calib.count("step_err"));
  EXPECT_NEAR(ate->along_rmse, calib["ate_along_m"], 1e-6 + 1e-6 * calib["ate_m"]);
  EXPECT_NEAR(ate->cross_rmse, calib["ate_cross_m"], 1e-6 + 1e-6 * calib["ate_m"]);
  EXPECT_NEAR(ate->step_length_err, calib["step_err"], 1e-6);

  // A rerun takes the pretrained result from the cache, with the same numbers.
  TestContext ectx2(root_ + "/scratch_ev2");
  auto again = RunEvaluate(ev, ectx2);
  ASSERT_TRUE(again.ok()) << again.status();
  bool from_cache = false;
  for (const auto& l : ectx2.logs) from_cache |= l.find("from cache") != std::string::npos;
  EXPECT_TRUE(from_cache);
  for (const auto& m : again->metrics)
    if (m.variant == "pretrained") EXPECT_DOUBLE_EQ(m.value, pre[m.name]) << m.name;
}

TEST_F(HandlersTest, EvenCalibSamplingTakesEveryKthFrameOfTheSplit) {
  // 40 frames with calib_split 100 of 200: a calibration split of 20 frames;
  // 4 images from it are frames 0, 5, 10, 15 (random: a seeded sample).
  JobSpec spec = Spec("calibrate", "j.even");
  spec.spec["config"]["calib_split"] = 100;
  spec.spec["config"]["calib_sampling"] = "even";
  TestContext ctx(root_ + "/scratch_even");
  auto cal = RunCalibrate(spec, ctx);
  ASSERT_TRUE(cal.ok()) << cal.status();
  const JobArtifact* diag = Find(*cal, "calibrate_diagnostics.json");
  ASSERT_NE(diag, nullptr);
  EXPECT_EQ(nlohmann::json::parse(diag->bytes)["scenes"][0]["frames"], nlohmann::json({0, 5, 10, 15}));
}

TEST_F(HandlersTest, KeepByViewKeepsTheFractionOfEachViewsPixels) {
  // keep_fraction by "view": a quantile per view of the pairs, so view 2's
  // maps (the pairs' motion) get their share of labels however their
  // confidence compares with view 1's; by "scene", one quantile over both.
  auto coverage = [&](const std::string& keep_by) {
    JobSpec spec = Spec("calibrate", "j.keep." + keep_by);
    spec.spec["config"]["pseudo"] = {{"keep_fraction", 0.3}, {"keep_by", keep_by}};
    // Raw confidence as the weights' base (>= 1): no ties at weight 0.
    spec.spec["config"]["align"] = {{"conf_transform", "none"}};
    TestContext ctx(root_ + "/scratch_keep_" + keep_by);
    auto cal = RunCalibrate(spec, ctx);
    EXPECT_TRUE(cal.ok()) << cal.status();
    std::map<std::string, double> m;
    if (cal.ok())
      for (const auto& x : cal->metrics) m[x.name] = x.value;
    return m;
  };
  auto view = coverage("view");
  ASSERT_TRUE(view.count("pseudo_coverage_view1") && view.count("pseudo_coverage_view2"));
  EXPECT_NEAR(view["pseudo_coverage_view1"], 0.3, 0.02);
  EXPECT_NEAR(view["pseudo_coverage_view2"], 0.3, 0.02);
  EXPECT_NEAR(view["pseudo_coverage"], 0.3, 0.02);
  auto scene = coverage("scene");
  EXPECT_NEAR(scene["pseudo_coverage"], 0.3, 0.02);
  EXPECT_NEAR(scene["pseudo_coverage_view1"] + scene["pseudo_coverage_view2"], 0.6, 0.04);
  // The views' cutoffs differ unless both views score alike.
  EXPECT_NE(view["pseudo_cutoff"], view["pseudo_cutoff_view2"]);
  EXPECT_DOUBLE_EQ(scene["pseudo_cutoff"], scene["pseudo_cutoff_view2"]);
}

TEST_F(HandlersTest, GroundTruthPseudoLabelsNeedTheSegmentsDepth) {
  // The research upper bound trains on the segment's own geometry.
  JobSpec spec = SpecWith("calibrate", "j.gt", {{"pseudo", {{"source", "ground_truth"}, {"keep_fraction", 0.3}}}});
  TestContext ctx(root_ + "/scratch_gt");
  auto cal = RunCalibrate(spec, ctx);
  ASSERT_TRUE(cal.ok()) << cal.status();
  EXPECT_NE(Find(*cal, "adapter.safetensors"), nullptr);
  auto metrics = [](const JobResult& r) {
    std::map<std::string, double> m;
    for (const auto& x : r.metrics) m[x.name] = x.value;
    return m;
  };
  // ground_truth_all (DUSt3R-GT-FT) labels every pixel with ground truth, more
  // than the selection, and both report how good the method's labels are.
  spec.spec["config"]["pseudo"] = {{"source", "ground_truth_all"}, {"keep_fraction", 0.3}};
  spec.job = "j.gt_all";
  TestContext ctx_all(root_ + "/scratch_gt_all");
  auto all = RunCalibrate(spec, ctx_all);
  ASSERT_TRUE(all.ok()) << all.status();
  auto selected = metrics(*cal), everywhere = metrics(*all);
  EXPECT_GT(everywhere["pseudo_coverage"], selected["pseudo_coverage"] + 0.1);
  EXPECT_GT(everywhere["pseudo_coverage_view2"], 0.5);
  for (const char* name : {"label_err_view1_all", "label_err_view2_all", "pred_err_view1_all", "pred_err_view2_all"}) {
    ASSERT_TRUE(everywhere.count(name)) << name;
    EXPECT_GT(everywhere[name], 0.0) << name;
    EXPECT_DOUBLE_EQ(everywhere[name], selected[name]) << name << ": the same alignment, the same labels";
  }
  // Without depth it is a clear error naming the scene, not labels from nothing.
  fs::copy(root_ + "/seg", root_ + "/seg_nodepth", fs::copy_options::recursive);
  fs::remove_all(root_ + "/seg_nodepth/depth");
  auto refused = RunCalibrate(OnSegment(spec, "nodepth", root_ + "/seg_nodepth"), ctx);
  ASSERT_FALSE(refused.ok());
  EXPECT_EQ(refused.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(refused.status().message().find("nodepth"), std::string::npos) << refused.status();
  EXPECT_NE(refused.status().message().find("ground_truth"), std::string::npos) << refused.status();
}

TEST_F(HandlersTest, FineTuningUsesTheBaseModelsOwnAlphaUnlessTheConfigSetsOne) {
  // The same model saved with fleetcal_conf_alpha 2: calibrate's default
  // (train.loss_alpha 0) fine-tunes with that alpha, exactly as an explicit
  // loss_alpha 2 on the plain file does, and not as the 0.2 of a file that
  // names none.
  auto net = model::LoadModel(root_ + "/tiny.safetensors", root_ + "/tiny.json", "cpu");
  ASSERT_TRUE(net.ok()) << net.status();
  const std::string config_json = (*net)->config().ToJson();
  ASSERT_TRUE(model::SaveCheckpoint(**net, root_ + "/tiny_alpha2.safetensors",
                                    {{"dust3r_config", config_json}, {"fleetcal_conf_alpha", "2"}})
                  .ok());
  auto last_loss = [&](const std::string& weights, const nlohmann::json& train, const std::string& tag) {
    JobSpec spec = Spec("calibrate", "j.alpha." + tag);
    spec.spec["config"]["model"] = weights;
    spec.spec["config"]["train"] = train;
    // Labels on 30 % of the pixels, weighed by C itself (>= 1, so log C > 0
    // and the alpha term counts).
    spec.spec["config"]["pseudo"] = {{"keep_fraction", 0.3}};
    spec.spec["config"]["align"] = {{"conf_transform", "none"}};
    TestContext ctx(root_ + "/scratch_alpha_" + tag);
    auto cal = RunCalibrate(spec, ctx);
    EXPECT_TRUE(cal.ok()) << cal.status();
    double loss = NAN;
    if (cal.ok())
      for (const auto& x : cal->metrics)
        if (x.name == "train_loss_last") loss = x.value;
    return loss;
  };
  const double own = last_loss(root_ + "/tiny_alpha2.safetensors", {{"epochs", 1}}, "own");
  const double explicit2 = last_loss(root_ + "/tiny.safetensors", {{"epochs", 1}, {"loss_alpha", 2.0}}, "explicit");
  const double dust3r = last_loss(root_ + "/tiny.safetensors", {{"epochs", 1}}, "dust3r");
  ASSERT_TRUE(std::isfinite(own) && std::isfinite(explicit2) && std::isfinite(dust3r));
  EXPECT_NEAR(own, explicit2, 1e-4 * std::max(1.0, std::abs(own)));
  EXPECT_GT(std::abs(own - dust3r), 0.05) << "alpha 2 and 0.2 give the same loss";
  // A metadata value that is no positive number is an error naming it.
  ASSERT_TRUE(model::SaveCheckpoint(**net, root_ + "/tiny_alpha_bad.safetensors",
                                    {{"dust3r_config", config_json}, {"fleetcal_conf_alpha", "-1"}})
                  .ok());
  JobSpec bad = Spec("calibrate", "j.alpha.bad");
  bad.spec["config"]["model"] = root_ + "/tiny_alpha_bad.safetensors";
  TestContext ctx(root_ + "/scratch_alpha_bad");
  auto refused = RunCalibrate(bad, ctx);
  ASSERT_FALSE(refused.ok());
  EXPECT_NE(refused.status().message().find("fleetcal_conf_alpha"), std::string::npos) << refused.status();
}

TEST_F(HandlersTest, TheAlignConfigIsWhatTheJobsAlignerRuns) {
  // Each align field of the run config reaches the solver: the same job with
  // one field changed aligns differently (one short epoch of training: it is not
  // what is looked at).
  auto scene_diag = [&](const nlohmann::json& align, const std::string& tag) {
    JobSpec spec = Spec("calibrate", "j.align." + tag);
    spec.spec["config"]["align"] = align;
    spec.spec["config"]["train"] = {{"epochs", 1}};
    TestContext ctx(root_ + "/scratch_align_" + tag);
    auto cal = RunCalibrate(spec, ctx);
    EXPECT_TRUE(cal.ok()) << cal.status();
    const JobArtifact* diag = cal.ok() ? Find(*cal, "calibrate_diagnostics.json") : nullptr;
    return diag ? nlohmann::json::parse(diag->bytes)["scenes"][0] : nlohmann::json::object();
  };
  const auto def = scene_diag(nlohmann::json::object(), "default");
  ASSERT_TRUE(def.contains("align_iterations")) << def.dump();
  ASSERT_GT(def["align_iterations"].get<int>(), 2);
  // align.iterations caps the solver's outer iterations.
  const auto one = scene_diag({{"iterations", 1}}, "iterations");
  EXPECT_EQ(one["align_iterations"].get<int>(), 1);
  EXPECT_NE(one["align_loss"].get<double>(), def["align_loss"].get<double>());
  // align.reweight_every: Eq. 9 once at the start of the robust phase (and
  // after the solve) instead of every iteration gives other weights.
  const auto rare = scene_diag({{"reweight_every", 1000}}, "reweight");
  EXPECT_NE(rare["weight_mean_after"].get<double>(), def["weight_mean_after"].get<double>());
}

TEST(MakeAlignOptionsTest, TheJobsAlignerRunsOnTheConfigsDeviceAndThreads) {
  RunConfig c;
  c.threads = 3;
  c.device = "cpu";
  c.align.iterations = 17;
  c.align.reweight_every = 4;
  align::AlignOptions o = MakeAlignOptions(c);
  EXPECT_EQ(o.threads, 3);
  EXPECT_EQ(o.device, "cpu");
  EXPECT_EQ(o.max_iterations, 17);
  EXPECT_EQ(o.reweight_period, 4);
  // threads 0 is every core, device auto what torch sees: what the job's
  // torch work uses too (SetTorchThreads, ResolveDevice).
  c.threads = 0;
  c.device = "auto";
  o = MakeAlignOptions(c);
  EXPECT_EQ(o.threads, static_cast<int>(std::max(1u, std::thread::hardware_concurrency())));
  EXPECT_EQ(o.device, ResolveDevice("auto"));
  EXPECT_TRUE(o.Check().ok()) << o.Check();
}

TEST_F(HandlersTest, BadInputsArePermanentErrorsNamingTheThing) {
  TestContext ctx(root_ + "/scratch_bad");
  JobSpec s = Spec("calibrate", "j.bad");
  s.spec["segments"] = {{{"scene", "nope"}, {"path", root_ + "/does-not-exist"}}};
  auto r = RunCalibrate(s, ctx);
  ASSERT_FALSE(r.ok());
  EXPECT_FALSE(r.status().retryable());
  EXPECT_NE(r.status().message().find("nope"), std::string::npos) << r.status();

  JobSpec c = Spec("calibrate", "j.cfg");
  c.spec["config"]["lora"]["rank"] = -3;
  auto rc = RunCalibrate(c, ctx);
  ASSERT_FALSE(rc.ok());
  EXPECT_NE(rc.status().message().find("lora.rank"), std::string::npos);

  JobSpec e = Spec("evaluate", "j.noadapter");
  auto re = RunEvaluate(e, ctx);
  ASSERT_FALSE(re.ok());
  EXPECT_NE(re.status().message().find("adapter"), std::string::npos);

  TestContext cancelled(root_ + "/scratch_cancel");
  cancelled.cancel = true;
  auto rx = RunCalibrate(Spec("calibrate", "j.x"), cancelled);
  ASSERT_FALSE(rx.ok());
  EXPECT_EQ(rx.status().code(), StatusCode::kCancelled);
}

TEST_F(HandlersTest, KnownFocalIsTheSegmentsIntrinsicsAndEvaluateReportsAteButNoAfe) {
  const nlohmann::json known = {{"align", {{"focal", "known"}}}};
  JobSpec cal_spec = SpecWith("calibrate", "j.known.c", known);
  TestContext cctx(root_ + "/scratch_known_cal");
  auto cal = RunCalibrate(cal_spec, cctx);
  ASSERT_TRUE(cal.ok()) << cal.status();
  const JobArtifact* adapter = Find(*cal, "adapter.safetensors");
  ASSERT_NE(adapter, nullptr);
  JobSpec ev = SpecWith("evaluate", "j.known.e", known);
  ev.spec["calibrate_job"] = "j.known.c";
  ev.spec["inputs"] = {{"adapter", {{"path", adapter->path}}}};
  TestContext ectx(root_ + "/scratch_known_ev");
  auto res = RunEvaluate(ev, ectx);
  ASSERT_TRUE(res.ok()) << res.status();
  // The aligned focal of every test frame is the segment's fx at the model's size.
  auto seg = data::ReadSegment(root_ + "/seg");
  ASSERT_TRUE(seg.ok() && seg->intrinsics);
  auto cfg = RunConfig::FromJson(ev.spec["config"]);
  ASSERT_TRUE(cfg.ok()) << cfg.status();
  auto views = LoadViews(*seg, TestPositions(seg->frames.size(), *cfg), 64, 16);
  ASSERT_TRUE(views.ok()) << views.status();
  const JobArtifact* cameras = Find(*res, "cameras_calibrated.json");
  ASSERT_NE(cameras, nullptr);
  auto rec = eval::ParseReconstruction(cameras->bytes);
  ASSERT_TRUE(rec.ok()) << rec.status();
  ASSERT_EQ(rec->views.size(), views->gt_focal.size());
  for (size_t k = 0; k < rec->views.size(); ++k) {
    EXPECT_EQ(rec->views[k].focal, views->gt_focal[k]) << "view " << k;
    EXPECT_EQ(rec->views[k].image_name, fs::path(seg->frames[views->positions[k]].image_path).filename().string());
  }
  std::map<std::string, std::map<std::string, double>> m;
  for (const auto& x : res->metrics) m[x.variant][x.name] = x.value;
  for (const char* variant : {"pretrained", "calibrated"}) {
    EXPECT_TRUE(m[variant].count("ate_m")) << variant;
    EXPECT_FALSE(m[variant].count("afe_pct")) << variant << ": a known focal's AFE is no result";
  }
  EXPECT_EQ(nlohmann::json::parse(Find(*res, "evaluate_diagnostics.json")->bytes)["focal"], "known");

  // A segment without intrinsics: a clear error naming the scene and segment.
  fs::copy(root_ + "/seg", root_ + "/seg_nointr", fs::copy_options::recursive);
  auto meta = nlohmann::json::parse(*ReadFile(root_ + "/seg_nointr/meta.json"));
  meta.erase("intrinsics");
  ASSERT_TRUE(WriteFileAtomic(root_ + "/seg_nointr/meta.json", meta.dump()).ok());
  auto refused = RunCalibrate(OnSegment(cal_spec, "nointr", root_ + "/seg_nointr"), cctx);
  ASSERT_FALSE(refused.ok());
  EXPECT_EQ(refused.status().code(), StatusCode::kInvalidArgument);
  for (const std::string& name : {std::string("scene nointr"), root_ + "/seg_nointr", std::string("intrinsics")})
    EXPECT_NE(refused.status().message().find(name), std::string::npos) << refused.status();
}

}  // namespace
}  // namespace fleetcal::jobs
