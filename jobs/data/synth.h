// Synthetic driving segments with exact ground truth: procedural streets
// (road, lane markings, kerbs and sidewalks, facades with windows, parked and
// moving cars, poles, trees) seen by a forward camera at 5-15 m/s and 10 fps,
// rendered by analytic ray casting against boxes, vertical cylinders and
// spheres. The ray through pixel (u, v) is K^-1 (u, v, 1), so the hit parameter
// is the z-depth itself. Geometry depends only on the scene seed; the domain
// changes lighting, exposure, fog, noise and camera height, so the same street
// seen at day and at night gives a clean domain shift.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "common/status.h"
#include "jobs/data/segment.h"

namespace fleetcal::data {

// kTruck: daylight as kDay, seen from a higher camera with a longer lens.
enum class SynthDomain { kDay, kDusk, kNight, kFog, kTruck };
StatusOr<SynthDomain> ParseSynthDomain(const std::string& name);
const char* SynthDomainName(SynthDomain domain);

// What stands beside the road. kStreet: facades, parked cars, poles and trees,
// whose sizes and places tell the depth from one image. kClutter: textured
// boxes, spheres and columns of every size (0.3-8 m, log-uniform) at every
// distance and height, with a swaying, turning camera; one image says little
// about their depth, so a model trained on them has to use the second view.
enum class SynthScenery { kStreet, kClutter };
StatusOr<SynthScenery> ParseSynthScenery(const std::string& name);
const char* SynthSceneryName(SynthScenery scenery);

struct SynthOptions {
  int frames = 200;
  int width = 512;
  int height = 384;
  SynthDomain domain = SynthDomain::kDay;
  SynthScenery scenery = SynthScenery::kStreet;
  uint64_t seed = 0;
  // Cars driving along the street; they break the static-scene assumption a
  // little, as real traffic does. -1: 0 to 2 per segment, from the seed.
  int moving_cars = -1;
  double fps = 10;
  // Replace segment folders that already exist (else that is an error).
  bool overwrite = false;
  // Segments rendered in parallel by WriteSynthSet (each one single-threaded).
  int threads = 1;
  Status Validate() const;
};

struct SynthFrame {
  cv::Mat rgb;    // [H, W, 3] CV_8UC3, R G B
  cv::Mat depth;  // [H, W] CV_32F z-depth in metres, 0 for sky
  Eigen::Matrix4d world_from_cam = Eigen::Matrix4d::Identity();
};

class SynthScene {
 public:
  // One street and camera path; `scene_seed` fixes the geometry, intrinsics
  // and trajectory, `options.domain` the look.
  static std::unique_ptr<SynthScene> Generate(uint64_t scene_seed, const SynthOptions& options);
  ~SynthScene();

  const Intrinsics& intrinsics() const;
  int num_frames() const;
  Eigen::Matrix4d WorldFromCam(int frame) const;
  SynthFrame Render(int frame) const;

  struct Impl;

 private:
  explicit SynthScene(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

// The scene seed of segment `index` of a set made with `seed`.
uint64_t SynthSceneSeed(uint64_t seed, int index);

// Renders one segment into `dir` in the native layout (meta.json, images/,
// depth/ (16-bit mm, 0 beyond 65.535 m or sky), poses.txt). Written into a
// temporary sibling folder and renamed, so a failed run leaves nothing.
Status WriteSynthSegment(const std::string& dir, const std::string& id, uint64_t scene_seed,
                         const SynthOptions& options);

struct SynthSegmentEntry {
  std::string id;
  std::string path;
};
// `count` segments under `out_dir` named "<domain>-<seed>-<NNN>", plus
// `out_dir`/segments.txt ("SCENE_ID<TAB>PATH" per line, absolute paths).
StatusOr<std::vector<SynthSegmentEntry>> WriteSynthSet(const std::string& out_dir, int count,
                                                       const SynthOptions& options);

}  // namespace fleetcal::data
