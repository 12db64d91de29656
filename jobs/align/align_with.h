// GlobalAlign with a chosen inner solver: the same validation,
// initialization and pseudo-labels around whichever function refines the
// state (OptimizeAlignment, OptimizeAlignmentTorch, OptimizeAlignmentCeres).
// `fleetcal bench align` runs its solver comparison through it.
#pragma once

#include <vector>

#include "jobs/align/optimizer.h"

namespace fleetcal::align {

using Optimizer = StatusOr<OptimizerReport> (*)(const AlignProblem& problem, const AlignOptions& options,
                                                AlignmentState* state, std::vector<PairWeights>* weights);

// GlobalAlign is GlobalAlignWith the solver options.solver and device pick.
StatusOr<AlignResult> GlobalAlignWith(const AlignProblem& problem, const AlignOptions& options, Optimizer optimize);

}  // namespace fleetcal::align
