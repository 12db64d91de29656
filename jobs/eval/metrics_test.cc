#include "jobs/eval/metrics.h"

#include <cmath>
#include <limits>

#include <gtest/gtest.h>

namespace fleetcal::eval {
namespace {

std::vector<Eigen::Vector3d> Path() {
  std::vector<Eigen::Vector3d> p;
  for (int k = 0; k < 8; ++k) p.emplace_back(0.3 * k, 0.1 * std::sin(k), 1.0 * k + 0.05 * k * k);
  return p;
}

TEST(AteTest, ZeroForTrajectoryEqualToTruthUpToSimilarity) {
  const auto gt = Path();
  Sim3d s;
  s.scale = 0.37;
  s.rotation = ExpSO3(Eigen::Vector3d(0.4, -1.1, 0.3));
  s.translation = Eigen::Vector3d(5, -2, 1);
  std::vector<Eigen::Vector3d> est;
  for (const auto& p : gt) est.push_back(s * p);
  auto ate = ComputeAte(est, gt);
  ASSERT_TRUE(ate.ok()) << ate.status();
  EXPECT_LT(ate->rmse, 1e-9);
  EXPECT_NEAR(ate->gt_from_est.scale, 1.0 / 0.37, 1e-9);
}

TEST(AteTest, MatchesHandComputedValueForKnownPerturbation) {
  // Square in the xy-plane; the estimate lifts opposite corners by +-d. By
  // symmetry the best similarity has R = I, t = 0 and s = 2 / (2 + d^2), so every
  // corner is off by sqrt(2 (1 - s)^2 + s^2 d^2); for d = 1 that is sqrt(2/3).
  const std::vector<Eigen::Vector3d> gt = {{1, 1, 0}, {-1, -1, 0}, {1, -1, 0}, {-1, 1, 0}};
  const std::vector<Eigen::Vector3d> est = {{1, 1, 1}, {-1, -1, 1}, {1, -1, -1}, {-1, 1, -1}};
  auto ate = ComputeAte(est, gt);
  ASSERT_TRUE(ate.ok()) << ate.status();
  EXPECT_NEAR(ate->rmse, std::sqrt(2.0 / 3.0), 1e-12);
  EXPECT_NEAR(ate->gt_from_est.scale, 2.0 / 3.0, 1e-12);
}

TEST(AteTest, SplitsTheResidualsAlongAndAcrossTheTravelAndMeasuresTheSteps) {
  // The square of the test above: the aligned estimate is 2/3 of it, so the
  // residuals are (-+1/3, -+1/3, +-2/3). The travel (first to last true
  // centre) is -x: 1/3 of each residual is along it. The true steps are
  // 2 sqrt 2, 2 and 2 sqrt 2; the aligned ones 4 sqrt 2 / 3 each.
  const std::vector<Eigen::Vector3d> gt = {{1, 1, 0}, {-1, -1, 0}, {1, -1, 0}, {-1, 1, 0}};
  const std::vector<Eigen::Vector3d> est = {{1, 1, 1}, {-1, -1, 1}, {1, -1, -1}, {-1, 1, -1}};
  auto ate = ComputeAte(est, gt);
  ASSERT_TRUE(ate.ok()) << ate.status();
  EXPECT_NEAR(ate->along_rmse, 1.0 / 3.0, 1e-12);
  EXPECT_NEAR(ate->cross_rmse, std::sqrt(5.0) / 3.0, 1e-12);
  EXPECT_NEAR(ate->step_length_err, (2.0 / 3.0 + 1.0 - 2.0 * std::sqrt(2.0) / 3.0) / 3.0, 1e-12);
  // A straight drive whose estimate gets the spacing wrong: all along-track.
  std::vector<Eigen::Vector3d> line, spaced;
  for (double z : {0.0, 1.0, 2.0, 3.0}) line.emplace_back(0, 0, z);
  for (double z : {0.0, 1.5, 2.0, 3.0}) spaced.emplace_back(0, 0, z);
  auto drive = ComputeAte(spaced, line);
  ASSERT_TRUE(drive.ok()) << drive.status();
  EXPECT_GT(drive->rmse, 0.05);
  EXPECT_NEAR(drive->along_rmse, drive->rmse, 1e-12);
  EXPECT_NEAR(drive->cross_rmse, 0.0, 1e-12);
  EXPECT_GT(drive->step_length_err, 0.2);
  // No travel: no direction to split along.
  auto still = ComputeAte(est, {{1, 1, 0}, {-1, -1, 0}, {1, -1, 0}, {1, 1, 0}});
  ASSERT_TRUE(still.ok()) << still.status();
  EXPECT_TRUE(std::isnan(still->along_rmse));
}

TEST(AteTest, CollinearTrajectoryAndBadInput) {
  std::vector<Eigen::Vector3d> gt, est;
  for (int k = 0; k < 5; ++k) {
    gt.emplace_back(0, 0, k);
    est.emplace_back(2.0 * k, 1, 0);  // same line, other direction and scale
  }
  auto ate = ComputeAte(est, gt);
  ASSERT_TRUE(ate.ok()) << ate.status();
  EXPECT_LT(ate->rmse, 1e-9);
  EXPECT_FALSE(ComputeAte({gt[0]}, {gt[0]}).ok());
  EXPECT_FALSE(ComputeAte(est, {gt[0], gt[1]}).ok());
  est[2].x() = std::numeric_limits<double>::quiet_NaN();
  EXPECT_FALSE(ComputeAte(est, gt).ok());
}

TEST(AteTest, FromPosesUsesCameraCentres) {
  const auto gt = Path();
  std::vector<Eigen::Matrix4d> a, b;
  for (const auto& p : gt) {
    Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
    m.topRightCorner<3, 1>() = p;
    a.push_back(m);
    m.topLeftCorner<3, 3>() = ExpSO3(Eigen::Vector3d(0.1, 0.2, 0.3));  // rotations do not matter
    m.topRightCorner<3, 1>() = 2.0 * p;
    b.push_back(m);
  }
  auto ate = ComputeAteFromPoses(b, a);
  ASSERT_TRUE(ate.ok());
  EXPECT_LT(ate->rmse, 1e-9);
}

TEST(AteTest, CollapsedIsTheAteOfAOnePointEstimate) {
  // Centres 0, 1, ..., 4 m along z: RMS distance from the mean (2 m) is sqrt(2).
  std::vector<Eigen::Vector3d> gt;
  for (int k = 0; k < 5; ++k) gt.emplace_back(0, 0, k);
  EXPECT_NEAR(CollapsedAte(gt), std::sqrt(2.0), 1e-12);
  // Translation does not matter, the spread does.
  for (auto& p : gt) p = 3.0 * p + Eigen::Vector3d(5, -1, 2);
  EXPECT_NEAR(CollapsedAte(gt), 3.0 * std::sqrt(2.0), 1e-12);
  EXPECT_TRUE(std::isnan(CollapsedAte({})));
}

TEST(FocalErrorTest, MeanRelative) {
  auto e = MeanRelativeFocalError({110, 90, 100}, {100, 100, 100});
  ASSERT_TRUE(e.ok());
  EXPECT_NEAR(*e, (0.1 + 0.1 + 0.0) / 3, 1e-12);
  EXPECT_FALSE(MeanRelativeFocalError({1, 2}, {1}).ok());
  EXPECT_FALSE(MeanRelativeFocalError({1}, {0}).ok());
}

TEST(RotationErrorTest, GaugeFreeAndMeasuresPerturbation) {
  std::vector<Eigen::Matrix4d> gt(3, Eigen::Matrix4d::Identity()), est;
  gt[1].topLeftCorner<3, 3>() = ExpSO3(Eigen::Vector3d(0, 0.3, 0));
  gt[2].topLeftCorner<3, 3>() = ExpSO3(Eigen::Vector3d(0.2, 0, 0.1));
  const Eigen::Matrix3d world = ExpSO3(Eigen::Vector3d(1, 2, 3));
  for (auto m : gt) {
    m.topLeftCorner<3, 3>() = world * m.topLeftCorner<3, 3>();
    est.push_back(m);
  }
  auto same = RelativeRotationError(est, gt);
  ASSERT_TRUE(same.ok());
  EXPECT_LT(same->max_deg, 1e-6);
  // Rotate camera 2 by 2 degrees: pairs (0,2),(2,0),(1,2),(2,1) are off by 2 deg.
  est[2].topLeftCorner<3, 3>() = est[2].topLeftCorner<3, 3>() * ExpSO3(Eigen::Vector3d(0, 0, 2 * M_PI / 180));
  auto off = RelativeRotationError(est, gt);
  ASSERT_TRUE(off.ok());
  EXPECT_NEAR(off->max_deg, 2.0, 1e-6);
  EXPECT_NEAR(off->mean_deg, 2.0 * 4 / 6, 1e-6);
}

TEST(PairwisePointErrorTest, ScaleInvariantAndHandValue) {
  const std::vector<float> gt_i = {1, 0, 0}, gt_j = {-1, 0, 0};
  auto same = PairwisePointError({3, 0, 0}, {-3, 0, 0}, gt_i, gt_j, {}, {});
  ASSERT_TRUE(same.ok());
  EXPECT_NEAR(*same, 0.0, 1e-12);
  // z = mean(|(2,0,0)|, |0|) = 1, z_gt = 1: errors |(2,0,0)-(1,0,0)| = 1 and |0-(-1,0,0)| = 1.
  auto e = PairwisePointError({2, 0, 0}, {0, 0, 0}, gt_i, gt_j, {}, {});
  ASSERT_TRUE(e.ok());
  EXPECT_NEAR(*e, 1.0, 1e-12);
  // An invalid pixel is ignored entirely.
  auto masked = PairwisePointError({3, 0, 0, 100, 100, 100}, {-3, 0, 0, 5, 5, 5}, {1, 0, 0, 0, 0, 1},
                                   {-1, 0, 0, 0, 1, 0}, {1, 0}, {1, 0});
  ASSERT_TRUE(masked.ok());
  EXPECT_NEAR(*masked, 0.0, 1e-12);
  EXPECT_FALSE(PairwisePointError({1, 0, 0}, {1, 0}, gt_i, gt_j, {}, {}).ok());
}

TEST(AccuracyCompletenessTest, KdTreeDistances) {
  Eigen::Matrix3Xd gt(3, 10), est(3, 5), shifted(3, 10);
  for (int k = 0; k < 10; ++k) {
    gt.col(k) = Eigen::Vector3d(k, 0, 0);
    shifted.col(k) = Eigen::Vector3d(k, 0, 0.1);
  }
  for (int k = 0; k < 5; ++k) est.col(k) = Eigen::Vector3d(2 * k, 0, 0);
  auto half = ComputeAccuracyCompleteness(est, gt);
  ASSERT_TRUE(half.ok());
  EXPECT_NEAR(half->accuracy, 0.0, 1e-12);
  EXPECT_NEAR(half->completeness, 0.5, 1e-12);  // odd points are 1 away, even 0
  auto shift = ComputeAccuracyCompleteness(shifted, gt);
  ASSERT_TRUE(shift.ok());
  EXPECT_NEAR(shift->accuracy, 0.1, 1e-12);
  EXPECT_NEAR(shift->completeness_median, 0.1, 1e-12);
  EXPECT_FALSE(ComputeAccuracyCompleteness(Eigen::Matrix3Xd(3, 0), gt).ok());
}

TEST(RocAucTest, RankStatistic) {
  auto perfect = RocAuc({0.9, 0.8, 0.1, 0.2}, {1, 1, 0, 0});
  ASSERT_TRUE(perfect.ok());
  EXPECT_DOUBLE_EQ(*perfect, 1.0);
  auto reversed = RocAuc({0.1, 0.2, 0.9, 0.8}, {1, 1, 0, 0});
  EXPECT_DOUBLE_EQ(*reversed, 0.0);
  auto ties = RocAuc({1, 1, 1, 1}, {1, 0, 1, 0});
  EXPECT_DOUBLE_EQ(*ties, 0.5);
  // Positives {0.8, 0.4}, negatives {0.6, 0.2}: 3 of 4 pairs ordered.
  auto hand = RocAuc({0.8, 0.4, 0.6, 0.2}, {1, 1, 0, 0});
  EXPECT_DOUBLE_EQ(*hand, 0.75);
  EXPECT_FALSE(RocAuc({1, 2}, {1, 1}).ok());
}

TEST(DepthErrorTest, MedianRelativeAfterScale) {
  auto e = MedianRelativeDepthError({1, 2, 3}, {2, 4, 7}, 2.0);  // rel errors 0, 0, 1/7
  ASSERT_TRUE(e.ok());
  EXPECT_NEAR(*e, 0.0, 1e-12);
  EXPECT_FALSE(MedianRelativeDepthError({1}, {0}, 1.0).ok());
}

TEST(MedianOfFiniteTest, SkipsMissingValuesAndAveragesTheMiddleTwo) {
  EXPECT_DOUBLE_EQ(MedianOfFinite({3, 1, 2}), 2);
  EXPECT_DOUBLE_EQ(MedianOfFinite({4, 1, 3, 2}), 2.5);
  EXPECT_DOUBLE_EQ(MedianOfFinite({NAN, 5, INFINITY, 1}), 3);
  EXPECT_TRUE(std::isnan(MedianOfFinite({})));
  EXPECT_TRUE(std::isnan(MedianOfFinite({NAN})));
}

}  // namespace
}  // namespace fleetcal::eval
