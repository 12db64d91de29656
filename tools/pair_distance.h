#pragma once

// How well a pair's prediction measures the distance the camera moved: the
// figures behind docs/STUDY.md's finding that the test ATE is the error in
// the spacing of the trajectory, shared by `probe --ate` (test-frame edges)
// and `pretrain`'s held-out evaluation (training-like pairs).

#include <cstdint>
#include <vector>

#include <Eigen/Core>

namespace fleetcal::tools {

// One pair's maps at the model's resolution, both in view i's frame:
// [H*W*3] points, [H*W] confidences and ground-truth masks (nonzero: the
// pixel has a true depth), view i's true
// z-depth ([H*W], read where valid_i).
struct PairMaps {
  int width = 0, height = 0;
  const float* pts_i = nullptr;
  const float* pts_j = nullptr;
  const float* conf_j = nullptr;
  const float* gt_z_i = nullptr;
  const uint8_t* valid_i = nullptr;
  const uint8_t* valid_j = nullptr;
};

// How far the pair puts camera j from camera i, in metres, NaN when it
// cannot say. The pair's scale is the median ratio of view i's true depth to
// its predicted one; camera j's centre is the least-squares point of its
// pixel rays through its predicted points, the rays turned by the true
// relative rotation `i_from_j` and cast with the true `focal`, so that only
// the length of the predicted motion is measured. Pixels of view j without a
// true depth are left out: the sky's far points, whatever their confidence,
// would pull the centre by their distance.
double PredictedMotionLength(const PairMaps& maps, const Eigen::Matrix3d& i_from_j, double focal);

// Predicted against true motion lengths over a set of pairs (one gap).
// `error` is the mean of |predicted / true - 1|; `guess_error` the same for
// a model that predicts the set's median true length for every pair (it
// knows the typical motion, not this pair's); `correlation` Pearson's of
// predicted and true. A model that measures the motion scores an error
// below the guess's and a correlation near 1; one that guesses, a
// correlation near 0.
struct MotionLengthSkill {
  int pairs = 0;
  double error = 0;
  double guess_error = 0;
  double correlation = 0;
};
MotionLengthSkill MeasureMotionLengthSkill(const std::vector<double>& predicted, const std::vector<double>& truth);

}  // namespace fleetcal::tools
