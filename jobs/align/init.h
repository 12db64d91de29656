// Initialization of the global alignment (paper Sec. 2.3): per-view focal
// (Eq. 2), pair poses and scales by confidence-weighted Procrustes (Eq. 3),
// propagated along the maximum-confidence spanning tree, as the official
// DUSt3R init 'mst' (cloud_opt/init_im_poses.py).
#pragma once

#include <vector>

#include "common/geometry.h"
#include "jobs/align/align.h"

namespace fleetcal::align {

// The parameters of Eq. 6 in one place; the optimizer refines them in place.
struct AlignmentState {
  std::vector<Rigid3d> world_from_cam;      // per view
  std::vector<double> focal;                // per view, pixels
  std::vector<std::vector<double>> depth;   // per view [H, W]
  std::vector<Sim3d> world_from_pair;       // per edge
};

// Edge score of the spanning tree: mean(C^{i,i}) * mean(C^{j,i}) on raw
// confidence, as the official edge_conf.
double EdgeScore(const PairPrediction& edge);

// The camera centre that puts a view's pixel rays closest to its points: the
// least-squares point of the rays, sum_k w_k (I - r_k r_k^T) (p_k - c) = 0,
// with r_k the pixel's ray at `focal` turned by `rotation` (world from
// camera) and p_k the pixel's point ([H*W*3]); a zero weight drops a pixel.
Eigen::Vector3d CentreOfRays(const Eigen::Matrix3d& rotation, double focal, int width, int height,
                             const std::vector<double>& points, const std::vector<float>& weights);

// REQUIRES: problem.Validate() is ok.
// World frame: camera i of the highest-scoring edge. Focal of view v: median of
// the Weiszfeld estimates over the edges (v, *). Pair similarities: Umeyama of
// both predicted point maps onto the initial global points, weights C.
StatusOr<AlignmentState> InitializeSpanningTree(const AlignProblem& problem,
                                                const AlignOptions& options);

}  // namespace fleetcal::align
