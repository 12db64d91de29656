// The Ceres inner solver against the Eigen solver on the synthetic scenes of
// test_scene.h: the same objective must reach the same geometry (gauge-free:
// camera centres after a similarity onto the truth, relative rotations,
// focals), the same loss and the same calibrated weights.
#include <cmath>
#include <optional>

#include <gtest/gtest.h>

#include "jobs/align/optimizer_ceres.h"
#include "jobs/align/test_scene.h"

namespace fleetcal::align {
namespace {

struct Errors {
  double centre = 0;     // largest camera-centre error, relative to the path length
  double rotation = 0;   // largest relative-rotation error, degrees
  double focal = 0;      // largest relative focal error
};

Errors ErrorsAgainstTruth(const testing::SyntheticScene& scene, const AlignResult& r) {
  const int n = scene.problem.num_views;
  Eigen::Matrix3Xd est, gt;
  auto sim = testing::CentresOntoTruth(scene, r, &est, &gt);
  EXPECT_TRUE(sim.ok()) << sim.status();
  Errors e;
  if (!sim.ok()) return e;
  const double path = (gt.col(n - 1) - gt.col(0)).norm();
  for (int v = 0; v < n; ++v) {
    e.centre = std::max(e.centre, (*sim * Eigen::Vector3d(est.col(v)) - gt.col(v)).norm() / path);
    e.focal = std::max(e.focal, std::abs(r.views[v].focal / scene.focal[v] - 1.0));
    for (int w = 0; w < n; ++w) {
      const Eigen::Matrix3d re = r.views[v].world_from_cam.topLeftCorner<3, 3>().transpose() *
                                 r.views[w].world_from_cam.topLeftCorner<3, 3>();
      const Eigen::Matrix3d rg = scene.world_from_cam[v].rotation.transpose() * scene.world_from_cam[w].rotation;
      e.rotation = std::max(e.rotation, RotationAngleDeg(re, rg));
    }
  }
  return e;
}

// Both solvers on `scene`; each must recover it within the tolerances.
struct Both {
  AlignResult eigen, ceres;
};
std::optional<Both> AlignWithBoth(const testing::SyntheticScene& scene, bool robust, const Errors& tolerance) {
  AlignOptions o;
  o.robust = robust;
  auto eigen = GlobalAlignWith(scene.problem, o, OptimizeAlignment);
  auto ceres = GlobalAlignWith(scene.problem, o, OptimizeAlignmentCeres);
  EXPECT_TRUE(eigen.ok()) << eigen.status();
  EXPECT_TRUE(ceres.ok()) << ceres.status();
  if (!eigen.ok() || !ceres.ok()) return std::nullopt;
  for (const AlignResult* r : {&*eigen, &*ceres}) {
    const Errors e = ErrorsAgainstTruth(scene, *r);
    EXPECT_LT(e.centre, tolerance.centre) << (r == &*eigen ? "eigen" : "ceres");
    EXPECT_LT(e.rotation, tolerance.rotation) << (r == &*eigen ? "eigen" : "ceres");
    EXPECT_LT(e.focal, tolerance.focal) << (r == &*eigen ? "eigen" : "ceres");
  }
  return Both{std::move(*eigen), std::move(*ceres)};
}

TEST(CeresSolverTest, PlainRecoversTheNoiseFreeSceneAsTheEigenSolverDoes) {
  const auto scene = testing::MakeSyntheticScene(4, 12, 16);
  auto both = AlignWithBoth(scene, /*robust=*/false, {1e-3, 0.05, 1e-3});
  ASSERT_TRUE(both);
  for (const AlignResult* r : {&both->eigen, &both->ceres}) {
    EXPECT_LT(r->final_loss, 1e-3);
    double log_sum = 0.0;  // the gauge: product of pair scales 1
    for (const auto& p : r->pairs) log_sum += std::log(p.world_from_pair.scale);
    EXPECT_NEAR(log_sum, 0.0, 1e-6);
  }
}

TEST(CeresSolverTest, PlainWithOutliersReachesTheEigenSolversLoss) {
  // The L1 objective with 5 % gross outliers: the same minimum within 2 %.
  const auto scene = testing::MakeSyntheticScene(5, 12, 16, /*outlier_rate=*/0.05, /*seed=*/5);
  auto both = AlignWithBoth(scene, /*robust=*/false, {2e-3, 0.05, 1e-3});
  ASSERT_TRUE(both);
  EXPECT_NEAR(both->ceres.final_loss, both->eigen.final_loss, 0.02 * both->eigen.final_loss);
}

TEST(CeresSolverTest, RobustFindsTheSameOutliersAndLabelsAsTheEigenSolver) {
  const auto scene = testing::MakeSyntheticScene(5, 12, 16, /*outlier_rate=*/0.05, /*seed=*/5);
  auto both = AlignWithBoth(scene, /*robust=*/true, {2e-3, 0.1, 2e-3});
  ASSERT_TRUE(both);
  const AlignResult& eigen = both->eigen;
  const AlignResult& ceres = both->ceres;
  EXPECT_NEAR(ceres.final_loss, eigen.final_loss, 0.05 * eigen.final_loss);
  // Every outlier's weight ends low in both; the pseudo-labels agree but for
  // pixels whose weight sits at the cutoff.
  size_t both_kept = 0, either_kept = 0, outliers = 0;
  for (size_t e = 0; e < eigen.pairs.size(); ++e)
    for (int s = 0; s < 2; ++s) {
      const auto& out = s == 0 ? scene.outlier_i[e] : scene.outlier_j[e];
      const auto& va = s == 0 ? eigen.pairs[e].valid_i : eigen.pairs[e].valid_j;
      const auto& vb = s == 0 ? ceres.pairs[e].valid_i : ceres.pairs[e].valid_j;
      const auto& wb = s == 0 ? ceres.pairs[e].weight_i : ceres.pairs[e].weight_j;
      for (size_t k = 0; k < out.size(); ++k) {
        outliers += out[k];
        if (out[k]) {
          EXPECT_LT(wb[k], 0.1);
          EXPECT_FALSE(vb[k]);
        }
        both_kept += va[k] && vb[k];
        either_kept += va[k] || vb[k];
      }
    }
  EXPECT_GT(outliers, 0u);
  ASSERT_GT(either_kept, 0u);
  EXPECT_GT(static_cast<double>(both_kept) / either_kept, 0.98);
}

TEST(CeresSolverTest, AKnownFocalStaysAsGiven) {
  const auto scene = testing::MakeSyntheticScene(4, 12, 16, /*outlier_rate=*/0.02, /*seed=*/2);
  AlignOptions o;
  o.known_focals = scene.focal;
  auto r = GlobalAlignWith(scene.problem, o, OptimizeAlignmentCeres);
  ASSERT_TRUE(r.ok()) << r.status();
  for (size_t v = 0; v < r->views.size(); ++v) EXPECT_DOUBLE_EQ(r->views[v].focal, scene.focal[v]) << v;
  EXPECT_LT(ErrorsAgainstTruth(scene, *r).centre, 2e-3);
}

}  // namespace
}  // namespace fleetcal::align
