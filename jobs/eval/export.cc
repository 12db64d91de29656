#include "jobs/eval/export.h"

#include <cmath>
#include <cstdio>
#include <cstring>
#include <sstream>

#include <Eigen/Geometry>

#include "common/fs.h"
#include "common/geometry.h"

namespace fleetcal::eval {

std::string FormatTumTrajectory(const std::vector<TimedPose>& poses) {
  std::string out = "# timestamp tx ty tz qx qy qz qw (camera-to-world)\n";
  char line[512];
  for (const auto& p : poses) {
    const Rigid3d T = Rigid3d::FromMatrix(p.world_from_cam);
    const Eigen::Quaterniond q(T.rotation);
    std::snprintf(line, sizeof(line), "%.9g %.9g %.9g %.9g %.9g %.9g %.9g %.9g\n", p.timestamp,
                  T.translation.x(), T.translation.y(), T.translation.z(), q.x(), q.y(), q.z(), q.w());
    out += line;
  }
  return out;
}

Status WriteTumTrajectory(const std::string& path, const std::vector<TimedPose>& poses) {
  return WriteFileAtomic(path, FormatTumTrajectory(poses)).WithContext("writing trajectory " + path);
}

StatusOr<std::vector<TimedPose>> ParseTumTrajectory(const std::string& text) {
  std::vector<TimedPose> poses;
  std::istringstream in(text);
  std::string line;
  int number = 0;
  while (std::getline(in, line)) {
    ++number;
    const size_t first = line.find_first_not_of(" \t\r");
    if (first == std::string::npos || line[first] == '#') continue;
    std::istringstream fields(line);
    double v[8];
    for (double& x : v)
      if (!(fields >> x))
        return InvalidArgument("TUM trajectory line " + std::to_string(number) +
                               ": expected 8 numbers 'timestamp tx ty tz qx qy qz qw'");
    std::string extra;
    if (fields >> extra)
      return InvalidArgument("TUM trajectory line " + std::to_string(number) + ": more than 8 fields");
    for (double x : v)
      if (!std::isfinite(x)) return InvalidArgument("TUM trajectory line " + std::to_string(number) + ": non-finite value");
    Eigen::Quaterniond q(v[7], v[4], v[5], v[6]);
    if (q.norm() < 1e-6)
      return InvalidArgument("TUM trajectory line " + std::to_string(number) + ": zero quaternion");
    q.normalize();
    TimedPose p;
    p.timestamp = v[0];
    p.world_from_cam.topLeftCorner<3, 3>() = q.toRotationMatrix();
    p.world_from_cam.topRightCorner<3, 1>() = Eigen::Vector3d(v[1], v[2], v[3]);
    poses.push_back(p);
  }
  return poses;
}

StatusOr<std::vector<TimedPose>> ReadTumTrajectory(const std::string& path) {
  ASSIGN_OR_RETURN(std::string text, ReadFile(path));
  auto poses = ParseTumTrajectory(text);
  if (!poses.ok()) return poses.status().WithContext(path);
  return poses;
}

namespace {
std::string PlyHeader(size_t vertices) {
  return "ply\nformat binary_little_endian 1.0\nelement vertex " + std::to_string(vertices) +
         "\nproperty float x\nproperty float y\nproperty float z\n"
         "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n";
}
}  // namespace

std::string FormatPly(const std::vector<ColoredPoint>& points) {
  std::string out = PlyHeader(points.size());
  const size_t header = out.size();
  out.resize(header + 15 * points.size());
  char* dst = out.data() + header;
  for (const auto& p : points) {
    // x86 and ARM hosts are little-endian, as the format says.
    std::memcpy(dst, p.position.data(), 12);
    std::memcpy(dst + 12, p.rgb.data(), 3);
    dst += 15;
  }
  return out;
}

StatusOr<std::vector<ColoredPoint>> ParsePly(const std::string& bytes) {
  const std::string end = "end_header\n";
  const size_t header_end = bytes.find(end);
  if (bytes.rfind("ply\nformat binary_little_endian 1.0\nelement vertex ", 0) != 0 || header_end == std::string::npos)
    return InvalidArgument("PLY: not a binary little-endian PLY with a vertex element");
  const std::string header = bytes.substr(0, header_end + end.size());
  std::istringstream in(header.substr(header.find("element vertex ") + 15));
  size_t n = 0;
  if (!(in >> n)) return InvalidArgument("PLY: bad vertex count");
  if (header != PlyHeader(n))
    return InvalidArgument("PLY: properties are not float x y z, uchar red green blue");
  const size_t body = header.size();
  if (bytes.size() != body + 15 * n)
    return InvalidArgument("PLY: " + std::to_string(n) + " vertices need " + std::to_string(15 * n) +
                           " bytes after the header, got " + std::to_string(bytes.size() - body));
  std::vector<ColoredPoint> points(n);
  const char* src = bytes.data() + body;
  for (auto& p : points) {
    std::memcpy(p.position.data(), src, 12);
    std::memcpy(p.rgb.data(), src + 12, 3);
    src += 15;
  }
  return points;
}

Status WritePly(const std::string& path, const std::vector<ColoredPoint>& points) {
  return WriteFileAtomic(path, FormatPly(points)).WithContext("writing point cloud " + path);
}

}  // namespace fleetcal::eval
