#include "jobs/align/focal.h"

#include <cmath>
#include <limits>

#include <gtest/gtest.h>

#include "jobs/align/test_scene.h"

namespace fleetcal::align {
namespace {

TEST(FocalTest, WeiszfeldRecoversFocalOfNoiseFreePointMap) {
  const auto scene = testing::MakeSyntheticScene(2, 24, 32);
  for (const auto& e : scene.problem.edges) {
    auto f = EstimateFocalWeiszfeld(e.pts_i, e.conf_i, 24, 32);
    ASSERT_TRUE(f.ok()) << f.status();
    EXPECT_NEAR(*f / scene.focal[e.i], 1.0, 1e-4);
  }
}

TEST(FocalTest, RobustToAFewGrossOutliers) {
  auto scene = testing::MakeSyntheticScene(2, 24, 32);
  auto& pts = scene.problem.edges[0].pts_i;
  // Move 3 % of the pixels sideways: the L1 (Weiszfeld) focal barely moves.
  for (size_t k = 0; k < pts.size() / 3; k += 33) pts[3 * k] += 5.0f * pts[3 * k + 2];
  auto f = EstimateFocalWeiszfeld(pts, {}, 24, 32);
  ASSERT_TRUE(f.ok()) << f.status();
  EXPECT_NEAR(*f / scene.focal[0], 1.0, 0.02);
}

TEST(FocalTest, BadInputIsAnError) {
  std::vector<float> pts(3 * 12, 0.0f), w(12, 1.0f);
  EXPECT_FALSE(EstimateFocalWeiszfeld(pts, w, 3, 4).ok());      // all z = 0: nothing usable
  EXPECT_FALSE(EstimateFocalWeiszfeld(pts, w, 4, 4).ok());      // wrong size
  for (size_t k = 0; k < 12; ++k) pts[3 * k + 2] = -1.0f;       // behind the camera
  EXPECT_FALSE(EstimateFocalWeiszfeld(pts, w, 3, 4).ok());
  for (size_t k = 0; k < 12; ++k) pts[3 * k + 2] = std::numeric_limits<float>::quiet_NaN();
  EXPECT_FALSE(EstimateFocalWeiszfeld(pts, w, 3, 4).ok());
}

}  // namespace
}  // namespace fleetcal::align
