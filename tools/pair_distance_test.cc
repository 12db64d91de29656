// The motion length a pair's maps imply, and the figures that tell measuring
// it from guessing it.
#include "tools/pair_distance.h"

#include <cmath>
#include <vector>

#include <Eigen/Geometry>
#include <gtest/gtest.h>

#include "jobs/align/align.h"

namespace fleetcal::tools {
namespace {

constexpr int kW = 16, kH = 12;
constexpr double kFocal = 14.0;

// A camera's points at depth z(x, y), in its own frame, cast as the aligner
// casts its rays.
std::vector<float> PointsAtDepth(double base_depth) {
  std::vector<float> pts;
  for (int y = 0; y < kH; ++y)
    for (int x = 0; x < kW; ++x) {
      const Eigen::Vector3d p = align::BackProject(x, y, base_depth + 0.5 * x + 0.25 * y, kFocal, kW, kH);
      for (int c = 0; c < 3; ++c) pts.push_back(float(p[c]));
    }
  return pts;
}

// View j's points in view i's frame, for camera j at `i_from_j`.
std::vector<float> InFrameI(const std::vector<float>& pts_j_own, const Eigen::Isometry3d& i_from_j) {
  std::vector<float> out(pts_j_own.size());
  for (size_t k = 0; k < pts_j_own.size(); k += 3) {
    const Eigen::Vector3d p = i_from_j * Eigen::Vector3d(pts_j_own[k], pts_j_own[k + 1], pts_j_own[k + 2]);
    for (int c = 0; c < 3; ++c) out[k + c] = float(p[c]);
  }
  return out;
}

struct Pair {
  std::vector<float> pts_i, pts_j, conf_j, gt_z_i;
  std::vector<uint8_t> valid_i, valid_j;
  PairMaps Maps() const {
    return {kW, kH, pts_i.data(), pts_j.data(), conf_j.data(), gt_z_i.data(), valid_i.data(), valid_j.data()};
  }
};

// The true maps of a pair, camera j at `i_from_j`, every map then scaled by
// `scale` (a prediction right up to its scale).
Pair TruePair(const Eigen::Isometry3d& i_from_j, double scale) {
  Pair p;
  const std::vector<float> own_i = PointsAtDepth(12.0);
  p.pts_i = own_i;
  p.pts_j = InFrameI(PointsAtDepth(9.0), i_from_j);
  for (float& v : p.pts_i) v = float(v * scale);
  for (float& v : p.pts_j) v = float(v * scale);
  for (size_t k = 2; k < own_i.size(); k += 3) p.gt_z_i.push_back(own_i[k]);
  p.conf_j.assign(kW * kH, 2.0f);
  p.valid_i.assign(kW * kH, 1);
  p.valid_j.assign(kW * kH, 1);
  return p;
}

Eigen::Isometry3d Motion(double yaw, const Eigen::Vector3d& t) {
  Eigen::Isometry3d m = Eigen::Isometry3d::Identity();
  m.linear() = Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitY()).toRotationMatrix();
  m.translation() = t;
  return m;
}

TEST(PairDistanceTest, TrueMapsAtAnyScaleGiveTheTrueLength) {
  const Eigen::Isometry3d i_from_j = Motion(0.05, {0.3, -0.05, 7.5});
  for (double scale : {1.0, 0.2, 3.0}) {
    const Pair p = TruePair(i_from_j, scale);
    EXPECT_NEAR(PredictedMotionLength(p.Maps(), i_from_j.linear(), kFocal), 7.5060, 1e-3) << scale;
  }
}

TEST(PairDistanceTest, ThePairsScaleComesFromViewIAgainstItsTrueDepth) {
  // View i predicted at half its size, view j at its own: the motion reads 2x.
  const Eigen::Isometry3d i_from_j = Motion(0.0, {0, 0, 4.0});
  Pair p = TruePair(i_from_j, 1.0);
  for (float& v : p.pts_i) v *= 0.5f;
  EXPECT_NEAR(PredictedMotionLength(p.Maps(), i_from_j.linear(), kFocal), 8.0, 1e-3);
}

TEST(PairDistanceTest, PixelsWithoutTrueDepthDoNotPullTheCentre) {
  const Eigen::Isometry3d i_from_j = Motion(0.0, {0, 0, 6.0});
  Pair p = TruePair(i_from_j, 1.0);
  // Half of view j's pixels are sky, predicted 50 m further and confident.
  for (int k = 0; k < kW * kH / 2; ++k) {
    p.pts_j[3 * k + 2] += 50.0f;
    p.conf_j[k] = 100.0f;
    p.valid_j[k] = 0;
  }
  EXPECT_NEAR(PredictedMotionLength(p.Maps(), i_from_j.linear(), kFocal), 6.0, 1e-3);
  p.valid_j.assign(kW * kH, 0);
  EXPECT_TRUE(std::isnan(PredictedMotionLength(p.Maps(), i_from_j.linear(), kFocal)));
}

TEST(PairDistanceTest, AMeasuringModelBeatsTheTypicalGuessAndAGuessingOneDoesNot) {
  const std::vector<double> truth = {5, 8, 10, 12, 15};
  const MotionLengthSkill exact = MeasureMotionLengthSkill(truth, truth);
  EXPECT_EQ(exact.pairs, 5);
  EXPECT_DOUBLE_EQ(exact.error, 0.0);
  EXPECT_NEAR(exact.correlation, 1.0, 1e-12);
  // The median guess (10 m): |10/5-1| + |10/8-1| + 0 + |10/12-1| + |10/15-1|, over 5.
  EXPECT_NEAR(exact.guess_error, (1.0 + 0.25 + 0 + 1.0 / 6 + 1.0 / 3) / 5, 1e-12);

  const MotionLengthSkill guessing = MeasureMotionLengthSkill({14, 14, 14, 14, 14}, truth);
  EXPECT_GT(guessing.error, guessing.guess_error);
  EXPECT_DOUBLE_EQ(guessing.correlation, 0.0);

  // Half-way measured: right in trend, biased long by 20 %; NaN pairs drop out.
  const MotionLengthSkill partial = MeasureMotionLengthSkill({6, 9.6, 12, 14.4, 18, NAN}, {5, 8, 10, 12, 15, 9});
  EXPECT_EQ(partial.pairs, 5);
  EXPECT_NEAR(partial.error, 0.2, 1e-12);
  EXPECT_NEAR(partial.correlation, 1.0, 1e-12);
}

}  // namespace
}  // namespace fleetcal::tools
