// The training and probe pairs of the base model: compact frames are the
// jobs' own pre-processed frames, a pair's targets put view 2 where its camera
// is, the motion-blind reference does not, and the gap sampler draws what it
// says.
#include "tools/pretrain_pairs.h"

#include <gtest/gtest.h>

#include <map>
#include <numeric>

#include "jobs/data/segment.h"
#include "jobs/data/synth.h"
#include "jobs/handlers/handlers_test_util.h"
#include "jobs/handlers/pipeline.h"

namespace fleetcal::tools {
namespace {

class PretrainPairsTest : public testing::Test {
 protected:
  static void SetUpTestSuite() {
    root_ = jobs::testutil::MakeSuiteRoot("pretrain_pairs_test");
    data::SynthOptions so = jobs::testutil::SmallSynthOptions();
    so.frames = 24;
    so.width = 128;
    so.height = 96;
    ASSERT_TRUE(data::WriteSynthSegment(root_ + "/seg", "day-x", 7, so).ok());
  }
  static void TearDownTestSuite() { jobs::testutil::RemoveSuiteRoot(root_); }
  // The suite's segment at 64x48, as the probes read it.
  static void LoadSegment(std::vector<CompactSegment>* segs) {
    auto seg = LoadCompactSegment(root_ + "/seg", 64, 16, {});
    ASSERT_TRUE(seg.ok()) << seg.status();
    segs->assign(1, *seg);
  }
  static model::Dust3rConfig ProbeModelConfig() {
    model::Dust3rConfig c = jobs::testutil::TinyModelConfig();
    c.img_size_h = 48;
    return c;
  }
  static std::string root_;
};
std::string PretrainPairsTest::root_;

TEST_F(PretrainPairsTest, CompactFramesAreTheJobsPreprocessedFrames) {
  auto seg = LoadCompactSegment(root_ + "/seg", 64, 16, {});
  ASSERT_TRUE(seg.ok()) << seg.status();
  ASSERT_EQ(seg->frames.size(), 24u);
  auto raw = data::ReadSegment(root_ + "/seg");
  ASSERT_TRUE(raw.ok());
  auto views = jobs::LoadViews(*raw, {3, 4}, 64, 16);
  ASSERT_TRUE(views.ok()) << views.status();
  const CompactFrame& f = seg->frames[3];
  EXPECT_EQ(f.rgb.cols, 64);
  EXPECT_EQ(f.rgb.rows, 48);
  EXPECT_EQ(cv::norm(f.rgb, views->rgb[0], cv::NORM_INF), 0);
  cv::Mat metres;
  f.depth_mm.convertTo(metres, CV_32F, 1e-3);
  EXPECT_LT(cv::norm(metres, views->gt_depth[0], cv::NORM_INF), 1e-6);
  EXPECT_DOUBLE_EQ(seg->focal, views->gt_focal[0]);
  EXPECT_TRUE(f.world_from_cam.isApprox(views->gt_world_from_cam[0]));
  // Without depth there is nothing to train on: a clear error naming the segment.
  auto missing = LoadCompactSegment(root_ + "/nowhere", 64, 16, {});
  EXPECT_FALSE(missing.ok());
}

TEST_F(PretrainPairsTest, AFrameWindowReadsThoseFramesOnly) {
  auto all = LoadCompactSegment(root_ + "/seg", 64, 16, {});
  ASSERT_TRUE(all.ok()) << all.status();
  auto late = LoadCompactSegment(root_ + "/seg", 64, 16, {20, 0});
  ASSERT_TRUE(late.ok()) << late.status();
  ASSERT_EQ(late->frames.size(), 4u);
  EXPECT_EQ(cv::norm(late->frames[0].rgb, all->frames[20].rgb, cv::NORM_INF), 0);
  EXPECT_TRUE(late->frames[3].world_from_cam.isApprox(all->frames[23].world_from_cam));
  auto middle = LoadCompactSegment(root_ + "/seg", 64, 16, {5, 3});
  ASSERT_TRUE(middle.ok()) << middle.status();
  ASSERT_EQ(middle->frames.size(), 3u);
  EXPECT_EQ(cv::norm(middle->frames[2].rgb, all->frames[7].rgb, cv::NORM_INF), 0);
  // A window with fewer than two frames is refused, naming the segment.
  auto past_the_end = LoadCompactSegment(root_ + "/seg", 64, 16, {23, 0});
  ASSERT_FALSE(past_the_end.ok());
  EXPECT_NE(past_the_end.status().message().find(root_ + "/seg"), std::string::npos) << past_the_end.status();
}

TEST_F(PretrainPairsTest, TargetsPutViewTwoInViewOnesFrameAndTheMotionBlindReferenceDoesNot) {
  auto seg = LoadCompactSegment(root_ + "/seg", 64, 16, {});
  ASSERT_TRUE(seg.ok()) << seg.status();
  std::vector<CompactSegment> segs = {*seg};
  PairBatch same = MakePairBatch(segs, {{0, 5, 5}}, torch::kCPU);
  // A frame paired with itself: both views and the reference coincide.
  EXPECT_TRUE(torch::allclose(same.target.pts1, same.target.pts2));
  EXPECT_TRUE(torch::allclose(same.target.pts2, same.pts2_no_motion));
  PairBatch moved = MakePairBatch(segs, {{0, 2, 12}}, torch::kCPU);
  ASSERT_EQ(moved.img1.sizes(), (std::vector<int64_t>{1, 3, 48, 64}));
  // The camera drives forward (+z) 0.5-1.5 m a frame: view 2's points, seen
  // from view 1, are that much farther away than in view 2's own frame.
  auto mask = moved.target.mask2[0];
  auto dz = (moved.target.pts2[0].select(-1, 2) - moved.pts2_no_motion[0].select(-1, 2)).masked_select(mask);
  const Eigen::Matrix4d rel = segs[0].frames[2].world_from_cam.inverse() * segs[0].frames[12].world_from_cam;
  EXPECT_NEAR(dz.median().item<double>(), rel(2, 3), 0.3);
  EXPECT_GT(rel(2, 3), 4.0);
  // The perfect prediction scores 0, the motion-blind one does not.
  auto perfect = train::PairRegressionErrors(moved.target.pts1, moved.target.pts2, moved.target);
  auto blind = train::PairRegressionErrors(moved.target.pts1, moved.pts2_no_motion, moved.target);
  EXPECT_LT(perfect.max().item<double>(), 1e-6);
  // (Eq. 12 scales both views by one factor, so the missing motion shows in
  // view 1's error too.)
  EXPECT_GT(blind[0][1].item<double>(), 0.05);
  EXPECT_GT(blind[0][0].item<double>(), 0.0);
}

TEST_F(PretrainPairsTest, MotionBlindErrorGrowsWithTheGapAndEachGapGetsItsPairs) {
  std::vector<CompactSegment> segs;
  ASSERT_NO_FATAL_FAILURE(LoadSegment(&segs));
  model::Dust3rImpl net(ProbeModelConfig());
  auto rows = MeasureAtGaps(net, segs, {1, 8, 20}, 5, PairOrder::kRandom, 2, torch::kCPU);
  ASSERT_EQ(rows.size(), 3u);
  for (const auto& r : rows) EXPECT_EQ(r.pairs, 5) << "gap " << r.gap;
  EXPECT_LT(rows[0].view2_no_motion, rows[1].view2_no_motion);
  EXPECT_LT(rows[1].view2_no_motion, rows[2].view2_no_motion);
  EXPECT_TRUE(net.is_training()) << "measuring must leave the model's mode as it was";
  // A gap longer than every segment has no pairs.
  EXPECT_EQ(MeasureAtGaps(net, segs, {30}, 5, PairOrder::kRandom, 2, torch::kCPU)[0].pairs, 0);
}

TEST_F(PretrainPairsTest, PartnerSpreadIsZeroForOnePartnerAndMeasuresHowViewOneDependsOnIt) {
  std::vector<CompactSegment> segs;
  ASSERT_NO_FATAL_FAILURE(LoadSegment(&segs));
  model::Dust3rImpl net(ProbeModelConfig());
  // The same partner twice: the same prediction, nothing to fuse.
  const PartnerSpread same = MeasurePartnerSpread(net, segs, 8, 8, 4, 2, torch::kCPU);
  EXPECT_EQ(same.pairs, 4);
  EXPECT_NEAR(same.spread, 0.0, 1e-6);
  EXPECT_GT(same.error, 0.01);
  // Another partner: an untrained model's cross-attention moves view 1's map.
  const PartnerSpread other = MeasurePartnerSpread(net, segs, 1, 8, 4, 2, torch::kCPU);
  EXPECT_EQ(other.pairs, 4);
  EXPECT_GT(other.spread, 1e-4);
  EXPECT_TRUE(net.is_training()) << "measuring must leave the model's mode as it was";
}

TEST(PairOrderTest, TimeOrderPutsTheEarlierFrameFirstAndRandomOrderBoth) {
  CompactSegment s;
  s.frames.resize(30);
  std::vector<CompactSegment> segs = {s};
  std::mt19937_64 rng(3);
  GapSampler gaps{1, 10, 0.0};
  int reversed = 0;
  for (int k = 0; k < 400; ++k) {
    EXPECT_LT(SamplePair(segs, gaps, PairOrder::kTime, rng).gap(), 11);
    PairRef t = SamplePair(segs, gaps, PairOrder::kTime, rng);
    EXPECT_LT(t.first, t.second);
    PairRef r = SamplePair(segs, gaps, PairOrder::kRandom, rng);
    reversed += r.first > r.second;
  }
  EXPECT_GT(reversed, 150);
  EXPECT_LT(reversed, 250);
  for (const PairRef& p : FixedPairsAtGap(segs, 7, 20, PairOrder::kTime, 1)) EXPECT_EQ(p.second - p.first, 7);
  int fixed_reversed = 0;
  for (const PairRef& p : FixedPairsAtGap(segs, 7, 20, PairOrder::kRandom, 1)) fixed_reversed += p.first > p.second;
  EXPECT_EQ(fixed_reversed, 10);
  EXPECT_FALSE(ParsePairOrder("backwards").ok());
}

TEST(GapSamplerTest, DrawsWithinBoundsWeightedByThePower) {
  std::mt19937_64 rng(1);
  GapSampler uniform{1, 20, 0.0}, linear{1, 20, 1.0};
  std::map<int, int> u, l;
  double mean_u = 0, mean_l = 0;
  for (int k = 0; k < 20000; ++k) {
    int a = uniform.Sample(rng, 100), b = linear.Sample(rng, 100);
    ASSERT_GE(a, 1);
    ASSERT_LE(a, 20);
    ASSERT_GE(b, 1);
    ASSERT_LE(b, 20);
    mean_u += a / 20000.0;
    mean_l += b / 20000.0;
  }
  EXPECT_NEAR(mean_u, 10.5, 0.2);                // uniform on 1..20
  EXPECT_NEAR(mean_l, 2870.0 / 210.0, 0.2);      // sum d^2 / sum d
  for (int k = 0; k < 100; ++k) EXPECT_LE(linear.Sample(rng, 6), 6);  // capped by the segment
  EXPECT_FALSE((GapSampler{0, 5, 1.0}).Check().ok());
  EXPECT_FALSE((GapSampler{6, 5, 1.0}).Check().ok());
  EXPECT_FALSE((GapSampler{1, 5, -1.0}).Check().ok());
  EXPECT_TRUE((GapSampler{1, 25, 1.0}).Check().ok());
}

}  // namespace
}  // namespace fleetcal::tools
