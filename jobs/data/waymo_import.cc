#include "jobs/data/waymo_import.h"

#include <filesystem>
#include <fstream>

#include <nlohmann/json.hpp>

#include "jobs/data/segment.h"
#include "jobs/data/tfrecord.h"
#include "waymo_frame.pb.h"

namespace fleetcal::data {
namespace fs = std::filesystem;
namespace {

StatusOr<Eigen::Matrix4d> ToMatrix(const waymo::Transform& t, const std::string& what) {
  if (t.transform_size() != 16) {
    return InvalidArgument(what + " has " + std::to_string(t.transform_size()) + " values, expected 16 (4x4)");
  }
  Eigen::Matrix4d m;
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) m(r, c) = t.transform(r * 4 + c);
  return m;
}

Status WriteBytes(const std::string& path, const std::string& bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(bytes.data(), std::streamsize(bytes.size()));
  out.flush();
  if (!out) return IoError(path + ": cannot write");
  return Status::Ok();
}

}  // namespace

Eigen::Matrix4d WaymoCamFromOpenCvCam() {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  // OpenCV z (forward) is Waymo x, OpenCV x (right) is Waymo -y, OpenCV y
  // (down) is Waymo -z.
  m.topLeftCorner<3, 3>() << 0, 0, 1,
                             -1, 0, 0,
                             0, -1, 0;
  return m;
}

StatusOr<WaymoImportResult> ImportWaymoSegment(const std::string& tfrecord_path, const std::string& out_dir,
                                               const WaymoImportOptions& options) {
  std::error_code ec;
  const fs::path target = fs::path(out_dir).lexically_normal();
  if (target.empty()) return InvalidArgument("import-waymo: empty --out");
  if (fs::exists(target, ec) && !options.overwrite) {
    return AlreadyExists(target.string() + ": exists (remove it or pass --force)");
  }
  ASSIGN_OR_RETURN(auto reader, TFRecordReader::Open(tfrecord_path));
  if (!target.parent_path().empty()) fs::create_directories(target.parent_path(), ec);
  const fs::path tmp = target.string() + ".tmp-import";
  fs::remove_all(tmp, ec);
  if (!fs::create_directories(tmp / "images", ec)) return IoError(tmp.string() + ": cannot create: " + ec.message());
  struct Cleanup {
    fs::path dir;
    bool armed = true;
    ~Cleanup() {
      std::error_code e;
      if (armed) fs::remove_all(dir, e);
    }
  } cleanup{tmp};

  WaymoImportResult result;
  bool have_calibration = false;
  Eigen::Matrix4d vehicle_from_cam = Eigen::Matrix4d::Identity();
  Intrinsics k;
  int width = 0, height = 0;
  std::string poses, record;
  const Eigen::Matrix4d axes = WaymoCamFromOpenCvCam();
  for (;;) {
    ASSIGN_OR_RETURN(bool more, reader->Next(&record));
    if (!more) break;
    const int n = int(reader->records_read()) - 1;
    const std::string where = tfrecord_path + ": frame " + std::to_string(n);
    waymo::Frame frame;
    if (!frame.ParseFromString(record)) return DataLoss(where + ": not a Waymo Frame protobuf");
    if (!have_calibration) {
      result.id = frame.context().name();
      for (const auto& cal : frame.context().camera_calibrations()) {
        if (int(cal.name()) != options.camera) continue;
        if (cal.intrinsic_size() < 4) return InvalidArgument(where + ": camera intrinsics need f_u, f_v, c_u, c_v");
        k = {cal.intrinsic(0), cal.intrinsic(1), cal.intrinsic(2), cal.intrinsic(3)};
        ASSIGN_OR_RETURN(vehicle_from_cam, ToMatrix(cal.extrinsic(), where + ": camera extrinsic"));
        width = cal.width();
        height = cal.height();
        have_calibration = true;
      }
      if (!have_calibration) {
        return InvalidArgument(where + ": no calibration for camera " + std::to_string(options.camera) +
                               " in the first frame's context");
      }
      if (result.id.empty()) result.id = fs::path(tfrecord_path).stem().string();
    }
    const waymo::CameraImage* image = nullptr;
    for (const auto& im : frame.images()) {
      if (int(im.name()) == options.camera) image = &im;
    }
    if (image == nullptr) return InvalidArgument(where + ": no image of camera " + std::to_string(options.camera));
    if (!frame.has_pose()) return InvalidArgument(where + ": no vehicle pose");
    ASSIGN_OR_RETURN(Eigen::Matrix4d world_from_vehicle, ToMatrix(frame.pose(), where + ": vehicle pose"));
    char name[32];
    std::snprintf(name, sizeof(name), "%06d.jpg", n);
    const std::string path = (tmp / "images" / name).string();
    RETURN_IF_ERROR(WriteBytes(path, image->image()));
    auto header = ReadImageHeader(path);
    if (!header.ok()) return header.status().WithContext(where);
    if (width <= 0 || height <= 0) {
      width = header->width;
      height = header->height;
    }
    if (header->width != width || header->height != height) {
      return InvalidArgument(where + ": image is " + std::to_string(header->width) + "x" +
                             std::to_string(header->height) + ", calibration says " + std::to_string(width) +
                             "x" + std::to_string(height));
    }
    poses += FormatPoseLine(n, world_from_vehicle * vehicle_from_cam * axes);
    ++result.frames;
  }
  if (result.frames == 0) return InvalidArgument(tfrecord_path + ": no frames");
  nlohmann::json meta = {
      {"id", result.id},
      {"camera", options.camera == 1 ? "FRONT" : "camera_" + std::to_string(options.camera)},
      {"width", width},
      {"height", height},
      {"fps", 10},
      {"intrinsics", {{"fx", k.fx}, {"fy", k.fy}, {"cx", k.cx}, {"cy", k.cy}}},
      {"source", {{"importer", "fleetcal import-waymo"}, {"tfrecord", fs::path(tfrecord_path).filename().string()}}},
  };
  RETURN_IF_ERROR(WriteBytes((tmp / "meta.json").string(), meta.dump(2) + "\n"));
  RETURN_IF_ERROR(WriteBytes((tmp / "poses.txt").string(), poses));
  // The written segment must read back as one before it becomes visible.
  auto check = ReadNativeSegment(tmp.string());
  if (!check.ok()) return check.status().WithContext("import-waymo: written segment does not validate");
  if (fs::exists(target, ec)) fs::remove_all(target, ec);
  fs::rename(tmp, target, ec);
  if (ec) return IoError(target.string() + ": cannot move the imported segment in place: " + ec.message());
  cleanup.armed = false;
  return result;
}

}  // namespace fleetcal::data
