#include "jobs/data/segment.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <random>
#include <regex>
#include <sstream>

#include <Eigen/Dense>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "jobs/data/tum.h"

namespace fleetcal::data {
namespace fs = std::filesystem;

bool Segment::has_depth() const {
  if (frames.empty()) return false;
  for (const auto& f : frames) {
    if (f.depth_path.empty()) return false;
  }
  return true;
}

namespace {

StatusOr<std::string> Slurp(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return NotFound(path + ": cannot open");
  std::stringstream ss;
  ss << in.rdbuf();
  if (in.bad()) return IoError(path + ": read failed");
  return ss.str();
}

// Frames of a folder named NNNNNN.<ext>, keyed by number. Any other file is an
// error: a stray file usually means a broken export.
StatusOr<std::map<int64_t, std::string>> ListNumbered(const std::string& dir,
                                                       const std::vector<std::string>& exts) {
  std::map<int64_t, std::string> out;
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) return NotFound(dir + ": missing folder");
  static const std::regex kName(R"(^(\d{6})\.([A-Za-z]+)$)");
  for (fs::directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec)) {
    std::string name = it->path().filename().string();
    if (name.empty() || name[0] == '.') continue;
    std::smatch m;
    std::string ext;
    if (std::regex_match(name, m, kName)) {
      ext = m[2].str();
      std::transform(ext.begin(), ext.end(), ext.begin(), ::tolower);
    }
    if (ext.empty() || std::find(exts.begin(), exts.end(), ext) == exts.end()) {
      return InvalidArgument(it->path().string() + ": unexpected file (frames are NNNNNN.png|jpg)");
    }
    int64_t index = std::stoll(m[1].str());
    if (!out.emplace(index, it->path().string()).second) {
      return InvalidArgument(it->path().string() + ": frame " + m[1].str() + " exists twice");
    }
  }
  if (ec) return IoError(dir + ": cannot list: " + ec.message());
  return out;
}

Status CheckSize(const std::string& path, const ImageHeader& h, int width, int height) {
  if (h.width != width || h.height != height) {
    return InvalidArgument(path + ": frame is " + std::to_string(h.width) + "x" +
                           std::to_string(h.height) + " but the segment is " +
                           std::to_string(width) + "x" + std::to_string(height) +
                           " (all frames of a segment must have one size)");
  }
  return Status::Ok();
}

}  // namespace

StatusOr<std::vector<std::pair<int64_t, Eigen::Matrix4d>>> ParsePoses(const std::string& text,
                                                                      const std::string& what) {
  std::vector<std::pair<int64_t, Eigen::Matrix4d>> poses;
  std::istringstream in(text);
  std::string line;
  int line_no = 0;
  while (std::getline(in, line)) {
    ++line_no;
    auto hash = line.find('#');
    if (hash != std::string::npos) line.resize(hash);
    std::istringstream ls(line);
    std::vector<std::string> tok;
    for (std::string t; ls >> t;) tok.push_back(t);
    if (tok.empty()) continue;
    const std::string where = what + ":" + std::to_string(line_no);
    if (tok.size() != 13) {
      return InvalidArgument(where + ": expected 13 fields (frame and 12 numbers of a 3x4 "
                             "camera-to-world matrix), got " + std::to_string(tok.size()));
    }
    double v[13];
    for (int k = 0; k < 13; ++k) {
      char* end = nullptr;
      v[k] = std::strtod(tok[k].c_str(), &end);
      if (end == tok[k].c_str() || *end != '\0' || !std::isfinite(v[k])) {
        return InvalidArgument(where + ": field " + std::to_string(k + 1) + " '" + tok[k] +
                               "' is not a finite number");
      }
    }
    if (v[0] < 0 || v[0] != std::floor(v[0])) {
      return InvalidArgument(where + ": frame '" + tok[0] + "' is not a frame number");
    }
    Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 4; ++c) m(r, c) = v[1 + r * 4 + c];
    Eigen::Matrix3d rot = m.topLeftCorner<3, 3>();
    double err = (rot.transpose() * rot - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff();
    if (err > 1e-4 || rot.determinant() < 0) {
      return InvalidArgument(where + ": rotation is not orthonormal (|R^T R - I| = " +
                             std::to_string(err) + ", det " + std::to_string(rot.determinant()) + ")");
    }
    if (!poses.empty() && int64_t(v[0]) <= poses.back().first) {
      return InvalidArgument(where + ": frame numbers must increase");
    }
    poses.emplace_back(int64_t(v[0]), m);
  }
  return poses;
}

std::string FormatPoseLine(int64_t index, const Eigen::Matrix4d& m) {
  std::ostringstream out;
  out.precision(17);
  out << index;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 4; ++c) out << ' ' << m(r, c);
  out << '\n';
  return out.str();
}

