// The alignment objective of optimizer.h with Ceres as the inner solver
// (optimizer_ceres.cc): the same residuals, IRLS and Eq. 9 weights, schedule
// and gauge, Levenberg-Marquardt on all parameters at once with the depths
// eliminated by DENSE_SCHUR. On the CPU, options.threads threads. `fleetcal
// bench align` runs it beside the Eigen solver through GlobalAlignWith.
#pragma once

#include <vector>

#include "jobs/align/align_with.h"

namespace fleetcal::align {

StatusOr<OptimizerReport> OptimizeAlignmentCeres(const AlignProblem& problem, const AlignOptions& options,
                                                 AlignmentState* state, std::vector<PairWeights>* weights);

}  // namespace fleetcal::align
