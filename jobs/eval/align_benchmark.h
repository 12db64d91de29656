// Figures of `fleetcal bench align`: runs an aligner configuration on a
// benchmark file (jobs/align/benchmark_io.h) and scores it against the file's
// ground truth and outlier masks.
#pragma once

#include "jobs/align/align.h"
#include "jobs/align/align_with.h"
#include "jobs/align/benchmark_io.h"

namespace fleetcal::eval {

struct AlignerFigures {
  double seconds = 0.0;        // GlobalAlign wall time, initialization included
  double cpu_seconds = 0.0;    // process CPU time of the same call (all threads)
  double ate_m = 0.0;          // after Umeyama similarity alignment
  double afe_pct = 0.0;        // mean relative focal error, %
  double depth_rel_err = 0.0;  // median |s d - d_gt| / d_gt, s = ATE scale
  double rre_mean_deg = 0.0;   // mean relative rotation error over view pairs
  // Separation of the file's outlier pixels from inliers (inlier = positive).
  double auc_calibrated = 0.0;  // by the final weight w
  double auc_raw = 0.0;         // by raw confidence
  double pseudo_coverage = 0.0;      // kept pixels / all predicted pixels
  double pseudo_outlier_frac = 0.0;  // outliers among the kept
  double final_loss = 0.0;
  int iterations = 0;
};

// `optimize`: the inner solver (align::GlobalAlignWith); null: the one
// GlobalAlign picks from the options.
StatusOr<AlignerFigures> EvaluateAligner(const align::AlignBenchmark& bench, const align::AlignOptions& options,
                                         align::Optimizer optimize = nullptr);

struct OfficialFigures {
  bool present = false;
  double ate_m = 0.0;
  double afe_pct = 0.0;
  double depth_rel_err = 0.0;
};
StatusOr<OfficialFigures> EvaluateOfficial(const align::AlignBenchmark& bench);

}  // namespace fleetcal::eval