StatusOr<Segment> ReadNativeSegment(const std::string& dir, const ReadOptions& options) {
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) return NotFound(dir + ": segment folder does not exist");
  Segment seg;
  seg.path = dir;
  seg.format = "native";
  const std::string meta_path = (fs::path(dir) / "meta.json").string();
  ASSIGN_OR_RETURN(std::string meta_text, Slurp(meta_path));
  nlohmann::json meta;
  try {
    meta = nlohmann::json::parse(meta_text);
  } catch (const nlohmann::json::parse_error& e) {
    // nlohmann reports "line L, column C" in what(); keep it.
    return InvalidArgument(meta_path + ": malformed JSON: " + e.what());
  }
  if (!meta.is_object()) return InvalidArgument(meta_path + ": expected a JSON object");
  auto field_error = [&](const std::string& f, const std::string& want) {
    return InvalidArgument(meta_path + ": field '" + f + "' " + want);
  };
  if (!meta.contains("id") || !meta["id"].is_string() || meta["id"].get<std::string>().empty())
    return field_error("id", "must be a non-empty string");
  seg.id = meta["id"].get<std::string>();
  for (const char* f : {"width", "height"}) {
    if (!meta.contains(f) || !meta[f].is_number_integer() || meta[f].get<int64_t>() <= 0)
      return field_error(f, "must be a positive integer");
  }
  seg.width = meta["width"].get<int>();
  seg.height = meta["height"].get<int>();
  if (meta.contains("camera")) {
    if (!meta["camera"].is_string()) return field_error("camera", "must be a string");
    seg.camera = meta["camera"].get<std::string>();
  }
  if (meta.contains("fps")) {
    if (!meta["fps"].is_number() || meta["fps"].get<double>() <= 0)
      return field_error("fps", "must be a positive number");
    seg.fps = meta["fps"].get<double>();
  }
  if (meta.contains("intrinsics") && !meta["intrinsics"].is_null()) {
    const auto& k = meta["intrinsics"];
    if (!k.is_object()) return field_error("intrinsics", "must be an object {fx, fy, cx, cy}");
    Intrinsics in;
    double* dst[4] = {&in.fx, &in.fy, &in.cx, &in.cy};
    const char* names[4] = {"fx", "fy", "cx", "cy"};
    for (int i = 0; i < 4; ++i) {
      if (!k.contains(names[i]) || !k[names[i]].is_number())
        return field_error(std::string("intrinsics.") + names[i], "must be a number");
      *dst[i] = k[names[i]].get<double>();
    }
    if (in.fx <= 0 || in.fy <= 0) return field_error("intrinsics", "needs positive fx and fy");
    seg.intrinsics = in;
  }

  const std::string images_dir = (fs::path(dir) / "images").string();
  ASSIGN_OR_RETURN(auto images, ListNumbered(images_dir, {"png", "jpg", "jpeg"}));
  if (images.empty()) return InvalidArgument(images_dir + ": no frames (NNNNNN.png|jpg)");
  const std::string depth_dir = (fs::path(dir) / "depth").string();
  std::map<int64_t, std::string> depths;
  if (fs::exists(depth_dir, ec)) {
    ASSIGN_OR_RETURN(depths, ListNumbered(depth_dir, {"png"}));
  }
  for (const auto& [index, path] : images) {
    SegmentFrame f;
    f.index = index;
    f.image_path = path;
    f.timestamp = double(index) / seg.fps;
    auto d = depths.find(index);
    if (d != depths.end()) f.depth_path = d->second;
    seg.frames.push_back(f);
  }
  for (const auto& [index, path] : depths) {
    if (!images.count(index)) return InvalidArgument(path + ": depth for a frame without an image");
  }

  const std::string poses_path = (fs::path(dir) / "poses.txt").string();
  if (fs::exists(poses_path, ec)) {
    ASSIGN_OR_RETURN(std::string text, Slurp(poses_path));
    ASSIGN_OR_RETURN(auto poses, ParsePoses(text, poses_path));
    std::map<int64_t, Eigen::Matrix4d> by_frame(poses.begin(), poses.end());
    for (const auto& f : seg.frames) {
      auto it = by_frame.find(f.index);
      if (it == by_frame.end()) {
        return InvalidArgument(poses_path + ": no pose for frame " + std::to_string(f.index) +
                               " (every image needs one when poses.txt exists)");
      }
      seg.world_from_cam.push_back(it->second);
    }
    if (by_frame.size() != seg.frames.size()) {
      for (const auto& [index, m] : by_frame) {
        bool found = std::any_of(seg.frames.begin(), seg.frames.end(),
                                 [&](const SegmentFrame& f) { return f.index == index; });
        if (!found) return InvalidArgument(poses_path + ": pose for frame " + std::to_string(index) +
                                           " which has no image");
      }
    }
  }

  if (options.check_files || options.decode) {
    for (size_t i = 0; i < seg.frames.size(); ++i) {
      const auto& f = seg.frames[i];
      ASSIGN_OR_RETURN(ImageHeader h, ReadImageHeader(f.image_path));
      RETURN_IF_ERROR(CheckSize(f.image_path, h, seg.width, seg.height));
      if (!f.depth_path.empty()) {
        ASSIGN_OR_RETURN(ImageHeader dh, ReadImageHeader(f.depth_path));
        RETURN_IF_ERROR(CheckSize(f.depth_path, dh, seg.width, seg.height));
        if (dh.channels != 1 || dh.bit_depth != 16)
          return InvalidArgument(f.depth_path + ": depth must be a 16-bit single-channel PNG (mm)");
      }
      if (options.decode) {
        auto rgb = LoadFrameRgb(seg, i);
        if (!rgb.ok()) return rgb.status();
      }
    }
  }
  return seg;
}

