// Known intrinsics (align.focal "known", DUSt3R's preset_focal): the aligner
// keeps each view's focal exactly as given, on both solvers, and with the
// true focals recovers the poses of a scene whose predictions carry a focal
// error better than fitting does.
#include <cmath>
#include <random>

#include <gtest/gtest.h>

#include "jobs/align/align.h"
#include "jobs/align/test_scene.h"

namespace fleetcal::align {
namespace {

// A scene whose point maps come from a camera model with the wrong focal:
// each pair's maps are stretched sideways (x, y in camera i's frame) by a
// factor of its own in [0.85, 1.15], plus 1 % range noise. Fitting the focal
// from them (Eq. 2) inherits the stretch; the true focal does not.
testing::SyntheticScene FocalBiasedScene(unsigned seed) {
  testing::SyntheticScene s = testing::MakeSyntheticScene(5, 12, 16, 0.0, seed);
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> stretch(0.85, 1.15);
  std::normal_distribution<double> noise(0.0, 0.01);
  for (auto& e : s.problem.edges) {
    const double f = stretch(rng);
    for (auto* pts : {&e.pts_i, &e.pts_j})
      for (size_t k = 0; k + 2 < pts->size(); k += 3) {
        const double n = 1.0 + noise(rng);
        (*pts)[k] = static_cast<float>((*pts)[k] * f * n);
        (*pts)[k + 1] = static_cast<float>((*pts)[k + 1] * f * n);
        (*pts)[k + 2] = static_cast<float>((*pts)[k + 2] * n);
      }
  }
  return s;
}

// RMSE of the camera centres after the similarity that best aligns them to
// the truth (the ATE), relative to the path length.
double RelativeAte(const testing::SyntheticScene& scene, const AlignResult& r) {
  const int n = scene.problem.num_views;
  Eigen::Matrix3Xd est, gt;
  auto sim = testing::CentresOntoTruth(scene, r, &est, &gt);
  EXPECT_TRUE(sim.ok()) << sim.status();
  double sq = 0;
  for (int v = 0; v < n; ++v) sq += (*sim * Eigen::Vector3d(est.col(v)) - gt.col(v)).squaredNorm();
  return std::sqrt(sq / n) / (gt.col(n - 1) - gt.col(0)).norm();
}

TEST(KnownFocalTest, TheFocalStaysExactlyAsGivenOnBothSolvers) {
  const auto scene = FocalBiasedScene(3);
  for (AlignSolver solver : {AlignSolver::kEigen, AlignSolver::kTorch}) {
    AlignOptions options;
    options.solver = solver;
    options.max_iterations = 40;
    options.known_focals = scene.focal;
    auto r = GlobalAlign(scene.problem, options);
    ASSERT_TRUE(r.ok()) << r.status();
    for (int v = 0; v < scene.problem.num_views; ++v)
      EXPECT_EQ(r->views[v].focal, scene.focal[v]) << "view " << v << " solver " << static_cast<int>(solver);
    // Fitting moves them: the test scene's focal error is visible.
    options.known_focals.clear();
    auto fitted = GlobalAlign(scene.problem, options);
    ASSERT_TRUE(fitted.ok()) << fitted.status();
    double worst = 0;
    for (int v = 0; v < scene.problem.num_views; ++v)
      worst = std::max(worst, std::abs(fitted->views[v].focal / scene.focal[v] - 1.0));
    EXPECT_GT(worst, 0.01);
  }
}

TEST(KnownFocalTest, TheTrueFocalGivesALowerPoseErrorThanFittingIt) {
  for (unsigned seed : {3u, 4u, 5u}) {
    const auto scene = FocalBiasedScene(seed);
    AlignOptions options;
    auto fitted = GlobalAlign(scene.problem, options);
    ASSERT_TRUE(fitted.ok()) << fitted.status();
    options.known_focals = scene.focal;
    auto known = GlobalAlign(scene.problem, options);
    ASSERT_TRUE(known.ok()) << known.status();
    const double ate_fit = RelativeAte(scene, *fitted), ate_known = RelativeAte(scene, *known);
    EXPECT_LT(ate_known, ate_fit) << "seed " << seed;
  }
}

TEST(KnownFocalTest, WrongCountOrBadValueIsAClearError) {
  const auto scene = testing::MakeSyntheticScene(4, 12, 16);
  AlignOptions options;
  options.known_focals = {20.0, 20.0};
  auto r = GlobalAlign(scene.problem, options);
  EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(r.status().message().find("2 known focals for 4 views"), std::string::npos) << r.status();
  options.known_focals = {20.0, 20.0, -1.0, 20.0};
  r = GlobalAlign(scene.problem, options);
  EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(r.status().message().find("known focal of view 2"), std::string::npos) << r.status();
}

}  // namespace
}  // namespace fleetcal::align
