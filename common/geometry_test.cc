#include "common/geometry.h"

#include <random>

#include <gtest/gtest.h>

namespace fleetcal {
namespace {

Eigen::Matrix3d RandomRotation(std::mt19937& rng) {
  std::normal_distribution<double> n(0.0, 1.0);
  return ExpSO3(Eigen::Vector3d(n(rng), n(rng), n(rng)));
}

TEST(GeometryTest, ExpLogRoundTrip) {
  const Eigen::Vector3d w(0.3, -1.2, 0.7);
  EXPECT_LT((LogSO3(ExpSO3(w)) - w).norm(), 1e-12);
  EXPECT_NEAR(RotationAngleDeg(Eigen::Matrix3d::Identity(), ExpSO3(Eigen::Vector3d(0, 0, M_PI / 2))),
              90.0, 1e-9);
}

TEST(GeometryTest, UmeyamaRecoversRandomSimilarity) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-5.0, 5.0);
  for (int trial = 0; trial < 5; ++trial) {
    Sim3d truth;
    truth.rotation = RandomRotation(rng);
    truth.scale = std::exp(u(rng) / 3.0);
    truth.translation = Eigen::Vector3d(u(rng), u(rng), u(rng));
    Eigen::Matrix3Xd src(3, 50), dst(3, 50);
    Eigen::VectorXd w(50);
    for (int k = 0; k < 50; ++k) {
      src.col(k) = Eigen::Vector3d(u(rng), u(rng), u(rng));
      dst.col(k) = truth * Eigen::Vector3d(src.col(k));
      w(k) = 0.1 + std::abs(u(rng));
    }
    auto est = EstimateSim3Umeyama(src, dst, w);
    ASSERT_TRUE(est.ok()) << est.status();
    EXPECT_NEAR(est->scale, truth.scale, 1e-6 * truth.scale);
    EXPECT_LT((est->rotation - truth.rotation).norm(), 1e-6);
    EXPECT_LT((est->translation - truth.translation).norm(), 1e-6);
    // Round trips through 4x4 matrices and inverses.
    Sim3d back = Sim3d::FromMatrix(est->ToMatrix());
    EXPECT_NEAR(back.scale, est->scale, 1e-9);
    EXPECT_LT(((truth.Inverse() * truth).ToMatrix() - Eigen::Matrix4d::Identity()).norm(), 1e-9);
  }
}

TEST(GeometryTest, ProcrustesRecoversRigidAndIgnoresZeroWeightOutliers) {
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-2.0, 2.0);
  Rigid3d truth;
  truth.rotation = RandomRotation(rng);
  truth.translation = Eigen::Vector3d(1, -2, 3);
  Eigen::Matrix3Xd src(3, 40), dst(3, 40);
  Eigen::VectorXd w = Eigen::VectorXd::Ones(40);
  for (int k = 0; k < 40; ++k) {
    src.col(k) = Eigen::Vector3d(u(rng), u(rng), u(rng));
    dst.col(k) = truth * Eigen::Vector3d(src.col(k));
  }
  for (int k = 0; k < 5; ++k) {  // gross outliers carry no weight
    dst.col(k) += Eigen::Vector3d(10, 10, 10);
    w(k) = 0.0;
  }
  auto est = EstimateRigidProcrustes(src, dst, w);
  ASSERT_TRUE(est.ok()) << est.status();
  EXPECT_LT((est->rotation - truth.rotation).norm(), 1e-6);
  EXPECT_LT((est->translation - truth.translation).norm(), 1e-6);
}

TEST(GeometryTest, DegenerateInputIsAnError) {
  Eigen::Matrix3Xd src = Eigen::Matrix3Xd::Zero(3, 10), dst = Eigen::Matrix3Xd::Zero(3, 10);
  EXPECT_FALSE(EstimateSim3Umeyama(src, dst).ok());                    // coincident
  EXPECT_FALSE(EstimateSim3Umeyama(src, Eigen::Matrix3Xd(3, 9)).ok());  // mismatched
  for (int k = 0; k < 10; ++k) src.col(k) = Eigen::Vector3d(k, 0, 0);  // collinear
  EXPECT_FALSE(EstimateSim3Umeyama(src, src).ok());
  Eigen::Matrix3Xd good = Eigen::Matrix3Xd::Random(3, 10);
  EXPECT_FALSE(EstimateSim3Umeyama(good, good, Eigen::VectorXd::Zero(10)).ok());  // no weight
}

}  // namespace
}  // namespace fleetcal
