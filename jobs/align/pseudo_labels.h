// Pseudo-label selection (paper Sec. 3.4, Eq. 10): which pixels of the
// aligned pair point maps become training labels. One implementation for the
// calibrate job, GlobalAlign and `fleetcal bench align`, so that what the
// benchmark and align_test measure is the selection that ships.
//
// A pixel is a label where its score is strictly above the cutoff. The score
// is the calibrated weight w of Eq. 9 (the method) or the pixel's own
// confidence on the aligner's scale (the Fig. 7 ablation, "raw"). With
// keep_fraction > 0 the cutoff is not absolute but the score at that
// quantile, over the whole scene or over each view of the pairs on its own.
// Strictly above: a pixel of weight 0 (excluded by the aligner) is never a
// label, even when ties at 0 leave fewer labels than the fraction asks for.
#pragma once

#include <cstdint>
#include <vector>

#include "common/status.h"

namespace fleetcal::align {

// align.h includes this header (its options and result carry the types below).
struct AlignProblem;
struct AlignedPair;
enum class ConfTransform;

enum class PseudoLabelScore {
  kCalibrated,  // the final Eq. 9 weight w
  kRaw,         // the predicted confidence, transformed, without exclusion
};

// Over which pixels keep_fraction's quantile is taken.
enum class KeepBy {
  kScene,  // every predicted pixel of the problem at once
  kView,   // view 1's maps (the pairs' own depth) and view 2's (their motion) each on their own
};

struct PseudoLabelOptions {
  double cutoff = 1.5;  // the paper's, on the log-confidence scale
  PseudoLabelScore score = PseudoLabelScore::kCalibrated;
  // 0: the absolute cutoff. In (0, 1]: keep this top fraction by score, for
  // models whose confidence scale is not DUSt3R's.
  double keep_fraction = 0.0;
  KeepBy keep_by = KeepBy::kScene;

  Status Check() const;
};

// Fractions of the predicted pixels that are labels: of all, of the pairs'
// view 1 maps and of their view 2 maps.
struct PseudoLabelCoverage {
  double all = 0.0;
  double view1 = 0.0;
  double view2 = 0.0;
};

struct PseudoLabelSummary {
  // The score cutoffs used for view 1 and view 2 (equal unless keep_by kView).
  double cutoff_view1 = 0.0;
  double cutoff_view2 = 0.0;
  PseudoLabelCoverage coverage;
};

struct PseudoLabelSelection {
  // Per edge, in the order of problem.edges: [H, W], 1 = label.
  std::vector<std::vector<uint8_t>> valid_i;
  std::vector<std::vector<uint8_t>> valid_j;
  PseudoLabelSummary summary;
};

// Eq. 10's selection on an aligned problem. `pairs` is the aligner's output
// for problem.edges (same order; only the weights are read); `transform` is
// the confidence transform the aligner used (the scale of the raw score).
// Errors: InvalidArgument for bad options or pairs that do not match the problem.
StatusOr<PseudoLabelSelection> SelectPseudoLabels(const AlignProblem& problem, const std::vector<AlignedPair>& pairs,
                                                  const PseudoLabelOptions& options, ConfTransform transform);

// The coverage of per-edge masks (e.g. after a caller narrowed them further).
PseudoLabelCoverage CoverageOf(const std::vector<std::vector<uint8_t>>& valid_i,
                               const std::vector<std::vector<uint8_t>>& valid_j);

}  // namespace fleetcal::align
