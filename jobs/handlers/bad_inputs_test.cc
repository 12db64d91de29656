// Bad inputs through the calibrate and evaluate handlers: truncated
// and corrupt images, a segment with too few frames, frames of mixed sizes, a
// model whose predictions are infinite or NaN, and an adapter input that is not
// an adapter. Each must come back as a Status that names the thing (scene,
// file) and says it is permanent (another attempt would fail the same way),
// never as a crash or an exception. The model is tiny and untrained: these
// tests are about errors, not accuracy.
#include <gtest/gtest.h>

#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <sstream>

#include <opencv2/imgcodecs.hpp>

#include "common/fs.h"
#include "jobs/data/synth.h"
#include "jobs/handlers/handlers.h"
#include "jobs/handlers/handlers_test_util.h"
#include "jobs/model/dust3r.h"

namespace fleetcal::jobs {
namespace {

namespace fs = std::filesystem;

class QuietContext : public JobContext {
 public:
  explicit QuietContext(std::string dir) : dir_(std::move(dir)) { (void)MakeDirs(dir_); }
  void Progress(const std::string&, double) override {}
  void Log(const std::string&) override {}
  bool cancelled() const override { return false; }
  const std::string& scratch_dir() const override { return dir_; }

 private:
  std::string dir_;
};

class BadInputsTest : public testing::Test {
 protected:
  static void TearDownTestSuite() { testutil::RemoveSuiteRoot(root_); }
  static void SetUpTestSuite() {
    root_ = testutil::MakeSuiteRoot("bad_inputs_test");
    data::SynthOptions so = testutil::SmallSynthOptions();
    ASSERT_TRUE(data::WriteSynthSegment(root_ + "/good", "good", 3, so).ok());
    model::Dust3rConfig c = testutil::TinyModelConfig();
    ASSERT_TRUE(c.Check().ok());
    torch::manual_seed(0);
    auto net = std::make_shared<model::Dust3rImpl>(c);
    net->eval();
    ASSERT_TRUE(model::SaveCheckpoint(*net, root_ + "/tiny.safetensors", {{"dust3r_config", c.ToJson()}}).ok());
    // The same model with head weights near the float maximum: finite weights
    // (the loader accepts them) whose predictions overflow to inf and NaN.
    {
      torch::NoGradGuard no_grad;
      for (auto& p : net->named_parameters()) {
        if (p.key().find("head") != std::string::npos) p.value().fill_(3e38);
      }
    }
    ASSERT_TRUE(model::SaveCheckpoint(*net, root_ + "/overflow.safetensors", {{"dust3r_config", c.ToJson()}}).ok());
  }

  // `model`: a checkpoint of SetUpTestSuite, or "shipped" for the project's
  // tiny pretrained model (an untrained one gives no usable geometry to align).
  static nlohmann::json Config(const std::string& model = "tiny") {
    nlohmann::json c = {{"calib_split", 20},
            {"calib_images", 3},
            {"threads", 1},
            {"device", "cpu"},
            {"lora", {{"rank", 2}, {"alpha", 2}}},
            // The top 30 % by weight: an untrained model's confidence never
            // reaches the paper's absolute cutoff.
            {"pseudo", {{"keep_fraction", 0.3}}},
            {"train", {{"epochs", 1}}},
            {"eval", {{"every", 4}, {"max_frames", 3}}}};
    if (model != "shipped") c["model"] = root_ + "/" + model + ".safetensors";
    return c;
  }
  static JobSpec Spec(const std::string& kind, const std::string& segment, const std::string& model = "tiny") {
    JobSpec s;
    s.job = "j." + kind + "." + segment;
    s.attempt = 1;
    s.kind = kind;
    s.scenes = {segment};
    s.spec = {{"run", "r1"},
              {"segments", {{{"scene", segment}, {"path", root_ + "/" + segment}}}},
              {"config", Config(model)},
              {"calibrate_job", "j.calibrate." + segment}};
    if (kind == "evaluate") s.spec["inputs"] = {{"adapter", {{"path", root_ + "/not-an-adapter.bin"}}}};
    return s;
  }
  // A copy of the good segment to damage.
  static std::string CopyOfGood(const std::string& name) {
    const std::string dir = root_ + "/" + name;
    fs::remove_all(dir);
    fs::copy(root_ + "/good", dir, fs::copy_options::recursive);
    return dir;
  }
  static std::vector<fs::path> Images(const std::string& dir) {
    std::vector<fs::path> out;
    for (const auto& e : fs::directory_iterator(dir + "/images")) out.push_back(e.path());
    std::sort(out.begin(), out.end());
    return out;
  }
  // Runs `kind` on `segment` and expects a permanent failure whose message
  // holds every one of `needles`.
  static void ExpectPermanentFailure(const std::string& kind, const std::string& segment,
                                     const std::vector<std::string>& needles,
                                     const std::string& model = "tiny") {
    QuietContext ctx(root_ + "/scratch/" + kind + "." + segment);
    JobSpec spec = Spec(kind, segment, model);
    StatusOr<JobResult> r = Internal("not run");
    try {
      r = kind == "calibrate" ? RunCalibrate(spec, ctx) : RunEvaluate(spec, ctx);
    } catch (const std::exception& e) {
      FAIL() << kind << " on " << segment << " threw instead of returning a Status: " << e.what();
    }
    ASSERT_FALSE(r.ok()) << kind << " on " << segment << " succeeded";
    EXPECT_FALSE(r.status().retryable()) << r.status();
    for (const auto& n : needles) EXPECT_NE(r.status().message().find(n), std::string::npos) << r.status();
  }