StatusOr<Segment> ReadSegment(const std::string& dir, const ReadOptions& options) {
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) return NotFound(dir + ": segment folder does not exist");
  if (fs::exists(fs::path(dir) / "meta.json", ec)) return ReadNativeSegment(dir, options);
  if (fs::exists(fs::path(dir) / "rgb.txt", ec)) return ReadTumSegment(dir, options);
  return InvalidArgument(dir + ": not a segment (no meta.json for the native layout, no rgb.txt "
                         "for a TUM RGB-D sequence)");
}

StatusOr<cv::Mat> LoadFrameRgb(const Segment& segment, size_t i) {
  if (i >= segment.frames.size()) return OutOfRange("frame " + std::to_string(i) + " of " + segment.id);
  const std::string& path = segment.frames[i].image_path;
  cv::Mat bgr;
  try {
    bgr = cv::imread(path, cv::IMREAD_COLOR);
  } catch (const cv::Exception& e) {
    return DataLoss(path + ": cannot decode image: " + e.what());
  }
  if (bgr.empty()) return DataLoss(path + ": cannot decode image (unreadable or truncated)");
  if (bgr.cols != segment.width || bgr.rows != segment.height) {
    return InvalidArgument(path + ": frame size differs from the segment's");
  }
  cv::Mat rgb;
  cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
  return rgb;
}

StatusOr<cv::Mat> LoadFrameDepth(const Segment& segment, size_t i) {
  if (i >= segment.frames.size()) return OutOfRange("frame " + std::to_string(i) + " of " + segment.id);
  const std::string& path = segment.frames[i].depth_path;
  if (path.empty()) return NotFound(segment.id + ": frame " + std::to_string(i) + " has no depth");
  cv::Mat raw;
  try {
    raw = cv::imread(path, cv::IMREAD_ANYDEPTH);
  } catch (const cv::Exception& e) {
    return DataLoss(path + ": cannot decode depth: " + e.what());
  }
  if (raw.empty()) return DataLoss(path + ": cannot decode depth (unreadable or truncated)");
  if (raw.type() != CV_16UC1) return InvalidArgument(path + ": depth must be 16-bit single channel");
  if (raw.cols != segment.width || raw.rows != segment.height)
    return InvalidArgument(path + ": depth size differs from the segment's");
  cv::Mat metres;
  raw.convertTo(metres, CV_32F, segment.depth_scale);
  return metres;
}

Split SplitFrames(size_t num_frames, const SplitOptions& options) {
  Split split;
  const int n = int(num_frames);
  int calib = options.calibration_frames;
  if (n < options.reference_frames) {
    calib = int(std::lround(double(n) * options.calibration_frames / options.reference_frames));
    calib = std::max(calib, 1);
    if (n >= 2) calib = std::min(calib, n - 1);
  }
  calib = std::min(calib, n);
  for (int i = 0; i < n; ++i) (i < calib ? split.calibration : split.test).push_back(i);
  return split;
}

std::vector<int> SampleFrames(const std::vector<int>& pool, int count, uint64_t seed) {
  std::vector<int> v = pool;
  if (count < 0) count = 0;
  if (size_t(count) < v.size()) {
    std::mt19937_64 rng(seed);
    // Partial Fisher-Yates: the first `count` slots are a uniform sample.
    for (int k = 0; k < count; ++k) {
      uint64_t span = v.size() - size_t(k);
      size_t j = size_t(k) + size_t(rng() % span);
      std::swap(v[size_t(k)], v[j]);
    }
    v.resize(size_t(count));
  }
  std::sort(v.begin(), v.end());
  return v;
}

std::vector<int> EvenFrames(const std::vector<int>& pool, int count) {
  const size_t n = pool.size(), k = std::min(n, static_cast<size_t>(std::max(count, 0)));
  std::vector<int> v;
  for (size_t i = 0; i < k; ++i) v.push_back(pool[i * n / k]);
  return v;
}

}  // namespace fleetcal::data
