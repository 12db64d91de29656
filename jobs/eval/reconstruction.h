// The cameras of an evaluated reconstruction, as the evaluate job stores them
// (artifact "cameras_calibrated.json"): what a downstream tool needs beside the
// point cloud (PLY) to rebuild the scene: per test frame the image it came
// from, its fitted focal and its aligned pose, all at the model's resolution.
//
// Conventions: those of the aligner (jobs/align/align.h): one focal per view
// in pixels, principal point (W/2, H/2) with pixel (u, v) at integer
// coordinates, world_from_cam camera-to-world with OpenCV axes.
#pragma once

#include <string>
#include <vector>

#include <Eigen/Core>

#include "common/status.h"

namespace fleetcal::eval {

struct ReconstructionView {
  std::string image_name;  // the segment frame's file name (no folder)
  double timestamp = 0;    // seconds, as in the TUM trajectory
  double focal = 0;        // pixels at width x height
  Eigen::Matrix4d world_from_cam = Eigen::Matrix4d::Identity();
};

struct Reconstruction {
  std::string scene;
  // The frames as the model saw them: resized (long side image_size) and
  // centre-cropped from the segment's images.
  int width = 0;
  int height = 0;
  std::vector<ReconstructionView> views;
};

// JSON: {scene, width, height, views: [{image, t, focal, world_from_cam: 16
// numbers row-major}]}, doubles at full precision.
std::string FormatReconstruction(const Reconstruction& r);
// Errors name the field and the view.
StatusOr<Reconstruction> ParseReconstruction(const std::string& text);

}  // namespace fleetcal::eval
