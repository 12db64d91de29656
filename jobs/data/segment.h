// A driving segment as the method sees it: an ordered list of frames from one
// camera, with optional ground truth (intrinsics, camera-to-world poses, depth).
// Readers for the native layout (docs/DESIGN.md) and TUM RGB-D folders both
// produce this struct, so the rest of the pipeline never knows where frames came
// from.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "common/status.h"

namespace fleetcal::data {

struct Intrinsics {
  double fx = 0, fy = 0, cx = 0, cy = 0;
};

struct SegmentFrame {
  int64_t index = 0;        // NNNNNN of the native file name; position for TUM
  std::string image_path;   // absolute or relative to the process, ready to open
  std::string depth_path;   // empty when the frame has no ground-truth depth
  double timestamp = 0;     // seconds; index / fps for native segments
};

struct Segment {
  std::string id;
  std::string path;    // the folder it was read from
  std::string format;  // "native" or "tum"
  std::string camera;  // e.g. "FRONT"
  int width = 0;
  int height = 0;
  double fps = 10;
  std::optional<Intrinsics> intrinsics;
  std::vector<SegmentFrame> frames;
  // Camera-to-world, OpenCV axes (x right, y down, z forward), metres. Either
  // empty or one per frame.
  std::vector<Eigen::Matrix4d> world_from_cam;
  // Metres per unit of the depth PNGs: 0.001 native (mm), 1/5000 TUM.
  double depth_scale = 0.001;

  bool has_poses() const { return !world_from_cam.empty(); }
  bool has_depth() const;  // every frame has a depth file
};

struct ReadOptions {
  // Check every image and depth file: readable, complete (PNG IEND / JPEG EOI
  // present) and of the segment's size. Header-only, no pixel decode.
  bool check_files = true;
  // Also decode every image fully (slow on long segments; `store check` style).
  bool decode = false;
};

// Reads the folder as a native segment when it has meta.json, else as a TUM
// RGB-D sequence when it has rgb.txt. Errors name the file (and line).
StatusOr<Segment> ReadSegment(const std::string& dir, const ReadOptions& options = {});
StatusOr<Segment> ReadNativeSegment(const std::string& dir, const ReadOptions& options = {});

// Checks one image file without decoding pixels: returns its width and height,
// or an error naming the file when it is missing, not PNG/JPEG, or truncated.
struct ImageHeader {
  int width = 0;
  int height = 0;
  int channels = 0;
  int bit_depth = 8;
};
StatusOr<ImageHeader> ReadImageHeader(const std::string& path);

// Decoded frame `i`: 8-bit RGB, [H, W, 3] CV_8UC3 in R, G, B order.
StatusOr<cv::Mat> LoadFrameRgb(const Segment& segment, size_t i);
// Ground-truth depth of frame `i` in metres, [H, W] CV_32F, 0 where unknown.
StatusOr<cv::Mat> LoadFrameDepth(const Segment& segment, size_t i);

// Calibration / test split (DESIGN.md: first 100 frames calibrate, the rest test).
struct SplitOptions {
  int calibration_frames = 100;
  // The segment length the split was designed for (a 20 s Waymo segment at 10 fps).
  // A shorter segment is split in the same proportion: calibration gets
  // round(n * calibration_frames / reference_frames) frames, at least 1, and
  // the test split keeps at least 1 frame when n >= 2.
  int reference_frames = 200;
};
struct Split {
  std::vector<int> calibration;  // frame positions (0-based into Segment::frames)
  std::vector<int> test;
};
Split SplitFrames(size_t num_frames, const SplitOptions& options = {});

// `count` distinct positions drawn from `pool` with a seeded generator (the
// calibrate job uses 10 frames, seed 0), returned in increasing order. The same
// seed gives the same frames on every platform (own Fisher-Yates on mt19937_64,
// no std::uniform_int_distribution). All of `pool` when it is not larger.
std::vector<int> SampleFrames(const std::vector<int>& pool, int count = 10, uint64_t seed = 0);
// `count` positions evenly spaced over `pool` (every pool/count-th, from the
// first), in order; all of `pool` when it is not larger.
std::vector<int> EvenFrames(const std::vector<int>& pool, int count);

// Parses poses.txt text ("frame r00 r01 r02 t0 r10 r11 r12 t1 r20 r21 r22 t2" per
// line, '#' comments). `what` names the file in errors.
StatusOr<std::vector<std::pair<int64_t, Eigen::Matrix4d>>> ParsePoses(const std::string& text,
                                                                      const std::string& what);
// One poses.txt line for frame `index`.
std::string FormatPoseLine(int64_t index, const Eigen::Matrix4d& world_from_cam);

}  // namespace fleetcal::data
