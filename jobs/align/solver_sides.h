// What the CPU solvers (optimizer.cc's Eigen one and optimizer_ceres.cc) share
// around their inner solve: every pair side's weights, each pair's size, and
// the checks and hand-over of a finished solve.
#pragma once

#include <string>
#include <vector>

#include "jobs/align/optimizer.h"

namespace fleetcal::align {

// One side of an edge: view i's map (side 2e) or view j's (side 2e + 1).
struct Side {
  int edge = 0;
  int view = 0;
  const float* pts = nullptr;  // [P, 3] in the pair frame
  std::vector<float> base;     // C of Eq. 9, 0 where excluded
  std::vector<float> w;        // current weight (starts at C)
  std::vector<float> beta;     // IRLS weight of the squared residual
};

// Every side of the problem, and per edge z_e of Eq. 12 (the mean distance
// of both its maps' points to the pair frame's origin).
void MakeSides(const AlignProblem& problem, const AlignOptions& options, std::vector<Side>* sides,
               std::vector<double>* pair_norm);

// The end of a solve: an error naming `solver` when a view or the loss is not
// finite, else the sides' final weights moved into `weights`.
Status FinishSolve(const AlignmentState& state, double final_loss, const std::string& solver,
                   std::vector<Side>* sides, std::vector<PairWeights>* weights);

}  // namespace fleetcal::align
