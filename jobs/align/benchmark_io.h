// Reads an alignment benchmark file (the format of
// testdata/dust3r/ga_64x48.safetensors): DUSt3R pair predictions
// with ground truth, outlier masks and the official aligner's result.
#pragma once

#include <string>
#include <vector>

#include <Eigen/Core>

#include "jobs/align/align.h"

namespace fleetcal::align {

struct AlignBenchmark {
  AlignProblem problem;
  std::vector<Eigen::Matrix4d> gt_world_from_cam;  // camera-to-world
  std::vector<double> gt_focal;
  std::vector<std::vector<float>> gt_depth;        // [H, W] per view
  // Per edge, 1 where the pixel is a gross outlier. [H, W] each.
  std::vector<std::vector<uint8_t>> outlier_i, outlier_j;
  // The official aligner's result (empty when the file has none).
  std::vector<Eigen::Matrix4d> official_world_from_cam;
  std::vector<double> official_focal;
};

StatusOr<AlignBenchmark> LoadAlignBenchmark(const std::string& path);

}  // namespace fleetcal::align
