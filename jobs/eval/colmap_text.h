// COLMAP's text model of an evaluated reconstruction (cameras.txt, images.txt,
// points3D.txt), what 3D Gaussian Splatting and NeRF pipelines read (it is how
// InstantSplat consumes DUSt3R's alignment).
//
// One PINHOLE camera per image, since the aligner fits one focal per view:
// fx = fy = the fitted focal, and the principal point at (W/2 + 0.5, H/2 +
// 0.5): COLMAP puts the centre of the top-left pixel at (0.5, 0.5), the
// aligner at (0, 0) with its principal point at (W/2, H/2). Each image's pose
// is world-to-camera as COLMAP stores it: QW QX QY QZ (Hamilton, w first, w >=
// 0) of R = R_wc^T and TX TY TZ = -R_wc^T c, so the camera centre is -R^T t.
// Images carry no 2D points and points no tracks: the cloud is dense (one point
// per pixel kept), not triangulated from features.
#pragma once

#include <string>
#include <vector>

#include "jobs/eval/export.h"
#include "jobs/eval/reconstruction.h"

namespace fleetcal::eval {

struct ColmapTextModel {
  std::string cameras;   // cameras.txt
  std::string images;    // images.txt
  std::string points3d;  // points3D.txt
};

ColmapTextModel FormatColmapText(const Reconstruction& r, const std::vector<ColoredPoint>& points);

// Writes cameras.txt, images.txt and points3D.txt into `dir` (created).
Status WriteColmapText(const std::string& dir, const ColmapTextModel& model);

}  // namespace fleetcal::eval
