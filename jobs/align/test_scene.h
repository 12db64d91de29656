// Synthetic alignment problems with known answers, for tests only.
#pragma once

#include <cmath>
#include <random>
#include <vector>

#include "common/geometry.h"
#include "jobs/align/align.h"

namespace fleetcal::align::testing {

struct SyntheticScene {
  AlignProblem problem;
  std::vector<Rigid3d> world_from_cam;
  std::vector<double> focal;
  std::vector<std::vector<double>> depth;
  // Per edge, per view: 1 where the prediction was corrupted.
  std::vector<std::vector<uint8_t>> outlier_i, outlier_j;
};

// A forward-moving camera rig looking at a smooth surface, all ordered pairs,
// per-pair scale in [0.5, 2]. `outlier_rate` of the predicted pixels get a
// gross error (range x 1.5..3) but keep a high confidence, so only
// multi-view consistency can find them.
inline SyntheticScene MakeSyntheticScene(int n_views, int height, int width, double outlier_rate = 0.0,
                                         unsigned seed = 1) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u01(0.0, 1.0);
  SyntheticScene s;
  s.problem.num_views = n_views;
  s.problem.height = height;
  s.problem.width = width;
  const size_t P = static_cast<size_t>(height) * width;
  for (int v = 0; v < n_views; ++v) {
    Rigid3d T;
    T.rotation = ExpSO3(Eigen::Vector3d(0.03 * std::sin(v), 0.05 * v, 0.02 * std::cos(v)));
    T.translation = Eigen::Vector3d(0.2 * v, 0.05 * std::sin(2.0 * v), 0.8 * v);
    s.world_from_cam.push_back(T);
    s.focal.push_back(0.9 * width + 2.0 * v);
    std::vector<double> d(P);
    for (int y = 0; y < height; ++y)
      for (int x = 0; x < width; ++x)
        d[static_cast<size_t>(y) * width + x] =
            4.0 + 2.0 * y / height + 1.5 * std::sin(0.4 * x + v) + 0.5 * std::cos(0.7 * y);
    s.depth.push_back(d);
  }
  auto cam_points = [&](int v) {
    std::vector<Eigen::Vector3d> pts(P);
    for (int y = 0; y < height; ++y)
      for (int x = 0; x < width; ++x) {
        const size_t k = static_cast<size_t>(y) * width + x;
        pts[k] = BackProject(x, y, s.depth[v][k], s.focal[v], width, height);
      }
    return pts;
  };
  for (int i = 0; i < n_views; ++i)
    for (int j = 0; j < n_views; ++j) {
      if (i == j) continue;
      PairPrediction e;
      e.i = i;
      e.j = j;
      const double scale = std::exp(std::log(0.5) + u01(rng) * std::log(4.0));
      const Rigid3d cam_i_from_cam_j = s.world_from_cam[i].Inverse() * s.world_from_cam[j];
      std::vector<uint8_t> out_i(P, 0), out_j(P, 0);
      for (int side = 0; side < 2; ++side) {
        const auto pts = cam_points(side == 0 ? i : j);
        auto& dst = side == 0 ? e.pts_i : e.pts_j;
        auto& conf = side == 0 ? e.conf_i : e.conf_j;
        auto& out = side == 0 ? out_i : out_j;
        dst.resize(3 * P);
        conf.resize(P);
        for (size_t k = 0; k < P; ++k) {
          Eigen::Vector3d p = side == 0 ? pts[k] : cam_i_from_cam_j * pts[k];
          conf[k] = static_cast<float>(3.0 + 5.0 * u01(rng));
          if (u01(rng) < outlier_rate) {
            p *= 1.5 + 1.5 * u01(rng);
            out[k] = 1;
          }
          p *= scale;
          for (int q = 0; q < 3; ++q) dst[3 * k + q] = static_cast<float>(p(q));
        }
      }
      s.problem.edges.push_back(std::move(e));
      s.outlier_i.push_back(out_i);
      s.outlier_j.push_back(out_j);
    }
  return s;
}

// The similarity that best maps the estimated camera centres of `r` onto the
// scene's true ones (gauge-free comparison), and both sets of centres.
inline StatusOr<Sim3d> CentresOntoTruth(const SyntheticScene& scene, const AlignResult& r, Eigen::Matrix3Xd* est,
                                        Eigen::Matrix3Xd* gt) {
  const int n = scene.problem.num_views;
  est->resize(3, n);
  gt->resize(3, n);
  for (int v = 0; v < n; ++v) {
    est->col(v) = r.views[v].world_from_cam.topRightCorner<3, 1>();
    gt->col(v) = scene.world_from_cam[v].translation;
  }
  return EstimateSim3Umeyama(*est, *gt);
}

}  // namespace fleetcal::align::testing
