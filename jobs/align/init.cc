#include "jobs/align/init.h"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <string>

#include "jobs/align/focal.h"

namespace fleetcal::align {
namespace {

double Mean(const std::vector<float>& v) {
  double s = 0.0;
  for (float x : v) s += x;
  return v.empty() ? 0.0 : s / static_cast<double>(v.size());
}

// Umeyama of `src` ([H,W,3], transformed by `pre`) onto `dst` (3 doubles per
// pixel) with weights `w`.
void AddMoments(const std::vector<float>& src, const std::vector<double>& dst,
                const std::vector<float>& w, CorrespondenceMoments* m) {
  const size_t n = w.size();
  for (size_t k = 0; k < n; ++k) {
    const Eigen::Vector3d s(src[3 * k], src[3 * k + 1], src[3 * k + 2]);
    const Eigen::Vector3d d(dst[3 * k], dst[3 * k + 1], dst[3 * k + 2]);
    m->Add(s, d, w[k]);
  }
}

std::vector<double> Transform(const Sim3d& t, const std::vector<float>& pts) {
  std::vector<double> out(pts.size());
  for (size_t k = 0; k + 2 < pts.size(); k += 3) {
    const Eigen::Vector3d p = t * Eigen::Vector3d(pts[k], pts[k + 1], pts[k + 2]);
    out[k] = p.x();
    out[k + 1] = p.y();
    out[k + 2] = p.z();
  }
  return out;
}

// Focal of every view from its own-frame point maps (Eq. 2): the median over
// the edges (v, *) is robust to one bad pair. A view that is only ever the
// second of its pairs (the last frame of a time-ordered graph) has no
// own-frame map and starts at the median focal of the others; the solver
// refines it like every focal.
StatusOr<std::vector<double>> EstimateFocals(const AlignProblem& problem, const std::vector<bool>& has_own_map,
                                             const AlignOptions& options) {
  const int n_views = problem.num_views;
  std::vector<double> focal(n_views, 0.0);
  std::vector<double> all_focals;
  for (int v = 0; v < n_views; ++v) {
    if (!has_own_map[v]) continue;
    std::vector<double> estimates;
    for (const auto& e : problem.edges) {
      if (e.i != v) continue;
      auto f = EstimateFocalWeiszfeld(e.pts_i, e.conf_i, problem.height, problem.width, options.focal_iterations);
      if (f.ok()) estimates.push_back(*f);
    }
    if (estimates.empty())
      return InvalidArgument("alignment init: no usable point map of view " + std::to_string(v) +
                             " in its own frame to estimate its focal");
    std::nth_element(estimates.begin(), estimates.begin() + estimates.size() / 2, estimates.end());
    focal[v] = estimates[estimates.size() / 2];
    all_focals.push_back(focal[v]);
  }
  if (all_focals.empty()) return InvalidArgument("alignment init: no view is the first of any edge");
  std::nth_element(all_focals.begin(), all_focals.begin() + all_focals.size() / 2, all_focals.end());
  for (int v = 0; v < n_views; ++v)
    if (!has_own_map[v]) focal[v] = all_focals[all_focals.size() / 2];
  return focal;
}

}  // namespace

double EdgeScore(const PairPrediction& edge) { return Mean(edge.conf_i) * Mean(edge.conf_j); }

Eigen::Vector3d CentreOfRays(const Eigen::Matrix3d& rotation, double focal, int width, int height,
                             const std::vector<double>& points, const std::vector<float>& weights) {
  Eigen::Matrix3d A = Eigen::Matrix3d::Zero();
  Eigen::Vector3d b = Eigen::Vector3d::Zero();
  for (int y = 0; y < height; ++y)
    for (int x = 0; x < width; ++x) {
      const size_t k = static_cast<size_t>(y) * width + x;
      if (weights[k] == 0) continue;
      const Eigen::Vector3d r = (rotation * BackProject(x, y, 1.0, focal, width, height)).normalized();
      const Eigen::Vector3d p(points[3 * k], points[3 * k + 1], points[3 * k + 2]);
      const Eigen::Matrix3d proj = Eigen::Matrix3d::Identity() - r * r.transpose();
      A += weights[k] * proj;
      b += weights[k] * proj * p;
    }
  return A.ldlt().solve(b);
}

StatusOr<AlignmentState> InitializeSpanningTree(const AlignProblem& problem,
                                                const AlignOptions& options) {
  const int n_views = problem.num_views;
  const int n_edges = static_cast<int>(problem.edges.size());
  const int H = problem.height, W = problem.width;
  const size_t P = static_cast<size_t>(H) * W;
  std::vector<double> score(n_edges);
  for (int e = 0; e < n_edges; ++e) score[e] = EdgeScore(problem.edges[e]);

  AlignmentState state;
  state.world_from_cam.resize(n_views);
  state.focal.assign(n_views, 0.0);
  state.depth.assign(n_views, std::vector<double>(P, 1.0));
  state.world_from_pair.resize(n_edges);

  // Which views have a map in their own frame (are the first of some edge):
  // those are placed along the spanning tree, the others from their rays.
  std::vector<bool> has_own_map(n_views, false);
  for (const auto& e : problem.edges) has_own_map[e.i] = true;
  if (!options.known_focals.empty()) {
    state.focal = options.known_focals;  // preset (known intrinsics): nothing to estimate
  } else {
    ASSIGN_OR_RETURN(state.focal, EstimateFocals(problem, has_own_map, options));
  }

  // Global points of each view, placed along the maximum spanning tree (Prim).
  std::vector<std::vector<double>> pts3d(n_views);
  const int best = static_cast<int>(std::max_element(score.begin(), score.end()) - score.begin());
  {
    const auto& e = problem.edges[best];
    pts3d[e.i] = Transform(Sim3d(), e.pts_i);
    pts3d[e.j] = Transform(Sim3d(), e.pts_j);
  }
  for (int placed = 2; placed < n_views; ++placed) {
    int pick = -1;
    for (int e = 0; e < n_edges; ++e) {
      const auto& ed = problem.edges[e];
      const bool a = !pts3d[ed.i].empty(), b = !pts3d[ed.j].empty();
      if (a != b && (pick < 0 || score[e] > score[pick])) pick = e;
    }
    if (pick < 0) return InvalidArgument("alignment init: pair graph is not connected");
    const auto& ed = problem.edges[pick];
    CorrespondenceMoments m;
    const bool from_i = !pts3d[ed.i].empty();
    // Eq. 3 along a tree edge: register the pair's prediction of the placed view
    // onto its global points, then move the other view's prediction with it.
    AddMoments(from_i ? ed.pts_i : ed.pts_j, pts3d[from_i ? ed.i : ed.j],
               from_i ? ed.conf_i : ed.conf_j, &m);
    auto sim = SolveSim3FromMoments(m);
    if (!sim.ok()) return sim.status().WithContext("alignment init, edge " + std::to_string(pick));
    if (from_i)
      pts3d[ed.j] = Transform(*sim, ed.pts_j);
    else
      pts3d[ed.i] = Transform(*sim, ed.pts_i);
  }

  // Camera pose of view v: Procrustes of its own-frame prediction (best edge
  // (v, *)) onto its global points; depth = z of the global points in that camera.
  for (int v = 0; v < n_views; ++v) {
    if (!has_own_map[v]) continue;
    int pick = -1;
    for (int e = 0; e < n_edges; ++e)
      if (problem.edges[e].i == v && (pick < 0 || score[e] > score[pick])) pick = e;
    const auto& ed = problem.edges[pick];
    CorrespondenceMoments m;
    AddMoments(ed.pts_i, pts3d[v], ed.conf_i, &m);
    auto sim = SolveSim3FromMoments(m);
    if (!sim.ok()) return sim.status().WithContext("alignment init, pose of view " + std::to_string(v));
    state.world_from_cam[v].rotation = sim->rotation;
    state.world_from_cam[v].translation = sim->translation;
  }
  // A view without an own-frame map: the rotation of the view it is best
  // paired with (frames of one drive turn little between them), and the centre
  // that puts its pixel rays closest to its global points, the least-squares
  // point of the rays: sum_k w_k (I - r_k r_k^T) (p_k - c) = 0.
  for (int v = 0; v < n_views; ++v) {
    if (has_own_map[v]) continue;
    int pick = -1;
    for (int e = 0; e < n_edges; ++e)
      if (problem.edges[e].j == v && (pick < 0 || score[e] > score[pick])) pick = e;
    const auto& ed = problem.edges[pick];
    const Eigen::Matrix3d R = state.world_from_cam[ed.i].rotation;
    state.world_from_cam[v].rotation = R;
    state.world_from_cam[v].translation = CentreOfRays(R, state.focal[v], W, H, pts3d[v], ed.conf_j);
  }
  for (int v = 0; v < n_views; ++v) {
    const Rigid3d& pose = state.world_from_cam[v];
    const Eigen::Matrix3d rotation = pose.rotation;
    const Eigen::Vector3d translation = pose.translation;
    std::vector<double> z(P);
    for (size_t k = 0; k < P; ++k) {
      const Eigen::Vector3d p(pts3d[v][3 * k], pts3d[v][3 * k + 1], pts3d[v][3 * k + 2]);
      z[k] = (rotation.transpose() * (p - translation)).z();
    }
    // Points behind the camera (outliers) start at the median depth instead.
    std::vector<double> positive;
    for (double d : z)
      if (d > 0.0 && std::isfinite(d)) positive.push_back(d);
    if (positive.empty())
      return InvalidArgument("alignment init: every point of view " + std::to_string(v) +
                             " is behind its camera");
    std::nth_element(positive.begin(), positive.begin() + positive.size() / 2, positive.end());
    const double median = positive[positive.size() / 2];
    for (size_t k = 0; k < P; ++k)
      state.depth[v][k] = (z[k] > 1e-3 * median && std::isfinite(z[k])) ? z[k] : median;
  }

  // Pair similarities onto the back-projected global points (both views).
  for (int e = 0; e < n_edges; ++e) {
    const auto& ed = problem.edges[e];
    CorrespondenceMoments m;
    for (int side = 0; side < 2; ++side) {
      const int v = side == 0 ? ed.i : ed.j;
      const auto& pts = side == 0 ? ed.pts_i : ed.pts_j;
      const auto& conf = side == 0 ? ed.conf_i : ed.conf_j;
      const Rigid3d& T = state.world_from_cam[v];
      for (int y = 0; y < H; ++y)
        for (int x = 0; x < W; ++x) {
          const size_t k = static_cast<size_t>(y) * W + x;
          const Eigen::Vector3d chi = T * BackProject(x, y, state.depth[v][k], state.focal[v], W, H);
          m.Add(Eigen::Vector3d(pts[3 * k], pts[3 * k + 1], pts[3 * k + 2]), chi, conf[k]);
        }
    }
    auto sim = SolveSim3FromMoments(m);
    if (!sim.ok()) return sim.status().WithContext("alignment init, pair " + std::to_string(e));
    state.world_from_pair[e] = *sim;
  }
  return state;
}

}  // namespace fleetcal::align
