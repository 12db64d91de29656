// LoRA3D robust multi-view point-map alignment (paper Sec. 3.2-3.3, 4.2-4.3,
// App. A.2-A.3) and calibrated-confidence pseudo-labels (Eq. 10).
//
// Usage (the calibrate / evaluate handlers):
//   AlignProblem problem = ...;         // DUSt3R outputs for a pair graph
//   AlignOptions options;               // paper defaults
//   options.robust = true;
//   StatusOr<AlignResult> r = GlobalAlign(problem, options);
//
// Conventions (those of DUSt3R and of testdata/dust3r/README.md):
// world_from_cam is camera-to-world, OpenCV axes (x right, y down, z forward),
// one focal per view in pixels, principal point (W/2, H/2), pixel (u, v) =
// (column, row) at integer coordinates, depth = camera z. Every image buffer is
// row-major [H, W] or [H, W, 3].
//
// The API is torch-free; the solver is Eigen on the CPU, or the same algorithm
// in libtorch on a CUDA device (see optimizer.h).
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "common/geometry.h"
#include "common/status.h"
#include "jobs/align/pseudo_labels.h"

namespace fleetcal::align {

// One directed edge (i, j) of the pair graph: DUSt3R(I_i, I_j).
struct PairPrediction {
  int i = 0;
  int j = 0;
  std::vector<float> pts_i;   // [H, W, 3] X^{i,i}: view i in camera i's frame
  std::vector<float> pts_j;   // [H, W, 3] X^{j,i}: view j in camera i's frame
  std::vector<float> conf_i;  // [H, W] raw DUSt3R confidence C^{i,i} (>= 1)
  std::vector<float> conf_j;  // [H, W] C^{j,i}
};

struct AlignProblem {
  int num_views = 0;
  int height = 0;  // all views share one size
  int width = 0;
  std::vector<PairPrediction> edges;
  // Checks sizes, finiteness, index ranges, that the graph is connected and
  // that every view is the first view of some edge (its own-frame point map is
  // what fixes its focal and pose at initialization).
  Status Validate() const;
};

enum class ConfTransform { kLog, kNone };

// The confidence on the aligner's scale: log C_raw (kLog, the official
// conf_trf) or C_raw itself. The one transform of the project: the aligner's
// Eq. 9 base weight (optimizer.h) and the raw pseudo-label score both use it.
inline float ScaleConfidence(float raw, ConfTransform transform) {
  return transform == ConfTransform::kLog ? std::log(std::max(raw, 1e-30f)) : raw;
}
// kAuto: the Eigen solver on "cpu", the libtorch one on any other device.
enum class AlignSolver { kAuto, kEigen, kTorch };

struct AlignOptions {
  // Confidence transform applied before anything else (official DUSt3R
  // conf_trf): the aligner's C is log(C_raw) by default. Raw DUSt3R confidence
  // is 1 + exp(x) >= 1, so the paper's thresholds (exclusion 0.5, cutoff 1.5)
  // only select anything on the log scale; see optimizer.h.
  ConfTransform conf_transform = ConfTransform::kLog;
  // Eq. 9 re-weighting on/off. Off = the plain aligner (weights = C, as the
  // official DUSt3R PointCloudOptimizer).
  bool robust = true;
  // Eq. 9 mu, relative to the pair's own scale: residuals are divided by the
  // pair point map's mean distance to its origin (Eq. 12's z, times the pair
  // scale), i.e. measured as if the pair were normalized like DUSt3R's training
  // targets, so the same mu works on metric and on up-to-scale predictions.
  // The paper's mu = 0.01 is in the official optimizer's world units, where the
  // pair scales' geometric mean is base_scale = 0.5: 0.02 relative. On the
  // reference benchmark (1-2 % range noise) relative 0.02 keeps 21 % of the
  // pixels as pseudo-labels, 0.04 keeps 34 % at 0.01 % outliers with the same
  // AUC and ATE, hence the default.
  double mu = 0.04;
  // Eq. 9 weight update every `reweight_period` outer iterations (the paper
  // updates every 10th of 300 Adam steps; one outer iteration here is a full
  // block update, see optimizer.h).
  int reweight_period = 1;
  // Plain iterations before the first Eq. 9 update: re-weighting around a
  // converged plain solution instead of the initialization (the residuals of
  // the initialization are dominated by its own error, not by the outliers).
  int robust_warmup_iterations = 30;
  // Points whose (transformed) confidence is below this never count (App. A.3).
  double exclusion_threshold = 0.5;
  // Which pixels become pseudo-labels (Sec. 3.4, Eq. 10; pseudo_labels.h).
  PseudoLabelOptions pseudo_labels;
  // Outer iterations and the relative loss decrease that counts as converged.
  int max_iterations = 200;
  double tolerance = 1e-5;
  // Weiszfeld iterations for the focal (Eq. 2).
  int focal_iterations = 10;
  // Worker threads of the CPU solver (>= 1).
  int threads = 1;
  // "cpu" or "cuda[:N]": where the libtorch solver runs.
  std::string device = "cpu";
  AlignSolver solver = AlignSolver::kAuto;
  // Known intrinsics (DUSt3R's preset_focal): one focal per view, pixels at
  // the problem's size, that initialization and the solver keep fixed instead
  // of estimating (Eq. 2) and refining them. Empty: every focal is fitted.
  std::vector<double> known_focals;

