// The evaluate job's coloured point cloud (calibrated.ply) as the scene and
// job pages draw it with WebGL: a bounded, uniformly drawn subsample of the
// points and the cameras of the same alignment (trajectory_calibrated.txt,
// whose world frame the cloud is in), so a browser never receives the whole
// reconstruction of a long segment.
//
// {job, points_total, points_shown, max_points, positions:[x,y,z,...],
//  colors:[r,g,b,...] (0-255), bounds:{min:[x,y,z], max:[x,y,z]},
//  cameras:[{centre:[x,y,z], rotation:[9, row-major world_from_cam]}],
//  [cameras_error] (why the cameras are missing)}
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "common/status.h"
#include "scheduler/trajectory_view.h"

namespace fleetcal::scheduler::web {

struct CloudPoint {
  float x = 0, y = 0, z = 0;
  uint8_t r = 0, g = 0, b = 0;
};

// A binary_little_endian PLY whose first element is "vertex" with scalar
// properties x, y, z (and red, green, blue; grey without). Errors say what
// of the header or the data is wrong.
StatusOr<std::vector<CloudPoint>> ParsePly(const std::string& bytes);

// At most `max_points` of `points`, drawn uniformly with a fixed seed (the
// same ones on every request; each view keeps about its share) and kept in
// file order, with the cameras of `cameras`; a camera whose rotation is not
// a rotation is left out.
nlohmann::json PointCloudViewOf(const std::string& job, const std::vector<CloudPoint>& points,
                                const std::vector<TumPose>& cameras, int max_points);

}  // namespace fleetcal::scheduler::web
