#include "common/trajectory_alignment.h"

#include <cmath>

#include <gtest/gtest.h>

namespace fleetcal {
namespace {

Sim3d Known() {
  Sim3d s;
  s.scale = 2.5;
  s.rotation = ExpSO3(Eigen::Vector3d(0.1, -0.4, 0.2));
  s.translation = Eigen::Vector3d(1, -2, 3);
  return s;
}

TEST(TrajectoryAlignmentTest, RecoversAKnownSimilarityOfACurve) {
  std::vector<Eigen::Vector3d> est, gt;
  const Sim3d truth = Known();
  for (int k = 0; k < 8; ++k) {
    est.emplace_back(std::sin(0.3 * k), 0.05 * k * k, 0.7 * k);
    gt.push_back(truth * est.back());
  }
  auto s = AlignTrajectorySim3(est, gt);
  ASSERT_TRUE(s.ok()) << s.status();
  EXPECT_NEAR(s->scale, truth.scale, 1e-9);
  for (size_t k = 0; k < est.size(); ++k) EXPECT_LT(((*s) * est[k] - gt[k]).norm(), 1e-9);
}

TEST(TrajectoryAlignmentTest, MapsAStraightLineOntoTheTruth) {
  std::vector<Eigen::Vector3d> est, gt;
  for (int k = 0; k < 5; ++k) {
    est.emplace_back(0.1 * k, 0, 0);
    gt.emplace_back(0, 0, 2.0 * k + 1);
  }
  auto s = AlignTrajectorySim3(est, gt);
  ASSERT_TRUE(s.ok()) << s.status();
  for (size_t k = 0; k < est.size(); ++k) EXPECT_LT(((*s) * est[k] - gt[k]).norm(), 1e-9);
}

TEST(TrajectoryAlignmentTest, CoincidentEstimateGetsTheMeanOffset) {
  std::vector<Eigen::Vector3d> est(3, Eigen::Vector3d(1, 1, 1));
  std::vector<Eigen::Vector3d> gt = {{0, 0, 0}, {0, 0, 1}, {0, 0, 2}};
  auto s = AlignTrajectorySim3(est, gt);
  ASSERT_TRUE(s.ok()) << s.status();
  EXPECT_LT(((*s) * est[0] - Eigen::Vector3d(0, 0, 1)).norm(), 1e-12);
}

TEST(TrajectoryAlignmentTest, RejectsMismatchedAndNonFiniteInput) {
  EXPECT_FALSE(AlignTrajectorySim3({{0, 0, 0}, {1, 0, 0}}, {{0, 0, 0}}).ok());
  EXPECT_FALSE(AlignTrajectorySim3({{0, 0, 0}}, {{0, 0, 0}}).ok());
  EXPECT_FALSE(AlignTrajectorySim3({{0, 0, NAN}, {1, 0, 0}}, {{0, 0, 0}, {1, 0, 0}}).ok());
}

}  // namespace
}  // namespace fleetcal
