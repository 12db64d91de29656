#include "jobs/align/pseudo_labels.h"

#include "jobs/align/align.h"

#include <algorithm>
#include <cmath>
#include <string>

namespace fleetcal::align {

namespace {

// The selecting score of pixel k of side `which` (0: view 1, 1: view 2) of edge e.
double Score(const PairPrediction& pred, const AlignedPair& pair, int which, size_t k, PseudoLabelScore score,
             ConfTransform transform) {
  if (score == PseudoLabelScore::kRaw) return ScaleConfidence(which ? pred.conf_j[k] : pred.conf_i[k], transform);
  return which ? pair.weight_j[k] : pair.weight_i[k];
}

// The score at the (1 - keep_fraction) quantile of the pixels of the sides in
// view 1 and/or view 2 of every edge.
double QuantileCutoff(const AlignProblem& problem, const std::vector<AlignedPair>& pairs,
                      const PseudoLabelOptions& options, ConfTransform transform, bool view1, bool view2) {
  const size_t P = static_cast<size_t>(problem.height) * problem.width;
  std::vector<double> all;
  all.reserve(problem.edges.size() * 2 * P);
  for (size_t e = 0; e < problem.edges.size(); ++e)
    for (int which = 0; which < 2; ++which)
      if (which == 0 ? view1 : view2)
        for (size_t k = 0; k < P; ++k)
          all.push_back(Score(problem.edges[e], pairs[e], which, k, options.score, transform));
  const size_t q = std::min(all.size() - 1, static_cast<size_t>((1.0 - options.keep_fraction) * all.size()));
  std::nth_element(all.begin(), all.begin() + static_cast<std::ptrdiff_t>(q), all.end());
  return all[q];
}

}  // namespace

Status PseudoLabelOptions::Check() const {
  if (!std::isfinite(cutoff)) return InvalidArgument("pseudo-label options: cutoff must be finite");
  if (!(keep_fraction >= 0.0 && keep_fraction <= 1.0))
    return InvalidArgument("pseudo-label options: keep_fraction must be in [0, 1]");
  return Status::Ok();
}

StatusOr<PseudoLabelSelection> SelectPseudoLabels(const AlignProblem& problem, const std::vector<AlignedPair>& pairs,
                                                  const PseudoLabelOptions& options, ConfTransform transform) {
  RETURN_IF_ERROR(options.Check());
  const size_t P = static_cast<size_t>(problem.height) * problem.width;
  if (problem.edges.empty() || P == 0) return InvalidArgument("pseudo-labels: the problem has no edges or no pixels");
  if (pairs.size() != problem.edges.size())
    return InvalidArgument("pseudo-labels: " + std::to_string(pairs.size()) + " aligned pairs for " +
                           std::to_string(problem.edges.size()) + " edges");
  for (size_t e = 0; e < pairs.size(); ++e) {
    const PairPrediction& pred = problem.edges[e];
    if (pairs[e].weight_i.size() != P || pairs[e].weight_j.size() != P || pred.conf_i.size() != P ||
        pred.conf_j.size() != P)
      return InvalidArgument("pseudo-labels: edge " + std::to_string(e) + " has weights or confidences of " +
                             "another size than the problem's " + std::to_string(problem.height) + "x" +
                             std::to_string(problem.width));
  }

  PseudoLabelSelection s;
  s.summary.cutoff_view1 = s.summary.cutoff_view2 = options.cutoff;
  if (options.keep_fraction > 0.0) {
    if (options.keep_by == KeepBy::kView) {
      s.summary.cutoff_view1 = QuantileCutoff(problem, pairs, options, transform, true, false);
      s.summary.cutoff_view2 = QuantileCutoff(problem, pairs, options, transform, false, true);
    } else {
      s.summary.cutoff_view1 = s.summary.cutoff_view2 = QuantileCutoff(problem, pairs, options, transform, true, true);
    }
  }
  s.valid_i.resize(pairs.size());
  s.valid_j.resize(pairs.size());
  for (size_t e = 0; e < pairs.size(); ++e) {
    s.valid_i[e].resize(P);
    s.valid_j[e].resize(P);
    for (size_t k = 0; k < P; ++k) {
      s.valid_i[e][k] = Score(problem.edges[e], pairs[e], 0, k, options.score, transform) > s.summary.cutoff_view1;
      s.valid_j[e][k] = Score(problem.edges[e], pairs[e], 1, k, options.score, transform) > s.summary.cutoff_view2;
    }
  }
  s.summary.coverage = CoverageOf(s.valid_i, s.valid_j);
  return s;
}

PseudoLabelCoverage CoverageOf(const std::vector<std::vector<uint8_t>>& valid_i,
                               const std::vector<std::vector<uint8_t>>& valid_j) {
  double kept1 = 0, kept2 = 0, total1 = 0, total2 = 0;
  for (const auto& m : valid_i) {
    for (uint8_t v : m) kept1 += v ? 1 : 0;
    total1 += static_cast<double>(m.size());
  }
  for (const auto& m : valid_j) {
    for (uint8_t v : m) kept2 += v ? 1 : 0;
    total2 += static_cast<double>(m.size());
  }
  PseudoLabelCoverage c;
  c.view1 = total1 > 0 ? kept1 / total1 : 0.0;
  c.view2 = total2 > 0 ? kept2 / total2 : 0.0;
  c.all = total1 + total2 > 0 ? (kept1 + kept2) / (total1 + total2) : 0.0;
  return c;
}

}  // namespace fleetcal::align
