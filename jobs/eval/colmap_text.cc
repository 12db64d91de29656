#include "jobs/eval/colmap_text.h"

#include <cstdio>

#include <Eigen/Geometry>

#include "common/fs.h"

namespace fleetcal::eval {

namespace {

template <typename... Args>
std::string Format(const char* fmt, Args... args) {
  char line[1024];
  std::snprintf(line, sizeof(line), fmt, args...);
  return line;
}

std::string CamerasText(const Reconstruction& r) {
  std::string out =
      "# Camera list with one line of data per camera:\n"
      "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n"
      "# Number of cameras: " + std::to_string(r.views.size()) + "\n";
  const double cx = 0.5 * r.width + 0.5, cy = 0.5 * r.height + 0.5;
  for (size_t k = 0; k < r.views.size(); ++k) {
    const double f = r.views[k].focal;
    out += Format("%zu PINHOLE %d %d %.17g %.17g %.17g %.17g\n", k + 1, r.width, r.height, f, f, cx, cy);
  }
  return out;
}

std::string ImagesText(const Reconstruction& r) {
  std::string out =
      "# Image list with two lines of data per image:\n"
      "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n"
      "#   POINTS2D[] as (X, Y, POINT3D_ID)\n"
      "# Number of images: " + std::to_string(r.views.size()) + ", mean observations per image: 0\n";
  for (size_t k = 0; k < r.views.size(); ++k) {
    const ReconstructionView& v = r.views[k];
    const Eigen::Matrix3d R_wc = v.world_from_cam.topLeftCorner<3, 3>();
    const Eigen::Matrix3d R_cw = R_wc.transpose();
    const Eigen::Vector3d t_cw = -R_cw * v.world_from_cam.topRightCorner<3, 1>();
    Eigen::Quaterniond q(R_cw);
    q.normalize();
    if (q.w() < 0) q.coeffs() = -q.coeffs();  // one of the two signs, for a stable file
    out += Format("%zu %.17g %.17g %.17g %.17g %.17g %.17g %.17g %zu ", k + 1, q.w(), q.x(), q.y(), q.z(),
                  t_cw.x(), t_cw.y(), t_cw.z(), k + 1);
    out += v.image_name + "\n\n";  // the empty line: no 2D points
  }
  return out;
}

std::string PointsText(const std::vector<ColoredPoint>& points) {
  std::string out =
      "# 3D point list with one line of data per point:\n"
      "#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n"
      "# Number of points: " + std::to_string(points.size()) + ", mean track length: 0\n";
  out.reserve(out.size() + 64 * points.size());
  for (size_t k = 0; k < points.size(); ++k) {
    const auto& p = points[k];
    out += Format("%zu %.9g %.9g %.9g %d %d %d 0\n", k + 1, p.position.x(), p.position.y(), p.position.z(),
                  p.rgb[0], p.rgb[1], p.rgb[2]);
  }
  return out;
}

}  // namespace

ColmapTextModel FormatColmapText(const Reconstruction& r, const std::vector<ColoredPoint>& points) {
  return {CamerasText(r), ImagesText(r), PointsText(points)};
}

Status WriteColmapText(const std::string& dir, const ColmapTextModel& model) {
  RETURN_IF_ERROR(MakeDirs(dir));
  for (const auto& [name, text] : {std::pair<const char*, const std::string*>{"cameras.txt", &model.cameras},
                                   {"images.txt", &model.images},
                                   {"points3D.txt", &model.points3d}}) {
    RETURN_IF_ERROR(WriteFileAtomic(dir + "/" + name, *text).WithContext("writing COLMAP model " + dir));
  }
  return Status::Ok();
}

}  // namespace fleetcal::eval