  static std::string root_;
};
std::string BadInputsTest::root_;

TEST_F(BadInputsTest, TheGoodSegmentCalibrates) {
  // The baseline the damaged copies differ from: without it, the failures
  // below could come from anything.
  QuietContext ctx(root_ + "/scratch/good");
  auto r = RunCalibrate(Spec("calibrate", "good"), ctx);
  ASSERT_TRUE(r.ok()) << r.status();
}

TEST_F(BadInputsTest, TruncatedImageFailsPermanentlyNamingTheFile) {
  const std::string dir = CopyOfGood("truncated");
  const fs::path victim = Images(dir)[1];
  fs::resize_file(victim, fs::file_size(victim) / 2);
  for (const char* kind : {"calibrate", "evaluate"}) {
    ExpectPermanentFailure(kind, "truncated", {"truncated", victim.filename().string()});
  }
}

TEST_F(BadInputsTest, CorruptImageBodyFailsPermanently) {
  // Header and end marker intact (the cheap file check passes), pixels garbage:
  // only the decoder can tell.
  const std::string dir = CopyOfGood("corrupt");
  for (const fs::path& p : Images(dir)) {
    std::string bytes = *ReadFile(p.string());
    for (size_t i = 40; i + 16 < bytes.size(); ++i) bytes[i] = static_cast<char>(i * 97);
    ASSERT_TRUE(WriteFileAtomic(p.string(), bytes).ok());
  }
  for (const char* kind : {"calibrate", "evaluate"}) {
    ExpectPermanentFailure(kind, "corrupt", {"cannot decode", "/corrupt/images/"});
  }
}

TEST_F(BadInputsTest, SegmentWithTooFewFramesFailsPermanently) {
  const std::string dir = CopyOfGood("short");
  auto images = Images(dir);
  for (size_t i = 1; i < images.size(); ++i) {
    fs::remove(images[i]);
    fs::remove(fs::path(dir) / "depth" / images[i].filename());
  }
  // poses.txt keeps its comments and frame 0's line.
  std::istringstream poses(*ReadFile(dir + "/poses.txt"));
  std::string kept, line;
  while (std::getline(poses, line)) {
    if (line.empty() || line[0] == '#' || line.rfind("0 ", 0) == 0) kept += line + "\n";
  }
  ASSERT_TRUE(WriteFileAtomic(dir + "/poses.txt", kept).ok());
  ExpectPermanentFailure("calibrate", "short", {"short", "too few"});
  ExpectPermanentFailure("evaluate", "short", {"short"});
}

TEST_F(BadInputsTest, ImagesOfMixedSizesFailPermanentlyNamingTheFile) {
  const std::string dir = CopyOfGood("mixed");
  const fs::path victim = Images(dir)[2];
  cv::Mat small(24, 32, CV_8UC3, cv::Scalar(10, 200, 30));
  ASSERT_TRUE(cv::imwrite(victim.string(), small));
  for (const char* kind : {"calibrate", "evaluate"}) {
    ExpectPermanentFailure(kind, "mixed", {victim.filename().string()});
  }
}

TEST_F(BadInputsTest, InfiniteOrNanPredictionsFailPermanently) {
  for (const char* kind : {"calibrate", "evaluate"}) {
    ExpectPermanentFailure(kind, "good", {"good", "NaN or infinite"}, "overflow");
  }
}

TEST_F(BadInputsTest, ASelectionThatKeepsTooFewLabelsFailsPermanentlyNamingTheNumbers) {
  // A cutoff no pixel passes, and a top fraction below the floor of labels a
  // scene needs: either would fine-tune on (almost) nothing and store the base
  // model as an adapter. The job fails instead, naming the scene, how many
  // pixels it considered and kept, and the threshold that did it.
  const int64_t considered = 2 * 6 * 64 * 48;  // 3 images: 6 ordered pairs of two 64x48 maps
  struct Case {
    nlohmann::json pseudo;
    std::vector<std::string> needles;
  };
  for (const Case& c : std::vector<Case>{
           {{{"cutoff", 1e9}}, {"kept 0 of " + std::to_string(considered), "pseudo.cutoff 1000000000"}},
           {{{"keep_fraction", 1e-4}}, {"of " + std::to_string(considered), "pseudo.keep_fraction 0.0001"}}}) {
    JobSpec spec = Spec("calibrate", "good");
    spec.spec["config"]["pseudo"] = c.pseudo;
    spec.job = "j.calibrate.fewlabels";
    QuietContext ctx(root_ + "/scratch/fewlabels");
    auto r = RunCalibrate(spec, ctx);
    ASSERT_FALSE(r.ok()) << c.pseudo.dump() << " trained on too few labels";
    EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument) << r.status();
    EXPECT_FALSE(r.status().retryable()) << r.status();
    for (const std::string& n : c.needles) EXPECT_NE(r.status().message().find(n), std::string::npos) << r.status();
    EXPECT_NE(r.status().message().find("scene good"), std::string::npos) << r.status();
    EXPECT_NE(r.status().message().find("pixels considered"), std::string::npos) << r.status();
    EXPECT_FALSE(fs::exists(root_ + "/scratch/fewlabels/adapter.safetensors")) << "an adapter was written";
  }
  // The same job with the suite's top 30 % trains (TheGoodSegmentCalibrates):
  // the threshold, not the segment, is what refused the two above.
}

TEST_F(BadInputsTest, AnAdapterInputThatIsNotAnAdapterFailsPermanently) {
  std::ofstream(root_ + "/not-an-adapter.bin") << "these bytes are no safetensors file";
  ExpectPermanentFailure("evaluate", "good", {"adapter", "j.calibrate.good"}, "shipped");
}

}  // namespace
}  // namespace fleetcal::jobs
