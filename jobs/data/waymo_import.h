// Waymo Open Dataset import: one segment's tfrecord of Frame protobufs to a
// native segment (FRONT camera JPEGs, intrinsics, camera-to-world poses).
#pragma once

#include <string>

#include <Eigen/Core>

#include "common/status.h"

namespace fleetcal::data {

struct WaymoImportOptions {
  int camera = 1;          // CameraName: 1 = FRONT
  bool overwrite = false;  // replace an existing output folder
};

struct WaymoImportResult {
  std::string id;  // the context name of the segment
  int frames = 0;
};

// Waymo's camera frame (x forward, y left, z up) from OpenCV's (x right,
// y down, z forward).
Eigen::Matrix4d WaymoCamFromOpenCvCam();

// Reads every record of `tfrecord_path` (CRC-checked) and writes the native
// segment to `out_dir`: meta.json (id = context name, FRONT intrinsics),
// images/NNNNNN.jpg (the JPEG bytes as stored), poses.txt with
//   world_from_cam = Frame.pose (vehicle to world) * extrinsic (camera to
//                    vehicle) * WaymoCamFromOpenCvCam().
// Everything is written into a temporary sibling folder that is renamed at
// the end, so a failed import leaves nothing at `out_dir`.
StatusOr<WaymoImportResult> ImportWaymoSegment(const std::string& tfrecord_path, const std::string& out_dir,
                                               const WaymoImportOptions& options = {});

}  // namespace fleetcal::data