  Status Check() const;
};

struct AlignedView {
  Eigen::Matrix4d world_from_cam = Eigen::Matrix4d::Identity();  // camera-to-world
  Eigen::Matrix4d cam_from_world() const;
  double focal = 0.0;        // pixels
  std::vector<float> depth;  // [H, W] z-depth, world units
};

struct AlignedPair {
  int i = 0;
  int j = 0;
  Sim3d world_from_pair;  // sigma^{(i,j)} T^{(i,j)} of Eq. 6
  // Final calibrated weights w (Eq. 9; = transformed confidence when not robust,
  // 0 where excluded). [H, W]
  std::vector<float> weight_i;
  std::vector<float> weight_j;
  // Pseudo-labels (Eq. 10): optimized depths back-projected and moved into
  // camera i's frame, the layout of the predictions pts_i / pts_j. [H, W, 3]
  std::vector<float> label_i;
  std::vector<float> label_j;
  // [H, W] 1 = pseudo-label, as SelectPseudoLabels chose with the options'
  // pseudo_labels.
  std::vector<uint8_t> valid_i;
  std::vector<uint8_t> valid_j;
};

struct AlignResult {
  std::vector<AlignedView> views;
  std::vector<AlignedPair> pairs;  // same order as problem.edges
  // Eq. 6 objective with the final weights, normalized as the official code:
  // per edge the mean over pixels of w |e| for both views, summed, / #edges.
  double final_loss = 0.0;
  int iterations = 0;
  bool converged = false;
  double init_seconds = 0.0;
  double solve_seconds = 0.0;
  // The pseudo-labels' cutoffs and coverage (of all predicted pixels and of
  // each view of the pairs).
  PseudoLabelSummary pseudo_labels;
};

// The whole pipeline: focal (Eq. 2), pair Procrustes (Eq. 3), spanning-tree
// init, global optimization (Eq. 6 with Eq. 9 when robust), pseudo-labels
// (Eq. 10, SelectPseudoLabels).
// Errors: InvalidArgument for bad input or options, FailedPrecondition when
// the optimization produced non-finite values.
StatusOr<AlignResult> GlobalAlign(const AlignProblem& problem, const AlignOptions& options);

// Back-projection of Eq. 5: the camera-frame point of pixel (u, v) at depth d.
inline Eigen::Vector3d BackProject(int u, int v, double depth, double focal, int width, int height) {
  return Eigen::Vector3d(depth * (u - 0.5 * width) / focal, depth * (v - 0.5 * height) / focal, depth);
}

}  // namespace fleetcal::align
