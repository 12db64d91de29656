// Evaluation metrics of the paper (Sec. 4.1, App. A.1): ATE, AFE, relative
// rotation error, the normalized pairwise point error (Eq. 11-12), point cloud
// accuracy / completeness, and the ROC AUC used to judge calibrated confidence.
#pragma once

#include <cstdint>
#include <vector>

#include <Eigen/Core>

#include "common/geometry.h"
#include "common/status.h"

namespace fleetcal::eval {

struct AteResult {
  double rmse = 0.0;  // metres (ground-truth units)
  Sim3d gt_from_est;  // the Umeyama similarity applied to the estimate
  // The residuals split along the ground truth's direction of travel (first
  // to last centre) and across it: along^2 + cross^2 = rmse^2. A driving
  // segment's ATE is mostly along-track when the estimate gets the speed
  // profile wrong and mostly cross-track when it gets the heading wrong.
  // NaN when the first and last true centres coincide.
  double along_rmse = 0.0;
  double cross_rmse = 0.0;
  // Mean of | |aligned step| / |true step| - 1 | over consecutive cameras
  // (steps of true length 0 skipped; NaN when all are): how far the distance
  // between neighbouring cameras is off, once the similarity fixed the scale.
  double step_length_err = 0.0;
};

// Absolute trajectory error: RMSE of camera centres after the least-squares
// similarity alignment (Umeyama with scale) of the estimate onto the truth.
// Needs >= 3 non-collinear centres... or exactly-collinear ones with 2+ views:
// a straight trajectory leaves the roll about it free, which does not change
// the centres, so collinear input is handled by a rotation-free fallback.
StatusOr<AteResult> ComputeAte(const std::vector<Eigen::Vector3d>& est_centres,
                               const std::vector<Eigen::Vector3d>& gt_centres);
// Same from camera-to-world poses (centres = translation columns).
StatusOr<AteResult> ComputeAteFromPoses(const std::vector<Eigen::Matrix4d>& est_world_from_cam,
                                        const std::vector<Eigen::Matrix4d>& gt_world_from_cam);

// The ATE of a trajectory collapsed to one point (every camera at the same
// place): the RMS distance of the ground-truth centres from their mean. An
// estimate near it has recovered no motion at all. NaN for no poses.
double CollapsedAte(const std::vector<Eigen::Vector3d>& gt_centres);

// The middle value of `v` (the upper of the middle two for an even count; a
// value of `v`, not a mean), 0 when empty.
double Median(std::vector<double> v);

// The median of the finite values of `v` (the mean of the middle two for an
// even count), NaN when none is finite: how the study and the probe summarize
// per-segment figures, some of which are missing.
double MedianOfFinite(std::vector<double> v);

// Mean of |f - f_gt| / f_gt (a fraction; AFE in % is 100x).
StatusOr<double> MeanRelativeFocalError(const std::vector<double>& est, const std::vector<double>& gt);

struct RotationErrorStats {
  double mean_deg = 0.0;
  double max_deg = 0.0;
};
// Over all ordered view pairs (a, b): angle between the estimated and true
// relative rotations R_a^T R_b (gauge-free).
StatusOr<RotationErrorStats> RelativeRotationError(const std::vector<Eigen::Matrix4d>& est_world_from_cam,
                                                   const std::vector<Eigen::Matrix4d>& gt_world_from_cam);

// Eq. 11-12: mean over valid pixels of |X / z - Xgt / zgt| where z, zgt are the
// mean distances of the pair's valid points to the origin (both views).
// Points [H*W*3] in camera i's frame; valid [H*W] (empty = all valid).
StatusOr<double> PairwisePointError(const std::vector<float>& pred_i, const std::vector<float>& pred_j,
                                    const std::vector<float>& gt_i, const std::vector<float>& gt_j,
                                    const std::vector<uint8_t>& valid_i,
                                    const std::vector<uint8_t>& valid_j);

struct AccuracyCompleteness {
  double accuracy = 0.0;      // mean distance estimate -> nearest ground truth point
  double completeness = 0.0;  // mean distance ground truth -> nearest estimated point
  double accuracy_median = 0.0;
  double completeness_median = 0.0;
};
// Nearest neighbours through nanoflann kd-trees. Points are 3xN.
StatusOr<AccuracyCompleteness> ComputeAccuracyCompleteness(const Eigen::Matrix3Xd& estimate,
                                                           const Eigen::Matrix3Xd& ground_truth);

// Area under the ROC curve of `scores` separating positives (label 1) from
// negatives (label 0): the probability that a random positive scores above a
// random negative, ties counting one half (Mann-Whitney U).
StatusOr<double> RocAuc(const std::vector<double>& scores, const std::vector<uint8_t>& labels);

// Median of |s * d - d_gt| / d_gt over pixels with d_gt > 0 (s: e.g. the ATE
// similarity's scale, putting the estimate in ground-truth units).
StatusOr<double> MedianRelativeDepthError(const std::vector<float>& depth, const std::vector<float>& gt,
                                          double scale);

}  // namespace fleetcal::eval
