// The libtorch solver (what a CUDA job runs) against the Eigen solver, here on
// the CPU device; optimizer_gpu_test repeats it on CUDA where present.
#include "jobs/align/optimizer.h"

#include <cmath>
#include <cstdlib>

#include <gtest/gtest.h>

#include "jobs/align/test_scene.h"

namespace fleetcal::align {
namespace {

void ExpectSameSolution(const std::string& device) {
  const auto scene = testing::MakeSyntheticScene(4, 12, 16, /*outlier_rate=*/0.05, /*seed=*/3);
  AlignOptions eigen_opt, torch_opt;
  eigen_opt.solver = AlignSolver::kEigen;
  torch_opt.solver = AlignSolver::kTorch;
  torch_opt.device = device;
  auto a = GlobalAlign(scene.problem, eigen_opt);
  auto b = GlobalAlign(scene.problem, torch_opt);
  ASSERT_TRUE(a.ok()) << a.status();
  ASSERT_TRUE(b.ok()) << b.status();
  EXPECT_EQ(a->iterations, b->iterations);
  EXPECT_NEAR(a->final_loss, b->final_loss, 1e-6 * a->final_loss);
  for (size_t v = 0; v < a->views.size(); ++v) {
    EXPECT_LT((a->views[v].world_from_cam - b->views[v].world_from_cam).norm(), 1e-5) << "view " << v;
    EXPECT_NEAR(a->views[v].focal, b->views[v].focal, 1e-5 * a->views[v].focal);
    for (size_t k = 0; k < a->views[v].depth.size(); k += 11)
      EXPECT_NEAR(a->views[v].depth[k], b->views[v].depth[k], 1e-4 * a->views[v].depth[k]);
  }
  size_t differ = 0;
  for (size_t e = 0; e < a->pairs.size(); ++e)
    for (size_t k = 0; k < a->pairs[e].weight_i.size(); ++k) {
      EXPECT_NEAR(a->pairs[e].weight_i[k], b->pairs[e].weight_i[k], 1e-3 + 1e-3 * a->pairs[e].weight_i[k]);
      differ += a->pairs[e].valid_j[k] != b->pairs[e].valid_j[k];
    }
  EXPECT_LE(differ, 2u);  // a weight right at the cutoff may flip
}

TEST(TorchSolverTest, MatchesEigenSolverOnCpu) { ExpectSameSolution("cpu"); }

TEST(TorchSolverTest, BadDeviceIsAnError) {
  const auto scene = testing::MakeSyntheticScene(2, 6, 8);
  AlignOptions o;
  o.solver = AlignSolver::kTorch;
  o.device = "cuda:97";
  if (TorchCudaAvailable()) GTEST_SKIP() << "CUDA present";
  EXPECT_FALSE(GlobalAlign(scene.problem, o).ok());
}

TEST(TorchSolverGpuTest, MatchesEigenSolverOnCuda) {
  if (!TorchCudaAvailable()) GTEST_SKIP() << "no CUDA device";
  ExpectSameSolution("cuda:0");
}

}  // namespace
}  // namespace fleetcal::align
