#include "jobs/align/align.h"

#include <cmath>
#include <limits>

#include <gtest/gtest.h>

#include "jobs/align/test_scene.h"

namespace fleetcal::align {
namespace {

// Gauge-free comparison: similarity-align the estimated camera centres onto
// the truth, then compare centres (relative to the path length), relative
// rotations and focals.
void ExpectRecovers(const testing::SyntheticScene& scene, const AlignResult& r, double centre_tol,
                    double rot_tol_deg, double focal_tol) {
  const int n = scene.problem.num_views;
  Eigen::Matrix3Xd est, gt;
  auto sim = testing::CentresOntoTruth(scene, r, &est, &gt);
  ASSERT_TRUE(sim.ok()) << sim.status();
  const double path = (gt.col(n - 1) - gt.col(0)).norm();
  for (int v = 0; v < n; ++v) {
    EXPECT_LT((*sim * Eigen::Vector3d(est.col(v)) - gt.col(v)).norm(), centre_tol * path) << "view " << v;
    EXPECT_NEAR(r.views[v].focal / scene.focal[v], 1.0, focal_tol) << "view " << v;
    for (int w = 0; w < n; ++w) {
      const Eigen::Matrix3d re = r.views[v].world_from_cam.topLeftCorner<3, 3>().transpose() *
                                 r.views[w].world_from_cam.topLeftCorner<3, 3>();
      const Eigen::Matrix3d rg = scene.world_from_cam[v].rotation.transpose() * scene.world_from_cam[w].rotation;
      EXPECT_LT(RotationAngleDeg(re, rg), rot_tol_deg) << v << "," << w;
    }
    // Depths agree with the truth up to the global scale.
    for (size_t k = 0; k < r.views[v].depth.size(); k += 17)
      EXPECT_NEAR(sim->scale * r.views[v].depth[k] / scene.depth[v][k], 1.0, 10 * centre_tol);
  }
}

TEST(GlobalAlignTest, PlainRecoversNoiseFreeScene) {
  const auto scene = testing::MakeSyntheticScene(4, 12, 16);
  AlignOptions options;
  options.robust = false;
  auto r = GlobalAlign(scene.problem, options);
  ASSERT_TRUE(r.ok()) << r.status();
  ExpectRecovers(scene, *r, 1e-3, 0.05, 1e-3);
  EXPECT_LT(r->final_loss, 1e-3);
  // Gauge: product of pair scales is 1.
  double log_sum = 0.0;
  for (const auto& p : r->pairs) log_sum += std::log(p.world_from_pair.scale);
  EXPECT_NEAR(log_sum, 0.0, 1e-6);
}

TEST(GlobalAlignTest, TimeOrderedGraphRecoversTheViewThatIsOnlyEverSecond) {
  // seq-2: pairs (i, i+1) and (i, i+2) only, the earlier view first, so the
  // last view has no map in its own frame; its focal starts at the others'
  // and its pose from its rays, and the solver recovers it like the rest.
  const auto full = testing::MakeSyntheticScene(5, 12, 16);
  testing::SyntheticScene scene = full;
  scene.problem.edges.clear();
  for (const auto& e : full.problem.edges)
    if (e.j > e.i && e.j - e.i <= 2) scene.problem.edges.push_back(e);
  ASSERT_EQ(scene.problem.edges.size(), 7u);
  AlignOptions options;
  options.robust = false;
  auto r = GlobalAlign(scene.problem, options);
  ASSERT_TRUE(r.ok()) << r.status();
  ExpectRecovers(scene, *r, 1e-3, 0.05, 1e-3);
}

TEST(GlobalAlignTest, RobustRecoversSceneWithOverconfidentOutliersAndFlagsThem) {
  const auto scene = testing::MakeSyntheticScene(5, 12, 16, /*outlier_rate=*/0.05, /*seed=*/5);
  AlignOptions options;
  options.robust = true;
  auto r = GlobalAlign(scene.problem, options);
  ASSERT_TRUE(r.ok()) << r.status();
  ExpectRecovers(scene, *r, 2e-3, 0.1, 2e-3);
  // Calibrated weights: every outlier ends far below every clean pixel's median.
  size_t kept = 0, kept_outliers = 0, outliers = 0;
  for (size_t e = 0; e < r->pairs.size(); ++e)
    for (int s = 0; s < 2; ++s) {
      const auto& valid = s == 0 ? r->pairs[e].valid_i : r->pairs[e].valid_j;
      const auto& out = s == 0 ? scene.outlier_i[e] : scene.outlier_j[e];
      const auto& w = s == 0 ? r->pairs[e].weight_i : r->pairs[e].weight_j;
      for (size_t k = 0; k < valid.size(); ++k) {
        kept += valid[k];
        kept_outliers += valid[k] && out[k];
        outliers += out[k];
        if (out[k]) EXPECT_LT(w[k], 0.1);
      }
    }
  EXPECT_GT(outliers, 0u);
  EXPECT_EQ(kept_outliers, 0u);
  EXPECT_GT(kept, 0u);
  EXPECT_NEAR(r->pseudo_labels.coverage.all, kept / (2.0 * r->pairs.size() * 12 * 16), 1e-12);
}

TEST(GlobalAlignTest, PseudoLabelsAreTruePointsInCameraIFrame) {
  const auto scene = testing::MakeSyntheticScene(3, 12, 16);
  AlignOptions options;
  auto r = GlobalAlign(scene.problem, options);
  ASSERT_TRUE(r.ok()) << r.status();
  // The labels must equal the truth in camera i's frame up to one global scale.
  double scale = 0.0;
  for (size_t e = 0; e < r->pairs.size(); ++e) {
    const auto& pair = r->pairs[e];
    const Rigid3d cam_i_from_cam_j = scene.world_from_cam[pair.i].Inverse() * scene.world_from_cam[pair.j];
    for (int s = 0; s < 2; ++s) {
      const int v = s == 0 ? pair.i : pair.j;
      const auto& label = s == 0 ? pair.label_i : pair.label_j;
      for (int k = 0; k < 12 * 16; k += 7) {
        Eigen::Vector3d truth = BackProject(k % 16, k / 16, scene.depth[v][k], scene.focal[v], 16, 12);
        if (s == 1) truth = cam_i_from_cam_j * truth;
        const Eigen::Vector3d got(label[3 * k], label[3 * k + 1], label[3 * k + 2]);
        if (scale == 0.0) scale = truth.norm() / got.norm();
        EXPECT_LT((scale * got - truth).norm(), 2e-3 * truth.norm()) << "edge " << e << " side " << s;
      }
    }
  }
}

TEST(GlobalAlignTest, BadInputIsAClearError) {
  const auto good = testing::MakeSyntheticScene(3, 6, 8);
  {
    AlignProblem p = good.problem;
    p.num_views = 1;
    auto r = GlobalAlign(p, AlignOptions());
    ASSERT_FALSE(r.ok());
    EXPECT_NE(r.status().message().find("at least 2 views"), std::string::npos) << r.status();
  }
  {
    AlignProblem p = good.problem;
    p.edges[2].pts_j.pop_back();
    auto r = GlobalAlign(p, AlignOptions());
    ASSERT_FALSE(r.ok());
    EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument);
    EXPECT_NE(r.status().message().find("edge 2"), std::string::npos) << r.status();
  }
  for (float bad : {std::numeric_limits<float>::quiet_NaN(), std::numeric_limits<float>::infinity()}) {
    AlignProblem p = good.problem;
    p.edges[1].pts_i[5] = bad;
    EXPECT_FALSE(GlobalAlign(p, AlignOptions()).ok());
    p = good.problem;
    p.edges[1].conf_j[3] = bad;
    EXPECT_FALSE(GlobalAlign(p, AlignOptions()).ok());
  }
  {
    // Views {0,1} and {2,3} never paired: disconnected.
    auto four = testing::MakeSyntheticScene(4, 6, 8);
    AlignProblem p = four.problem;
    p.edges.clear();
    for (auto& e : four.problem.edges)
      if ((e.i < 2) == (e.j < 2)) p.edges.push_back(e);
    auto r = GlobalAlign(p, AlignOptions());
    ASSERT_FALSE(r.ok());
    EXPECT_NE(r.status().message().find("disconnected"), std::string::npos) << r.status();
  }
  {
    AlignProblem p = good.problem;
    p.edges[0].i = 7;
    EXPECT_FALSE(GlobalAlign(p, AlignOptions()).ok());
    p = good.problem;
    p.edges.clear();
    EXPECT_FALSE(GlobalAlign(p, AlignOptions()).ok());
  }
  {
    AlignOptions o;
    o.threads = 0;
    EXPECT_FALSE(GlobalAlign(good.problem, o).ok());
    o = AlignOptions();
    o.mu = -1;
    EXPECT_FALSE(o.Check().ok());
    o = AlignOptions();
    o.device = "tpu";
    EXPECT_FALSE(o.Check().ok());
    EXPECT_TRUE(AlignOptions().Check().ok());
  }
}

TEST(GlobalAlignTest, ResultsDoNotDependOnThreadCount) {
  const auto scene = testing::MakeSyntheticScene(4, 12, 16, 0.05, 9);
  AlignOptions a, b;
  b.threads = 3;
  auto ra = GlobalAlign(scene.problem, a);
  auto rb = GlobalAlign(scene.problem, b);
  ASSERT_TRUE(ra.ok() && rb.ok());
  for (size_t v = 0; v < ra->views.size(); ++v)
    EXPECT_EQ(ra->views[v].world_from_cam, rb->views[v].world_from_cam);
  EXPECT_EQ(ra->final_loss, rb->final_loss);
}

}  // namespace
}  // namespace fleetcal::align
