// The evaluation path (pair graph, robust global alignment, ATE) on point maps
// taken from the ground truth of a synthetic driving segment, at the study's
// spacing (every 10th frame of the test split). A model that predicted these
// point maps would get a trajectory this close; so a poor trajectory in the
// study is the model's, not the aligner's or the metric's.
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "jobs/align/align.h"
#include "jobs/data/synth.h"
#include "jobs/eval/metrics.h"
#include "jobs/handlers/pipeline.h"

namespace fleetcal::jobs {
namespace {

// Frames 100, 110, ..., 190 of a 200-frame segment at 128x96 (the shipped
// model's size): the study's test frames.
ViewSet TestFrames(uint64_t scene_seed) {
  data::SynthOptions so;
  so.frames = 200;
  so.width = 128;
  so.height = 96;
  so.domain = data::SynthDomain::kDusk;
  auto scene = data::SynthScene::Generate(scene_seed, so);
  ViewSet v;
  v.width = so.width;
  v.height = so.height;
  for (int f = 100; f < 200; f += 10) {
    data::SynthFrame fr = scene->Render(f);
    v.gt_depth.push_back(fr.depth);
    v.gt_world_from_cam.push_back(fr.world_from_cam);
    v.gt_focal.push_back(scene->intrinsics().fx);
  }
  return v;
}

// Ground truth as DUSt3R's outputs: view j's points in camera i's frame, each
// pair at its own scale (normalized by its mean distance, as the model's
// training targets, Eq. 12), with 1 % range noise; confident where there is
// depth (sky: no points, confidence 1 = log 0).
align::AlignProblem OracleProblem(const ViewSet& v, const std::vector<std::pair<int, int>>& edges) {
  std::mt19937 rng(7);
  std::normal_distribution<float> noise(1.f, 0.01f);
  align::AlignProblem p;
  p.num_views = static_cast<int>(v.gt_depth.size());
  p.width = v.width;
  p.height = v.height;
  const size_t n = static_cast<size_t>(v.width) * v.height;
  auto points = [&](int i, int j, std::vector<float>* pts, std::vector<float>* conf) {
    std::vector<uint8_t> valid;
    GtPointsInCam(v, i, j, pts, &valid);
    conf->assign(n, 1.f);
    for (size_t k = 0; k < n; ++k) {
      if (!valid[k]) continue;
      const float r = noise(rng);
      for (int c = 0; c < 3; ++c) (*pts)[3 * k + c] *= r;
      (*conf)[k] = 7.4f;  // log C = 2
    }
  };
  for (const auto& [i, j] : edges) {
    align::PairPrediction e;
    e.i = i;
    e.j = j;
    points(i, i, &e.pts_i, &e.conf_i);
    points(i, j, &e.pts_j, &e.conf_j);
    double sum = 0;
    size_t count = 0;
    for (const auto* pts : {&e.pts_i, &e.pts_j})
      for (size_t k = 0; k < n; ++k) {
        const float* q = pts->data() + 3 * k;
        if (q[2] == 0.f) continue;
        sum += std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2]);
        ++count;
      }
    for (auto* pts : {&e.pts_i, &e.pts_j})
      for (float& x : *pts) x = static_cast<float>(x / (sum / count));
    p.edges.push_back(std::move(e));
  }
  return p;
}

double PathLength(const std::vector<Eigen::Matrix4d>& poses) {
  double len = 0;
  for (size_t k = 1; k < poses.size(); ++k) {
    len += (poses[k].topRightCorner<3, 1>() - poses[k - 1].topRightCorner<3, 1>()).norm();
  }
  return len;
}

TEST(OracleEvaluationTest, GroundTruthPointMapsGiveTheTrajectoryOnBothPairGraphs) {
  for (uint64_t seed : {data::SynthSceneSeed(300, 1)}) {
    const ViewSet v = TestFrames(seed);
    const double length = PathLength(v.gt_world_from_cam);
    ASSERT_GT(length, 30.0) << "the test frames should span tens of metres";
    for (const char* graph : {"complete", "swin-2"}) {
      auto edges = PairGraph(static_cast<int>(v.gt_depth.size()), graph);
      ASSERT_TRUE(edges.ok()) << edges.status();
      align::AlignOptions o;  // the run config's defaults
      auto r = align::GlobalAlign(OracleProblem(v, *edges), o);
      ASSERT_TRUE(r.ok()) << r.status();
      std::vector<Eigen::Matrix4d> est;
      std::vector<double> focals, gt_focals;
      for (const auto& view : r->views) {
        est.push_back(view.world_from_cam);
        focals.push_back(view.focal);
        gt_focals.push_back(v.gt_focal[0]);
      }
      auto ate = eval::ComputeAteFromPoses(est, v.gt_world_from_cam);
      ASSERT_TRUE(ate.ok()) << ate.status();
      auto afe = eval::MeanRelativeFocalError(focals, gt_focals);
      ASSERT_TRUE(afe.ok());
      // The study's trajectories from the tiny model are off by 20-60 % of
      // this length; from exact point maps the aligner is within 1 %.
      EXPECT_LT(ate->rmse, 0.01 * length) << graph << ", path " << length << " m";
      EXPECT_LT(*afe, 0.01) << graph;
      std::printf("seed %llu %s: path %.1f m, ATE %.3f m, AFE %.2f %%\n",
                  static_cast<unsigned long long>(seed), graph, length, ate->rmse, 100 * *afe);
    }
  }
}

}  // namespace
}  // namespace fleetcal::jobs
