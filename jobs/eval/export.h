// Exports of the evaluation: camera trajectories in the TUM RGB-D format and
// coloured point clouds as binary PLY.
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "common/status.h"

namespace fleetcal::eval {

struct TimedPose {
  double timestamp = 0.0;
  Eigen::Matrix4d world_from_cam = Eigen::Matrix4d::Identity();  // camera-to-world
};

// One line per pose: "timestamp tx ty tz qx qy qz qw" (camera-to-world, the
// TUM convention), '#' comment header, 9 significant digits. Written durably.
std::string FormatTumTrajectory(const std::vector<TimedPose>& poses);
Status WriteTumTrajectory(const std::string& path, const std::vector<TimedPose>& poses);
// Parses that format ('#' lines and blank lines skipped); errors name the line.
StatusOr<std::vector<TimedPose>> ParseTumTrajectory(const std::string& text);
StatusOr<std::vector<TimedPose>> ReadTumTrajectory(const std::string& path);

struct ColoredPoint {
  Eigen::Vector3f position;
  std::array<uint8_t, 3> rgb{};
};
// binary_little_endian PLY: float x y z, uchar red green blue.
std::string FormatPly(const std::vector<ColoredPoint>& points);
Status WritePly(const std::string& path, const std::vector<ColoredPoint>& points);
// Reads back that format (exactly that header); errors say what differs.
StatusOr<std::vector<ColoredPoint>> ParsePly(const std::string& bytes);

}  // namespace fleetcal::eval
